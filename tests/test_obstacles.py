"""Obstacles and joint failures: configuration, placement, collision checks (single env = batch = MuJoCo),
observations, infos, rewards, success, failures on both backends, bad input, determinism and pickling."""

from __future__ import annotations

import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test

import segmented_arm_env as sae
from segmented_arm_env.engine import record
from segmented_arm_env.engine.hazards import MARGIN
from segmented_arm_env.robot import geometry, kernels, torch_kinematics
from segmented_arm_env.views.vec_env import TorchArm

C = sae.COORDINATOR


def zero(env) -> dict:
    acts = {a: np.zeros(6, np.float32) for a in env.segment_agents}
    acts[C] = env.tip_positions.astype(np.float32)
    return acts


def test_config_defaults_and_bad_values():
    cfg = sae.make_config()
    assert (cfg.num_obstacles, cfg.obstacle_radius, cfg.obstacle_placement, cfg.max_obstacles, cfg.obstacle_slots,
            cfg.collision_penalty, cfg.terminate_on_collision, cfg.self_collision) == \
        (0, (0.15, 0.35), "path", 4, 2, 1.0, False, False)
    assert (cfg.joint_failures, cfg.failure_mode, cfg.failure_step, cfg.observe_failures) == (0, "stuck", 0, False)
    for bad, field in [({"num_obstacles": 5}, "num_obstacles"), ({"num_obstacles": -1}, "num_obstacles"),
                       ({"obstacle_radius": (0.3, 0.1)}, "obstacle_radius"), ({"obstacle_radius": (0, 1)},
                                                                                "obstacle_radius"),
                       ({"obstacle_placement": "x"}, "obstacle_placement"), ({"joint_failures": 25}, "joint_failures"),
                       ({"failure_mode": "limp"}, "failure_mode"), ({"failure_step": -1}, "failure_step"),
                       ({"arm": sae.ArmSpec(obstacles=((1, 1, 1, 0.1),) * 3), "num_obstacles": 2}, "num_obstacles")]:
        with pytest.raises(ValueError, match=field):
            sae.parallel_env(**bad)
    sae.parallel_env(backend="mujoco", failure_mode="limp", joint_failures=1)  # limp is MuJoCo's


@pytest.mark.parametrize("n", [1, 2, 4, 7])
def test_spaces_with_obstacles_and_failures(n):
    env = sae.parallel_env(num_segments=n, num_obstacles=2, joint_failures=2, observe_failures=True)
    assert env.observation_space("segment_0").shape == (15 + 20 + 2 * 6 + 6,)
    assert env.observation_space(C).shape == (6 * n + 8 + 4 * 5,)
    assert env.state_space.shape == (12 * n + 4 + 4 * 4 + 6 * n,)
    assert all(env.observation_space(a) == env.observation_space("segment_0") for a in env.segment_agents)
    plain = sae.parallel_env(num_segments=n)
    assert plain.observation_space("segment_0").shape == (35,) and plain.state_space.shape == (12 * n + 4,)
    parallel_api_test(env, num_cycles=40)


def test_fixed_obstacles_are_slots_and_options_without_slots_are_checked():
    arm = sae.ArmSpec(num_segments=2, obstacles=((0.6, 0.0, 1.0, 0.2),))
    env = sae.parallel_env(arm=arm)
    obs, infos = env.reset(seed=0)
    assert np.allclose(obs[C][-20:-15], [1.0, 0.6, 0.0, 1.0, 0.2]) and not obs[C][-15:].any()
    assert np.allclose(env.state()[28:32], [0.6, 0.0, 1.0, 0.2])
    # no slots configured: obstacles given at reset are simulated and checked, not observed
    free = sae.parallel_env(num_segments=1, max_cycles=30)
    obs, infos = free.reset(seed=0, options={"q": np.zeros(6), "obstacles": [[0.0, 0.4, 0.7, 0.2]]})
    assert obs["segment_0"].shape == (35,) and infos[C]["min_clearance"] == pytest.approx(0.4 - 0.2 - 0.03)
    assert sae.parallel_env(num_segments=1).reset(seed=0)[1][C]["min_clearance"] == np.inf


def _swept(n=1):
    """An arm bending from straight to a goal pose in six delta steps, and an obstacle in the middle of its sweep."""
    kin = sae.ArmKinematics(sae.ArmSpec(num_segments=n))
    q_goal = np.tile([0.0, 0.6, 0.0, 0.6, 0.0, 0.6], n)
    mid = kin.joint_points(q_goal / 2)
    centre = (mid[3] + mid[4]) / 2 + np.array([0.0, 0.0, 0.0])
    return q_goal, kin.tip_positions(q_goal)[-1], np.array([[*centre, 0.04]])


def test_success_needs_an_episode_without_collision():
    q_goal, goal, sphere = _swept()
    for obstacles, collides in ((sphere, True), (np.zeros((0, 4)), False)):
        env = sae.parallel_env(num_segments=1, terminate_on_success=False, max_cycles=12)
        obs, infos = env.reset(seed=0, options={"q": np.zeros(6), "goal": goal, "obstacles": obstacles})
        assert not infos[C]["collision"]
        seen = []
        for _ in range(10):
            delta = np.clip((q_goal - env.joint_angles) / 0.1, -1, 1).astype(np.float32)
            obs, rewards, terms, truncs, infos = env.step({"segment_0": delta, C: env.tip_positions})
            seen.append(infos["segment_0"]["collision"])
        assert any(seen) == collides and infos[C]["distance_to_goal"] < 0.05
        assert infos[C]["is_success"] == (not collides) and infos["segment_0"]["is_success"] == (not collides)


def test_collision_penalty_and_termination():
    q_goal, goal, sphere = _swept()
    runs = {}
    for name, kw, obstacles in (("free", {}, np.zeros((0, 4))), ("hit", {}, sphere),
                                ("stop", {"terminate_on_collision": True}, sphere),
                                ("cheap", {"collision_penalty": 0.0}, sphere)):
        env = sae.parallel_env(num_segments=1, terminate_on_success=False, **kw)
        env.reset(seed=0, options={"q": np.zeros(6), "goal": goal, "obstacles": obstacles})
        out = []
        while env.agents and len(out) < 10:
            delta = np.clip((q_goal - env.joint_angles) / 0.1, -1, 1).astype(np.float32)
            _, rewards, terms, _, infos = env.step({"segment_0": delta, C: env.tip_positions})
            out.append((rewards["segment_0"], rewards[C], infos[C]["collision"], terms[C]))
        runs[name] = out
    hits = [i for i, step in enumerate(runs["hit"]) if step[2]]
    assert hits
    for i, (free, hit, cheap) in enumerate(zip(runs["free"], runs["hit"], runs["cheap"], strict=False)):
        penalty = 1.0 if i in hits else 0.0
        assert hit[0] == pytest.approx(free[0] - penalty) and cheap[0] == pytest.approx(free[0])
    assert len(runs["stop"]) == hits[0] + 1 and runs["stop"][-1][3]  # terminated on the first collision


def test_placement_keeps_clear_of_the_start_pose_base_and_goal():
    for placement in ("path", "workspace"):
        cfg = sae.make_config(num_segments=4, num_obstacles=3, obstacle_placement=placement)
        arm = TorchArm(cfg, 512, dtype=torch.float64, seed=1)
        e = arm.engine
        present = e.sphere_present > 0
        assert float(present[:, :3].float().mean()) > 0.99 and not bool(present[:, 3].any())
        start = arm.fk.frames_and_local(e.q.reshape(512, -1), joints=True)[2]
        clear = geometry.link_obstacle_clearance(start, 0.03, e.spheres, present)
        assert float(clear.min()) > MARGIN
        centre, radius = e.spheres[..., :3], e.spheres[..., 3]
        lo, hi = cfg.obstacle_radius
        assert bool(((radius >= lo) & (radius <= hi))[present].all())
        assert bool((centre.norm(dim=-1) - radius > MARGIN)[present].all())
        assert bool(((centre - e.goal[:, None]).norm(dim=-1) - radius > MARGIN)[present].all())
        if placement == "path":  # centres near the line from the start end effector to the goal (a few arms, whose
            s, g = start[:, -1][:, None], e.goal[:, None]  # goal lies along the start pose, take workspace ones)
            t = (((centre - s) * (g - s)).sum(-1) / ((g - s) ** 2).sum(-1)).clamp(0, 1)
            off = (s + t[..., None] * (g - s) - centre).norm(dim=-1)
            assert float((off[present] <= 0.1 * 3**0.5 + 1e-9).float().mean()) > 0.95


def test_single_env_and_batch_agree_on_collisions():
    cfg = dict(num_segments=3, num_obstacles=4, max_obstacles=4, obstacle_slots=3, self_collision=True,
               arm=sae.ArmSpec(num_segments=3, floor=True), obstacle_placement="workspace")
    env = sae.parallel_env(**cfg)
    batch = TorchArm(sae.make_config(**cfg), 1, dtype=torch.float64).engine
    rng = np.random.default_rng(0)
    collisions = 0
    for ep in range(20):
        env.reset(seed=ep)
        e = env._engine
        for _ in range(10):
            q = rng.uniform(-1.5, 1.5, (1, 3, 6))
            e.q[...] = q
            e.refresh()
            batch.record[...] = torch.as_tensor(e.record)
            for name in ("spheres", "sphere_present", "geom_spheres"):
                getattr(batch, name)[...] = torch.as_tensor(getattr(e, name))
            batch.checks = True
            batch.refresh()
            assert bool(e.collision[0]) == bool(batch.collision[0])
            np.testing.assert_allclose(e.min_clearance, batch.min_clearance.numpy(), atol=1e-6)
            np.testing.assert_allclose(e.record, batch.record.numpy(), atol=1e-6)  # the segments' obstacle slots
            collisions += bool(e.collision[0])
    assert 0 < collisions < 200


@pytest.mark.skipif(not kernels.available(), reason="numba not installed")
@pytest.mark.parametrize("dtype", [None, torch.float32, torch.float64])  # None: the single env (numpy)
@pytest.mark.parametrize("floor", [False, True])
def test_compiled_checks_equal_the_array_code(dtype, floor, monkeypatch):
    """The compiled kernels (hazards' single-env and batched checks, the torch FK's joint points) give what the
    array code gives: collisions, clearances and obstacle slots, whole batches and partial resets."""
    cfg = dict(num_segments=3, num_obstacles=3, max_obstacles=4, obstacle_slots=3, obstacle_placement="workspace",
               arm=sae.ArmSpec(num_segments=3, floor=floor))

    def run(compiled: bool) -> list:
        if not compiled:
            monkeypatch.setattr(torch_kinematics, "_kernels", lambda q: None)
        rng, out = np.random.default_rng(0), []
        if dtype is None:
            env = sae.parallel_env(**cfg)
            for ep in range(8):
                env.reset(seed=ep)
                e = env._engine
                if not compiled:
                    e.fused = ""
                for _ in range(10):
                    e.q[...] = rng.uniform(-1.5, 1.5, (1, 3, 6))
                    e.refresh()
                    out.append([np.array(x) for x in (e.collision_row, e.min_clearance, e.record, e.collided)])
        else:
            e = TorchArm(sae.make_config(**cfg), 64, dtype=dtype, seed=1).engine
            if not compiled:
                e.fused = ""
            for _ in range(8):
                e.q[...] = torch.as_tensor(rng.uniform(-1.5, 1.5, tuple(e.q.shape)), dtype=dtype)
                e.refresh()
                out.append([x.clone().numpy() for x in (e.collision_row, e.min_clearance, e.record, e.points)])
                e.reset(torch.arange(0, 64, 3))
                out.append([x.clone().numpy() for x in (e.collision_row, e.min_clearance, e.record, e.points)])
        monkeypatch.undo()
        return out

    fast, ref = run(True), run(False)
    tol = 2e-6 if dtype == torch.float32 else 1e-12
    hits = 0
    for a, b in zip(fast, ref, strict=True):
        np.testing.assert_array_equal(a[0], b[0])  # every segment's collision, then the arm's
        hits += int(a[0][:, -1].sum())
        for x, y in zip(a[1:], b[1:], strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=tol)
    assert hits > 0


def test_collisions_match_mujoco_contacts():
    """On the MuJoCo backend, a collision is a contact between a link and an obstacle in MuJoCo's own detection."""
    env = sae.parallel_env(num_segments=2, backend="mujoco", num_obstacles=3, obstacle_placement="workspace")
    e, backend = env._engine, env._engine.backend
    m, d = backend.model, backend.data
    links = set(np.nonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE)[0].tolist())
    rng = np.random.default_rng(1)
    agree = hits = 0
    for ep in range(40):
        env.reset(seed=ep)
        q = rng.uniform(-1.5, 1.5, 12)  # a pose away from the start, which the obstacles were placed clear of
        e.q[...] = q.reshape(1, 2, 6)
        e.refresh()
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        contact = any(len({int(c.geom1), int(c.geom2)} & links) == 1 and c.dist < 0 for c in d.contact[: d.ncon])
        ours = bool(e.min_clearance[0] < 0)
        agree += contact == ours
        hits += ours
    assert agree == 40 and hits > 0


def test_segments_observe_their_nearest_obstacles():
    env = sae.parallel_env(num_segments=2, obstacle_slots=2, max_obstacles=3,
                           arm=sae.ArmSpec(num_segments=2, obstacles=((0.5, 0, 0.5, 0.1), (0, 0.5, 1.5, 0.2),
                                                                      (3, 3, 3, 0.1))))
    obs, _ = env.reset(seed=0, options={"q": np.zeros(12)})
    r = 0.03
    for i, agent in enumerate(env.segment_agents):
        slots = obs[agent][35:47].reshape(2, 6)
        base = np.array([0, 0, i])  # straight arm: segment i's base frame is a translation by i along z
        spheres = np.array(env.cfg.arm.obstacles)
        clear = [np.linalg.norm(np.array([0.0, 0.0, np.clip(s[2], i, i + 1)]) - s[:3]) - s[3] - r for s in spheres]
        order = np.argsort(clear)[:2]
        for slot, k in zip(slots, order, strict=True):
            np.testing.assert_allclose(slot, [1, *(spheres[k, :3] - base), spheres[k, 3], clear[k]], atol=1e-5)


def test_stuck_joints_keep_their_angle_on_both_backends():
    """Stuck joints keep their angle exactly, also under MuJoCo's dynamics (a brake, not a servo that lags)."""
    for backend, tol in (("kinematic", 0.0), ("mujoco", 0.0)):
        env = sae.parallel_env(num_segments=2, backend=backend, max_cycles=40)
        obs, infos = env.reset(seed=0, options={"failed_joints": [1, 7, 8]})
        assert infos[C]["failed_joints"] == (1, 7, 8) == infos["segment_1"]["failed_joints"]
        start = env.joint_angles.copy()
        for _ in range(20):
            acts = {a: np.ones(6, np.float32) for a in env.segment_agents} | {C: env.tip_positions}
            obs, *_ = env.step(acts)
        moved = np.abs(env.joint_angles - start)
        assert moved[[1, 7, 8]].max() <= tol + 1e-12 and np.delete(moved, [1, 7, 8]).min() > 0.5


def test_failures_mid_episode_observed_and_in_the_state():
    env = sae.parallel_env(num_segments=2, joint_failures=3, failure_step=10, observe_failures=True,
                           terminate_on_success=False)
    obs, infos = env.reset(seed=4)
    assert infos[C]["failed_joints"] == () and obs["segment_0"][-6:].tolist() == [1.0] * 6
    when = None
    for t in range(1, 12):
        acts = {a: np.zeros(6, np.float32) for a in env.segment_agents} | {C: env.tip_positions}
        obs, _, _, _, infos = env.step(acts)
        if infos[C]["failed_joints"] and when is None:
            when = t
    failed = infos[C]["failed_joints"]
    assert 1 <= when <= 10 and len(failed) == 3 and list(failed) == sorted(failed)
    health = np.concatenate([obs[a][-6:] for a in env.segment_agents])
    assert np.flatnonzero(health == 0).tolist() == list(failed) and np.array_equal(env.state()[-12:], health)


def test_limp_joints_fall_under_gravity():
    env = sae.parallel_env(num_segments=1, backend="mujoco", failure_mode="limp", max_cycles=100)
    q = np.zeros(6)
    q[1] = 0.4  # tilted: gravity has a lever on joint 1
    ends = {}
    for failed in ([1], []):
        env.reset(seed=0, options={"q": q, "failed_joints": failed})
        for _ in range(30):
            env.step({"segment_0": np.zeros(6, np.float32), C: env.tip_positions})
        ends[bool(failed)] = env.joint_angles[1]
    assert abs(ends[False] - 0.4) < 0.02 and ends[True] > 0.6  # held vs fallen further over
    with pytest.raises(ValueError, match="failure_mode"):
        sae.parallel_env(failure_mode="limp")


@pytest.mark.parametrize("options, match", [
    ({"obstacles": [[0, 0, 1]]}, r"shape \(M, 4\)"), ({"obstacles": [[0, 0, np.nan, 0.1]]}, "finite"),
    ({"obstacles": [[2, 2, 2, 0.0]]}, "radius"), ({"obstacles": [[0, 0, 1.5, 0.1]]}, "start pose"),
    ({"obstacles": [[0.05, 0, -0.2, 0.2]]}, "start pose|base"), ({"obstacles": [[2, 2, 2, 0.1]] * 5}, "max_obstacles"),
    ({"obstacles": [[1.0, 0, 0.5, 0.3]], "goal": [0.8, 0.0, 0.6]}, "goal"),
    ({"failed_joints": [3, 12]}, "0..11"), ({"failed_joints": [1, 1]}, "twice"),
    ({"failed_joints": [0.5]}, "joint indices"),
])
def test_bad_reset_options_leave_the_env_as_it_was(options, match):
    env = sae.parallel_env(num_segments=2, num_obstacles=1)
    twin = sae.parallel_env(num_segments=2, num_obstacles=1)
    env.reset(seed=3)
    twin.reset(seed=3)
    if "obstacles" in options:  # (from the straight pose)
        options = {**options, "q": np.zeros(12)}
    with pytest.raises(ValueError, match=r"reset options\['(obstacles|failed_joints)'\].*(" + match + ")"):
        env.reset(options=options)
    for _ in range(3):
        a, b = env.step(zero(env)), twin.step(zero(twin))
        np.testing.assert_array_equal(a[0]["segment_1"], b[0]["segment_1"])
    np.testing.assert_array_equal(env.state(), twin.state())
    # and the generator is where it was: the next random episode is the twin's
    np.testing.assert_array_equal(env.reset()[0][C], twin.reset()[0][C])


def test_random_obstacles_and_failures_follow_the_seed_and_pickle():
    cfg = dict(num_segments=3, num_obstacles=2, joint_failures=2, failure_step=8, observe_failures=True,
               terminate_on_success=False)
    a, b = sae.parallel_env(**cfg), sae.parallel_env(**cfg)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    assert np.array_equal(oa[C], ob[C]) and not np.array_equal(oa[C], sae.parallel_env(**cfg).reset(seed=12)[0][C])
    rng = np.random.default_rng(0)

    def actions():
        return {x: rng.uniform(-1, 1, 6).astype(np.float32) for x in a.segment_agents} | {C: a.tip_positions}

    for _ in range(3):
        acts = actions()
        ra, rb = a.step(acts), b.step(acts)
        assert all(np.array_equal(ra[0][x], rb[0][x]) for x in a.agents) and ra[4] == rb[4]
    c = pickle.loads(pickle.dumps(a))  # (before the failures, which come at a step in 1..8)
    for _ in range(8):
        acts = actions()
        ra, rc = a.step(acts), c.step(acts)
        assert all(np.array_equal(ra[0][x], rc[0][x]) for x in a.agents) and ra[4] == rc[4]
    assert len(ra[4][C]["failed_joints"]) == 2 and np.array_equal(a.state(), c.state())
    torch.set_num_threads(1)
    v1, v2 = (sae.FlatArmVecEnv(16, num_segments=2, seed=5, **{k: v for k, v in cfg.items() if k != "num_segments"})
              for _ in range(2))
    assert torch.equal(v1.engine.spheres, v2.engine.spheres) and torch.equal(v1.engine.fail_at, v2.engine.fail_at)


def test_gymnasium_view_has_obstacles_and_failures():
    env = gym.make("SegmentedArmReach-v0", num_segments=2, num_obstacles=2, joint_failures=1)
    obs, info = env.reset(seed=0)
    assert obs["observation"].shape == (18 + 4 * 5 + 12,) == env.observation_space["observation"].shape
    assert {"collision", "min_clearance", "failed_joints"} <= set(info) and len(info["failed_joints"]) == 1
    obs, reward, *_, info = env.step(env.action_space.sample())
    expected = env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    assert reward == pytest.approx(float(expected))


def test_obstacles_render_in_their_colour():
    env = sae.parallel_env(num_segments=2, render_mode="rgb_array", render_width=160, render_height=160)
    env.reset(seed=0, options={"q": np.zeros(12), "obstacles": [[0.6, 0.0, 1.2, 0.3]]})
    img = env.render().astype(int)
    purple = (img[..., 2] > img[..., 1] + 40) & (img[..., 0] > img[..., 1] + 20)
    assert purple.sum() > 50
    env.close()


def test_record_declarations_with_slots():
    shape = record.Shape(3, 1, 2, 4, True, True)
    rec = record.Record(shape)
    assert rec.segment.shape == (3, 15 + 20 + 12 + 6) and rec.coordinator.shape == (6 * 3 + 8 + 20,)
    assert rec.state_size == 12 * 3 + 4 + 16 + 18
