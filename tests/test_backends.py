"""MuJoCo backend: holds its pose under gravity, stays stable, and reports blow-ups without NaN."""

import numpy as np
import pytest

import segmented_arm_env as sae
from segmented_arm_env import ArmSpec, SegmentSpec
from segmented_arm_env.views.multiagent import COORDINATOR


def zero_actions(env):
    acts = {a: np.zeros(6, np.float32) for a in env.segment_agents}
    acts[COORDINATOR] = env.tip_positions.astype(np.float32)
    return acts


@pytest.mark.parametrize("n", [1, 4, 8])
def test_default_arm_holds_pose_under_zero_commands(n):
    env = sae.parallel_env(num_segments=n, backend="mujoco", max_cycles=10_000)
    assert env.cfg.arm.gravity
    env.reset(seed=n)
    q0, tips0 = env.joint_angles, env.tip_positions
    acts = zero_actions(env)
    for _ in range(300):
        env.step(acts)
    np.testing.assert_allclose(env.joint_angles, q0, atol=1e-3)
    np.testing.assert_allclose(env.tip_positions, tips0, atol=1e-2)


@pytest.mark.parametrize("n", [1, 4, 8, 16])
def test_stable_under_random_commands(n):
    env = sae.parallel_env(num_segments=n, backend="mujoco", max_cycles=10_000)
    env.reset(seed=0)
    rng = np.random.default_rng(n)
    for _ in range(600):
        acts = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in env.segment_agents}
        acts[COORDINATOR] = env.tip_positions.astype(np.float32)
        obs, *_, infos = env.step(acts)
        assert not infos["segment_0"]["physics_unstable"]
    assert all(np.isfinite(o).all() for o in obs.values())
    # the actuators track the commands: the pose follows q_cmd within a fraction of a radian
    assert np.abs(env.joint_angles - env._engine.q_cmd.reshape(-1)).max() < 0.5


def test_gravity_without_compensation_sags_but_stays_finite():
    arm = ArmSpec(num_segments=2, gravity_compensation=False)
    env = sae.parallel_env(arm=arm, backend="mujoco", max_cycles=1000)
    env.reset(seed=0, options={"q": np.zeros(12) + 0.3})
    for _ in range(100):
        env.step(zero_actions(env))
    assert np.isfinite(env.joint_angles).all()
    assert np.abs(env.joint_angles - 0.3).max() > 1e-3  # gravity is really on


def test_instability_truncates_with_flag_and_warning():
    seg = SegmentSpec(bandwidth=None, kp=1e9, kv=0.0, damping=0.0, armature=0.0, mass=1e-4)
    env = sae.parallel_env(arm=ArmSpec(num_segments=2, segment=seg, timestep=0.05, gravity_compensation=False),
                           backend="mujoco", max_cycles=1000)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    with pytest.warns(RuntimeWarning, match="unstable"):
        for _ in range(50):
            acts = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in env.segment_agents}
            acts[COORDINATOR] = env.tip_positions.astype(np.float32)
            obs, rew, term, trunc, infos = env.step(acts)
            if not env.agents:
                break
    assert all(trunc.values()) and all(i["physics_unstable"] for i in infos.values())
    assert all(np.isfinite(o).all() for o in obs.values()) and np.isfinite(list(rew.values())).all()
    assert np.isfinite(env.state()).all()
    env.reset(seed=1)  # and a fresh episode starts cleanly
    assert np.isfinite(env.joint_angles).all()


def test_mujoco_own_reset_on_a_bad_velocity_is_caught():
    """MuJoCo resets a bad state to qpos0 by itself: the env must report it, not teleport the arm silently."""
    env = sae.parallel_env(num_segments=2, backend="mujoco")
    env.reset(seed=0, options={"q": np.full(12, 0.3)})
    before = env.joint_angles
    env._arm.engine.backend.data.qvel[:] = 1e12
    with pytest.warns(RuntimeWarning, match="unstable"):
        *_, trunc, infos = env.step(zero_actions(env))
    assert all(trunc.values()) and infos["segment_0"]["physics_unstable"]
    np.testing.assert_allclose(env.joint_angles, before, atol=1e-12)  # put back at the last good pose, not qpos0


def test_obstacles_and_floor_collide():
    arm = ArmSpec(num_segments=1, floor=True, obstacles=((0.0, 0.5, 0.9, 0.2),))
    env = sae.parallel_env(arm=arm, backend="mujoco", max_cycles=100)
    backend = env._arm.engine.backend
    assert backend.model.ngeom == 6 + 2 + 3  # links, floor, obstacle, the episode obstacles' slots (4 - 1 fixed)
    env.reset(seed=0, options={"q": np.zeros(6)})
    assert backend.data.ncon == 0, "the straight arm misses the obstacle; its base is mounted on the floor"
    q = np.zeros(6)
    q[0] = -0.5  # tilt toward +y, into the sphere
    env.reset(seed=0, options={"q": q})
    assert backend.data.ncon > 0
    for _ in range(20):
        env.step(zero_actions(env))
    assert np.linalg.norm(env.tip_positions[0] - [0.0, 0.5, 0.9]) > 0.2, "the obstacle stops the tip"


def test_commands_are_relative_to_the_measured_pose():
    """On MuJoCo the pose lags the command; each command starts from the measured angles, so it never winds up
    more than one step ahead of the arm, however long the same action is held."""
    env = sae.parallel_env(num_segments=2, backend="mujoco", max_cycles=10_000)
    env.reset(seed=0)
    acts = {a: np.ones(6, np.float32) for a in env.segment_agents}
    acts[COORDINATOR] = env.tip_positions.astype(np.float32)
    step = env.cfg.max_joint_step
    for _ in range(40):
        q = env.joint_angles
        env.step(acts)
        cmd = env._engine.q_cmd.reshape(-1)
        np.testing.assert_allclose(cmd, np.minimum(q + step, env.cfg.arm.upper), atol=1e-12)


@pytest.mark.parametrize("bandwidth", [200.0, 50.0, 20.0])
def test_every_joint_tracks_a_step_critically_damped(bandwidth):
    """With ``bandwidth`` every joint, at the base of the arm or at its end, follows a held target like a critically
    damped joint of that bandwidth (plus the joint's own damping): overshoot under 5%, within 5% of the target after
    10 / bandwidth seconds."""
    from segmented_arm_env.engine.backends import MujocoBackend

    arm = ArmSpec(num_segments=4, segment=SegmentSpec(bandwidth=bandwidth))
    for joint in (0, 23):  # the base joint carries the whole arm (~300x the inertia of the last one)
        backend = MujocoBackend(arm, frame_skip=1)
        backend.reset(np.zeros((1, 4, 6)))
        target = np.zeros(24)
        target[joint] = 0.1
        path = [backend.step(target.reshape(1, 4, 6))[0].reshape(-1)[joint] for _ in range(int(10 / bandwidth / 0.004))]
        assert max(path) < 0.1 * 1.05, f"joint {joint} overshoots: {max(path):.4f}"
        assert abs(path[-1] - 0.1) < 0.1 * 0.05, f"joint {joint} at 10 / bandwidth s: {path[-1]:.4f}"


def test_one_gain_for_every_joint_underdamps_the_base():
    """The fixed gains (bandwidth=None) of the default kp, kv: the base joint of 4 segments overshoots (why the
    default scales the gains with the carried inertia)."""
    from segmented_arm_env.engine.backends import MujocoBackend

    backend = MujocoBackend(ArmSpec(num_segments=4, segment=SegmentSpec(bandwidth=None)), frame_skip=10)
    backend.reset(np.zeros((1, 4, 6)))
    target = np.zeros((1, 4, 6))
    target[0, 0, 0] = 0.1
    assert max(backend.step(target)[0][0, 0, 0] for _ in range(100)) > 0.1 * 1.15  # 25% measured
