"""A Pinocchio model and a MuJoCo model, both built in memory from one :class:`ArmSpec`."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from .spec import NUM_JOINTS, ArmSpec


def tip_name(i: int) -> str:
    return f"segment_{i}_tip"


def joint_name(i: int, k: int) -> str:
    return f"segment_{i}_joint_{k}"


def _joint_placements(arm: ArmSpec):
    """Yield (segment, joint, 4x4 placement in the parent joint's frame) along the whole chain."""
    seg = arm.segment
    placements, tip = seg.joint_placements, seg.tip_placement
    for i in range(arm.num_segments):
        for k in range(NUM_JOINTS):
            yield i, k, (tip @ placements[0] if i > 0 and k == 0 else placements[k])


def _link_offset(arm: ArmSpec, k: int) -> np.ndarray:
    """Vector from joint k to the next joint (or the tip), in joint k's frame."""
    seg = arm.segment
    return (seg.joint_placements[k + 1] if k + 1 < NUM_JOINTS else seg.tip_placement)[:3, 3]


def build_pinocchio(arm: ArmSpec) -> tuple[pin.Model, list[int]]:
    """The whole chain as a ``pin.Model`` with an operational frame at each segment tip."""
    model = pin.Model()
    model.name = f"segmented_arm_{arm.num_segments}"
    seg = arm.segment
    axes, lo, hi = seg.axis_vectors, seg.lower, seg.upper
    link_mass = seg.mass / NUM_JOINTS
    tips, parent = [], 0
    for i, k, placement in _joint_placements(arm):
        axis = seg.axes[k]
        jmodel = (
            {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}[axis]()
            if isinstance(axis, str)
            else pin.JointModelRevoluteUnaligned(*axes[k])
        )
        jid = model.addJoint(
            parent, jmodel, pin.SE3(placement), joint_name(i, k),
            np.array([1e3]), np.array([1e3]), np.array([lo[k]]), np.array([hi[k]]),
        )
        offset = _link_offset(arm, k)
        rod = np.linalg.norm(offset)
        inertia = np.diag([rod**2 / 12 + 1e-6, rod**2 / 12 + 1e-6, 1e-6]) * link_mass
        model.appendBodyToJoint(jid, pin.Inertia(link_mass, offset / 2, inertia), pin.SE3.Identity())
        if k == NUM_JOINTS - 1:
            frame = pin.Frame(tip_name(i), jid, 0, pin.SE3(seg.tip_placement), pin.FrameType.OP_FRAME)
            tips.append(model.addFrame(frame))
        parent = jid
    return model, tips


OBSTACLE_RGBA = (0.55, 0.3, 0.65, 1.0)


def build_mjspec(arm: ArmSpec, obstacle_slots: int = 0) -> mujoco.MjSpec:
    """The arm as a ``mujoco.MjSpec``: capsule links, hinge joints, position actuators, a site at every tip; the fixed
    obstacles, and ``obstacle_slots`` more sphere geoms (``obstacle_slot_k``, no contacts until placed) for the
    obstacles of an episode."""
    seg = arm.segment
    spec = mujoco.MjSpec()
    spec.modelname = f"segmented_arm_{arm.num_segments}"
    spec.compiler.degree = False  # joint ranges in radians
    spec.option.timestep = arm.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81 if arm.gravity else 0.0]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    world = spec.worldbody
    world.add_light(pos=[0, 0, 2 * arm.reach + 2], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    # bit 1: world geoms (floor, obstacles); bit 2: arm links (self-collision when set in conaffinity)
    link_affinity = 3 if arm.self_collision else 1
    if arm.floor:
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[arm.reach + 1, arm.reach + 1, 0.1],
                       rgba=[0.85, 0.85, 0.8, 1], contype=1, conaffinity=2)
    for k, (x, y, z, r) in enumerate(arm.obstacles):
        world.add_geom(name=f"obstacle_{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[x, y, z], size=[r, 0, 0],
                       rgba=OBSTACLE_RGBA, contype=1, conaffinity=2)
    for k in range(obstacle_slots):  # (mocap bodies: moved per episode; a geom of the world would be in its BVH)
        slot = world.add_body(name=f"obstacle_slot_{k}", mocap=True, pos=[0, 0, -100])
        slot.add_geom(name=f"obstacle_slot_{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0],
                      rgba=[*OBSTACLE_RGBA[:3], 0.0], contype=0, conaffinity=0)
    axes, lo, hi = seg.axis_vectors, seg.lower, seg.upper
    palette = np.array([[0.2, 0.45, 0.8, 1], [0.9, 0.55, 0.15, 1]])
    parent = world
    for i, k, placement in _joint_placements(arm):
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, placement[:3, :3].flatten())
        body = parent.add_body(name=f"segment_{i}_link_{k}", pos=placement[:3, 3], quat=quat)
        body.gravcomp = 1.0 if arm.gravity_compensation else 0.0
        name = joint_name(i, k)
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=axes[k], range=[lo[k], hi[k]],
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=seg.damping, armature=seg.armature,
                       actgravcomp=arm.gravity_compensation)
        offset = _link_offset(arm, k)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *offset], size=[seg.radius, 0, 0],
                      mass=seg.mass / NUM_JOINTS, rgba=palette[i % 2], contype=2, conaffinity=link_affinity)
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = seg.kp
        act.biasprm[:3] = [0.0, -seg.kp, -seg.kv]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [lo[k], hi[k]]
        if seg.force_limit > 0:
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-seg.force_limit, seg.force_limit]
        if k == NUM_JOINTS - 1:
            tquat = np.zeros(4)
            mujoco.mju_mat2Quat(tquat, seg.tip_placement[:3, :3].flatten())
            body.add_site(name=tip_name(i), pos=seg.tip_placement[:3, 3], quat=tquat, size=[seg.radius * 1.2, 0, 0],
                          rgba=[0.1, 0.1, 0.1, 1])
        if i == 0 and k == 0 and arm.floor:
            spec.add_exclude(bodyname1="world", bodyname2=body.name)  # the base is mounted on the floor
        parent = body
    if seg.bandwidth is not None:
        _bandwidth_gains(spec, seg.bandwidth)
    return spec


def _bandwidth_gains(spec: mujoco.MjSpec, bandwidth: float) -> None:
    """Every actuator's kp = w^2 I and kv = 2 w I, I its joint's diagonal inertia with the arm straight (q = 0)."""
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    inertia = np.diag(full)[model.jnt_dofadr[model.actuator_trnid[:, 0]]]
    for act, i in zip(spec.actuators, inertia, strict=True):
        kp, kv = bandwidth**2 * i, 2.0 * bandwidth * i
        act.gainprm[0] = kp
        act.biasprm[:3] = [0.0, -kp, -kv]


def build_mujoco(arm: ArmSpec, obstacle_slots: int = 0) -> mujoco.MjModel:
    return build_mjspec(arm, obstacle_slots).compile()
