"""Numpy adaptors for the single envs: Pinocchio FK for the engine, and the MuJoCo physics backend."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..robot.kinematics import ArmKinematics
from ..robot.models import build_mujoco
from ..robot.spec import ArmSpec


class PinocchioFK:
    """The engine's FK callables on numpy arrays, through Pinocchio (whole arm and one lone segment)."""

    def __init__(self, spec: ArmSpec):
        self.arm = ArmKinematics(spec)
        self.segment = ArmKinematics(spec.with_segments(1))
        self._live = _live_chain(self.arm)
        self._live_joints = _live_joints(self.arm)
        self._points = np.empty((1, self.arm.model.nq + 1, 3))
        if self._live is not None and self._live_joints is not None:  # (the copies of the hot path, views made once)
            self._copies = ((self._points[:, :-1], self._live_joints), (self._points[:, -1], self._live[:, -1, :, 3]))

    def __getstate__(self):
        return {"spec": self.arm.spec}

    def __setstate__(self, state):
        self.__init__(state["spec"])

    def chain_frames(self, q: np.ndarray) -> np.ndarray:
        """(K, 6N) -> (K, N + 1, 4, 4): the base (identity), then every tip."""
        out = np.empty((q.shape[0], self.arm.num_segments + 1, 4, 4))
        out[:, 0] = np.eye(4)
        out[:, 1:] = self.arm.batch_tip_frames(q)
        return out

    def frames_and_local(self, q: np.ndarray, joints: bool = False) -> tuple:
        """The engine's kinematics: the chain, no local tips (the engine computes them with the sub-goals), and with
        ``joints`` every joint origin then the end effector (K, 6N + 1, 3): the link capsules' end points.

        One arm (the single env's hot path): the chain's top rows ``[R | t]`` (1, N + 1, 3, 4), a read-only view of
        Pinocchio's own frame placements, valid until the next call (nothing is copied), and the joints likewise."""
        if q.shape[0] == 1 and self._live is not None:
            self.arm.update(q[0])
            if not joints:
                return self._live, None
            if self._live_joints is None:
                return self._live, None, self.arm.current_joint_points()[None]
            (joints, live_joints), (tip, live_tip) = self._copies  # (the joints, then the end effector)
            np.copyto(joints, live_joints)
            np.copyto(tip, live_tip)
            return self._live, None, self._points
        if not joints:
            return self.chain_frames(q), None
        chain, points = self.chain_frames(q), np.empty((q.shape[0], self.arm.model.nq + 1, 3))
        for k, row in enumerate(q):
            self.arm.update(row)
            points[k] = self.arm.current_joint_points()
        return chain, None, points

    def segment_frames(self, q: np.ndarray) -> np.ndarray:
        """(M, 6) -> (M, 4, 4) tip frames of a lone segment."""
        return self.segment.batch_tip_frames(q)[:, 0]


def _live_chain(kin: ArmKinematics) -> np.ndarray | None:
    """(1, N + 1, 3, 4) ``[R | t]`` of the base and every tip as a strided view of Pinocchio's ``data.oMf``, or None.

    Pinocchio stores each placement as its rotation (column-major) followed by its translation, which is exactly
    the column-major 3 x 4 matrix ``[R | t]``; the frames sit in one vector. The view is used only where the
    layout is verified here (evenly spaced frames, this offset and these strides, the same values as Pinocchio's
    own accessors)."""
    frames = [kin.data.oMf[i] for i in (0, *kin.tip_ids)]
    rot, first = frames[0].rotation, frames[0].rotation.__array_interface__["data"][0]
    addresses = [f.rotation.__array_interface__["data"][0] - first for f in frames]
    step = addresses[1]  # (N >= 1: the base and at least one tip)
    if (rot.dtype != np.float64 or rot.strides != (8, 24) or addresses != [step * i for i in range(len(frames))]
            or any(f.translation.__array_interface__["data"][0] - a - first != 72
                   for f, a in zip(frames, addresses, strict=True))):
        return None
    live = np.lib.stride_tricks.as_strided(rot, (1, len(frames), 3, 4), (0, step, 8, 24), writeable=False)
    kin.update(np.linspace(-1.0, 1.0, kin.model.nq))
    expected = np.array([f.homogeneous[:3] for f in frames])[None]
    return live if np.array_equal(live, expected) and np.array_equal(live[0, 0], np.eye(4)[:3]) else None


def _live_joints(kin: ArmKinematics) -> np.ndarray | None:
    """(1, 6N, 3) every joint origin as a read-only strided view of Pinocchio's ``data.oMi`` translations (the joint
    placements sit evenly spaced in one vector), used only where that layout is verified; else None."""
    placements = [kin.data.oMi[i] for i in range(1, kin.model.njoints)]
    first = placements[0].translation.__array_interface__["data"][0]
    addresses = [p.translation.__array_interface__["data"][0] - first for p in placements]
    step = addresses[1] if len(addresses) > 1 else 0
    if placements[0].translation.dtype != np.float64 or addresses != [step * i for i in range(len(placements))]:
        return None
    live = np.lib.stride_tricks.as_strided(placements[0].translation, (1, len(placements), 3), (0, step, 8),
                                           writeable=False)
    kin.update(np.linspace(-1.0, 1.0, kin.model.nq))
    return live if np.array_equal(live[0], np.array([p.translation for p in placements])) else None


class MujocoBackend:
    """Position actuators track the commanded angles under gravity for ``frame_skip`` substeps per env step.

    A step that produces NaN or a MuJoCo bad position/velocity/acceleration warning (MuJoCo then resets the state
    itself) is undone (the arm is put back, at rest, at the last finite pose) and reported as unstable, so no NaN
    and no silent reset ever reaches an observation.
    """

    def __init__(self, spec: ArmSpec, frame_skip: int, obstacle_slots: int = 0):
        self.spec, self.frame_skip, self.obstacle_slots = spec, frame_skip, obstacle_slots
        self.model = build_mujoco(spec, obstacle_slots)
        self.data = mujoco.MjData(self.model)
        self._slots = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_slot_{k}")
                       for k in range(obstacle_slots)]
        self._mocap = self.model.body_mocapid[self.model.geom_bodyid[self._slots]]
        self._mocap_pos = self.data.mocap_pos.copy()
        self._limp = np.zeros(spec.dof, dtype=bool)
        self._stuck, self._stuck_at = np.zeros(0, dtype=np.int64), np.zeros(0)
        self._last = self.data.qpos.copy()
        self._n = spec.num_segments
        # MuJoCo resets the state itself on a NaN/huge position, velocity or acceleration, and counts a warning
        self._warnings = [self.data.warning[w] for w in (mujoco.mjtWarning.mjWARN_BADQPOS,
                                                          mujoco.mjtWarning.mjWARN_BADQVEL,
                                                          mujoco.mjtWarning.mjWARN_BADQACC)]

    def __getstate__(self):
        size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        state = np.empty(size)
        mujoco.mj_getState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        return {"spec": self.spec, "frame_skip": self.frame_skip, "state": state, "last": self._last,
                "obstacle_slots": self.obstacle_slots, "slots": self._mocap_pos[self._mocap].copy(),
                "sizes": self.model.geom_size[self._slots, 0].copy(),
                "on": self.model.geom_contype[self._slots] > 0, "limp": self._limp, "stuck": self._stuck,
                "stuck_at": self._stuck_at}

    def __setstate__(self, state):
        self.__init__(state["spec"], state["frame_skip"], state["obstacle_slots"])
        spheres = np.concatenate([state["slots"], state["sizes"][:, None]], axis=1)
        self.set_obstacles(spheres, state["on"])
        self.set_limp(state["limp"])
        self._stuck, self._stuck_at = state["stuck"], state["stuck_at"]
        mujoco.mj_setState(self.model, self.data, state["state"], mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self._last = state["last"]

    def set_obstacles(self, spheres: np.ndarray, present: np.ndarray) -> None:
        """Place the episode's obstacles (M', 4) in the model's obstacle slots (absent ones: no contacts)."""
        m = self.model
        for k, geom in enumerate(self._slots):
            on = k < len(spheres) and bool(present[k])
            if on:
                self._mocap_pos[self._mocap[k]] = spheres[k, :3]
                m.geom_size[geom, 0] = m.geom_rbound[geom] = spheres[k, 3]  # (and the broadphase's box: centre,
                m.geom_aabb[geom] = [0.0, 0.0, 0.0, spheres[k, 3], spheres[k, 3], spheres[k, 3]]  # half sizes)
            m.geom_contype[geom], m.geom_conaffinity[geom] = (1, 2) if on else (0, 0)
            body = m.geom_bodyid[geom]  # (the broadphase filters bodies by their geoms' compiled flags too)
            m.body_contype[body], m.body_conaffinity[body] = m.geom_contype[geom], m.geom_conaffinity[geom]
            m.geom_rgba[geom, 3] = 1.0 if on else 0.0
        self.data.mocap_pos[:] = self._mocap_pos
        mujoco.mj_forward(m, self.data)

    def set_limp(self, limp: np.ndarray) -> None:
        """Joints ``limp`` (6N,) bool get no actuation (their actuator force, gravity compensation included, is held
        at 0): they move under gravity and damping."""
        self._limp = np.asarray(limp, dtype=bool).copy()
        self.model.jnt_actfrclimited[:] = self._limp
        self.model.jnt_actfrcrange[:] = 0.0

    def set_stuck(self, stuck: np.ndarray, angles: np.ndarray) -> None:
        """Joints ``stuck`` (6N,) bool keep their ``angles`` (6N,) exactly, like a brake: after every substep their
        angle is put back and their velocity zeroed, whatever the actuators and the other joints do."""
        self._stuck = np.flatnonzero(np.asarray(stuck, dtype=bool))
        self._stuck_at = np.asarray(angles, dtype=float)[self._stuck]

    def reset(self, q: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.mocap_pos[:] = self._mocap_pos
        self.data.qpos[:] = q.reshape(-1)
        self.data.ctrl[:] = q.reshape(-1)
        mujoco.mj_forward(self.model, self.data)
        self._last = self.data.qpos.copy()

    def step(self, q_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        d.ctrl[:] = q_cmd.reshape(-1)
        warnings = sum(w.number for w in self._warnings)
        if self._stuck.size:
            for _ in range(self.frame_skip):
                mujoco.mj_step(self.model, d)
                d.qpos[self._stuck], d.qvel[self._stuck] = self._stuck_at, 0.0
            mujoco.mj_kinematics(self.model, d)  # (the bodies where the braked angles put them: rendering)
        else:
            mujoco.mj_step(self.model, d, self.frame_skip)
        # (one sum for both finiteness checks: a NaN, an inf or an overflow of huge values all count as unstable)
        unstable = sum(w.number for w in self._warnings) != warnings or not math.isfinite(d.qpos.sum() + d.qvel.sum())
        if unstable:
            mujoco.mj_resetData(self.model, d)
            d.mocap_pos[:] = self._mocap_pos
            d.qpos[:] = self._last
            d.ctrl[:] = self._last
            mujoco.mj_forward(self.model, d)
        else:
            self._last = d.qpos.copy()
        return self._last.reshape(1, self._n, 6), np.array([unstable])
