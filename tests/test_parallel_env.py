"""The PettingZoo view: PettingZoo's own API tests, determinism, pickling, task semantics."""

import pickle
import types
from functools import partial

import numpy as np
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import segmented_arm_env as sae
from segmented_arm_env.views.multiagent import COORDINATOR

SIZES = [1, 2, 4, 7]


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
@pytest.mark.parametrize("n", SIZES)
def test_pettingzoo_api(n, backend):
    cycles = 400 if backend == "kinematic" else 120
    parallel_api_test(sae.parallel_env(num_segments=n, backend=backend, max_cycles=50), num_cycles=cycles)
    api_test(sae.env(num_segments=n, backend=backend, max_cycles=50), num_cycles=cycles // 4)
    module = types.SimpleNamespace(parallel_env=partial(sae.parallel_env, num_segments=n, backend=backend),
                                   env=partial(sae.env, num_segments=n, backend=backend))
    max_cycles_test(module)
    state_test(sae.env(num_segments=n, backend=backend, max_cycles=30),
               sae.parallel_env(num_segments=n, backend=backend, max_cycles=30))


@pytest.mark.parametrize("n", [1, 4])
def test_pettingzoo_seed_tests(n):
    parallel_seed_test(partial(sae.parallel_env, num_segments=n))
    seed_test(partial(sae.env, num_segments=n), num_cycles=50)


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
@pytest.mark.parametrize("n", [1, 4])
def test_render_rgb_array(n, backend):
    def make(render_mode):  # PettingZoo's render_test restricted to rgb_array (no display here)
        env = sae.env(num_segments=n, backend=backend, render_mode=render_mode, render_width=64, render_height=48)
        env.metadata = {**env.metadata, "render_modes": ["rgb_array"]}
        return env

    render_test(make, custom_tests={"rgb_array": lambda frame: frame.shape == (48, 64, 3) and frame.dtype == np.uint8})


def test_render_draws_goal_marker():
    env = sae.parallel_env(num_segments=2, render_mode="rgb_array", render_width=96, render_height=96)
    env.reset(seed=0)
    frame = env.render()
    green = (frame[..., 1].astype(int) - frame[..., 0] > 80) & (frame[..., 1].astype(int) - frame[..., 2] > 80)
    assert green.any(), "the goal marker is drawn"
    env.close()


def test_module_api_names_and_spaces():
    env = sae.parallel_env(num_segments=3)
    assert env.possible_agents == ["coordinator_0", "segment_0", "segment_1", "segment_2"]
    spaces = {id(env.observation_space(a)) for a in env.possible_agents[1:]}
    assert len(spaces) == 1, "every segment shares one observation space"
    assert env.action_space("segment_1").shape == (6,)
    assert env.action_space(COORDINATOR).shape == (3, 3)
    assert sae.raw_env(num_segments=2).possible_agents[0] == COORDINATOR
    # the segment spaces' shapes do not depend on N: a policy runs unchanged on N + 1 segments (with base-frame
    # sub-goals the bounds do not either; world-frame ones are seen from a moving base, within bounds that grow with N)
    nine = sae.parallel_env(num_segments=9).observation_space("segment_0")
    assert nine.shape == env.observation_space("segment_0").shape
    base = [sae.parallel_env(num_segments=n, subgoal_frame="base").observation_space("segment_0") for n in (3, 9)]
    assert base[0] == base[1]
    with pytest.raises(ValueError, match="unknown agent"):
        env.observation_space("segment_3")


def rollout(env, seed, steps, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos)]
    for _ in range(steps):
        acts = {a: env.action_space(a).sample() if a == COORDINATOR and env.cfg.coordinator_action == "discrete"
                else rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) * (1 if a != COORDINATOR else 3)
                for a in env.agents}
        out = env.step(acts)
        trace.append(out)
        if not env.agents:
            obs, infos = env.reset()
            trace.append((obs, infos))
    return trace


def assert_same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=False):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


@pytest.mark.parametrize("cfg", [{}, {"subgoal_source": "random"}, {"backend": "mujoco", "num_segments": 2}])
def test_multistep_determinism(cfg):
    kw = {"max_cycles": 60, **cfg}
    steps = 500
    one = rollout(sae.parallel_env(**kw), 7, steps)
    two = rollout(sae.parallel_env(**kw), 7, steps)
    assert_same(one, two)
    other = sae.parallel_env(**kw)
    other.reset(seed=8)
    first = sae.parallel_env(**kw)
    first.reset(seed=7)
    assert not np.allclose(first.goal, other.goal), "a different seed gives a different goal"


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_pickle_round_trip_mid_episode(backend):
    env = sae.parallel_env(num_segments=3, backend=backend, max_cycles=500, subgoal_source="random")
    rollout(env, 3, 25)
    clone = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(5)
    for _ in range(30):
        acts = {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}
        assert_same(env.step(acts), clone.step(acts))
    np.testing.assert_array_equal(env.state(), clone.state())


def test_state_layout():
    n = 3
    env = sae.parallel_env(num_segments=n)
    env.reset(seed=1)
    s = env.state()
    assert s.shape == env.state_space.shape and s.dtype == np.float32
    np.testing.assert_allclose(s[: 6 * n], env.joint_angles, atol=1e-6)
    np.testing.assert_allclose(s[6 * n : 9 * n], env.tip_positions.reshape(-1), atol=1e-6)
    np.testing.assert_allclose(s[9 * n : 9 * n + 3], env.goal, atol=1e-6)
    kin = sae.ArmKinematics(env.cfg.arm)
    np.testing.assert_allclose(kin.tip_positions(env.joint_angles), env.tip_positions, atol=1e-12)


def test_goal_is_reachable_and_success_terminates():
    env = sae.parallel_env(num_segments=2, goal_tolerance=0.05)
    for seed in range(20):
        env.reset(seed=seed)
        assert np.linalg.norm(env.goal) <= env.cfg.arm.reach + 1e-9
    # put the goal at the current end effector: the first step (zero motion) succeeds and terminates
    env.reset(seed=0, options={"goal": [0.0, 0.0, 2.0], "q": np.zeros(12)})
    acts = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    acts[COORDINATOR] = env.tip_positions.astype(np.float32)  # sub-goals: hold where you are
    obs, rew, term, trunc, infos = env.step(acts)
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert all(i["is_success"] for i in infos.values())
    assert infos["segment_1"]["distance_to_goal"] < 1e-9
    assert rew["segment_0"] == pytest.approx(1.0)  # dense: -0 distance + success bonus


def test_truncation_at_max_cycles():
    env = sae.parallel_env(num_segments=1, max_cycles=5)
    env.reset(seed=0, options={"goal": [0.0, 0.9, 0.0]})
    for _k in range(5):
        _, _, term, trunc, _ = env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
    assert all(trunc.values()) and not any(term.values()) and env.agents == []


def test_coordinator_period_and_window_reward():
    env = sae.parallel_env(num_segments=2, subgoal_period=3, max_cycles=50, terminate_on_success=False)
    obs, infos = env.reset(seed=0)
    n = 2
    assert obs[COORDINATOR][6 * n + 6] == 1.0 and infos[COORDINATOR]["acting"]
    far = np.array([[0.5, 0.5, 0.5], [1.0, 1.0, 0.5]], np.float32)
    seg0 = {a: np.zeros(6, np.float32) for a in env.segment_agents}
    obs, rew, *_, infos = env.step({COORDINATOR: far, **seg0})
    np.testing.assert_allclose(env.subgoals, far, atol=1e-6)  # applied at a decision step
    assert infos[COORDINATOR]["decided"] and not infos[COORDINATOR]["acting"]
    np.testing.assert_allclose(infos["segment_0"]["subgoal_distance"],
                               np.linalg.norm(env.tip_positions[0] - far[0]), atol=1e-9)
    ignored = far + 0.3
    window = [rew[COORDINATOR]]
    for _k in range(2):  # steps 1, 2: the coordinator's action is ignored
        obs, rew, *_, infos = env.step({COORDINATOR: ignored, **seg0})
        np.testing.assert_allclose(env.subgoals, far, atol=1e-6)
        window.append(rew[COORDINATOR])
    assert window[:2] == [0.0, 0.0], "window reward is paid when the window closes"
    assert window[2] == pytest.approx(-(infos["segment_0"]["distance_to_goal"] * 3), rel=1e-9)
    assert obs[COORDINATOR][6 * n + 6] == 1.0, "observation says the next action is applied"
    obs, rew, *_, infos = env.step({COORDINATOR: ignored, **seg0})
    np.testing.assert_allclose(env.subgoals, ignored, atol=1e-6)


def test_all_subgoals_reached_triggers_decision():
    env = sae.parallel_env(num_segments=2, subgoal_period=50, max_cycles=100)
    env.reset(seed=0)
    hold = env.tip_positions.astype(np.float32)
    zero = {a: np.zeros(6, np.float32) for a in env.segment_agents}
    obs, *_, infos = env.step({COORDINATOR: hold, **zero})
    assert all(infos[a]["subgoal_reached"] for a in env.segment_agents)
    assert infos[COORDINATOR]["acting"], "all reached: the coordinator decides again next step"


def test_discrete_coordinator_moves_subgoals_along_a_direction():
    env = sae.parallel_env(num_segments=2, coordinator_action="discrete", subgoal_step=0.2)
    env.reset(seed=0)
    tips = env.tip_positions
    zero = {a: np.zeros(6, np.float32) for a in env.segment_agents}
    env.step({COORDINATOR: 6, **zero})  # -z
    np.testing.assert_allclose(env.subgoals, tips - np.array([[0, 0, 0.1], [0, 0, 0.2]]), atol=1e-9)
    assert env.action_space(COORDINATOR).n == 7


def test_random_subgoals_are_held_in_the_segment_base_frame():
    env = sae.parallel_env(num_segments=3, subgoal_source="random", subgoal_timeout=1000, max_cycles=100)
    obs, _ = env.reset(seed=4)
    before = {a: obs[a][9:12].copy() for a in env.segment_agents}
    rng = np.random.default_rng(0)
    for _ in range(5):
        acts = {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}
        obs, *_, infos = env.step(acts)
    for a in env.segment_agents:
        if not infos[a]["subgoal_reached"]:
            np.testing.assert_allclose(obs[a][9:12], before[a], atol=1e-5)  # fixed in its own base frame
        # every random sub-goal is a reachable tip of that segment alone
        assert np.linalg.norm(obs[a][9:12]) <= env.cfg.arm.segment.reach + 1e-6
    # random sub-goals: the env sets them, the segments are all the agents (one space)
    assert COORDINATOR not in obs and env.possible_agents == env.segment_agents


def test_base_frame_subgoals_are_held_in_the_segment_base_frame():
    """subgoal_frame="base": the coordinator's action is each tip's target in its own base frame, held there."""
    n = 3
    env = sae.parallel_env(num_segments=n, subgoal_frame="base", subgoal_period=1000, max_cycles=100)
    obs, infos = env.reset(seed=2)
    space = env.action_space(COORDINATOR)
    assert space.shape == (n, 3) and np.isclose(space.high.max(), env.cfg.arm.segment.reach)
    for a in env.segment_agents:  # before the coordinator speaks, every segment holds its tip
        np.testing.assert_allclose(obs[a][9:12], obs[a][6:9], atol=1e-6)
        assert infos[a]["subgoal_distance"] < 1e-9
    target = np.tile([0.3, -0.2, 0.8], (n, 1)).astype(np.float32)
    rng = np.random.default_rng(0)
    for t in range(6):
        acts = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in env.segment_agents}
        acts[COORDINATOR] = target if t == 0 else rng.uniform(-1, 1, (n, 3)).astype(np.float32)  # later: ignored
        obs, *_, infos = env.step(acts)
        for i, a in enumerate(env.segment_agents):
            np.testing.assert_allclose(obs[a][9:12], target[i], atol=1e-6)  # fixed in its own base frame
            base = np.eye(4) if i == 0 else env._engine.frames[0, i - 1]
            world = base[:3, :3] @ target[i] + base[:3, 3]  # ... and so it moves with the segments above
            np.testing.assert_allclose(env.subgoals[i], world, atol=1e-9)
            assert np.isclose(infos[a]["subgoal_distance"], np.linalg.norm(env.tip_positions[i] - world))
    with pytest.raises(ValueError, match="subgoal_frame"):
        sae.parallel_env(subgoal_frame="tip")


def test_segment_observation_is_local_and_has_neighbour_slots():
    env = sae.parallel_env(num_segments=3, max_cycles=10)
    obs, _ = env.reset(seed=2)
    q = env.joint_angles.reshape(3, 6)
    frames = sae.ArmKinematics(env.cfg.arm).tip_frames(env.joint_angles)
    base1 = frames[0]
    tip1_local = base1[:3, :3].T @ (frames[1][:3, 3] - base1[:3, 3])
    sub1_local = base1[:3, :3].T @ (env.subgoals[1] - base1[:3, 3])
    o = obs["segment_1"]
    np.testing.assert_allclose(o[:6], q[1], atol=1e-6)
    np.testing.assert_allclose(o[6:9], tip1_local, atol=1e-5)
    np.testing.assert_allclose(o[9:12], sub1_local, atol=1e-5)
    np.testing.assert_allclose(o[12:15], o[9:12] - o[6:9], atol=1e-5)
    prev, nxt = o[15:25], o[25:35]
    assert prev[0] == 1 and nxt[0] == 1
    np.testing.assert_allclose(prev[1:7], q[0], atol=1e-6)
    np.testing.assert_allclose(nxt[1:7], q[2], atol=1e-6)
    np.testing.assert_allclose(prev[7:10], obs["segment_0"][12:15], atol=1e-6)  # the neighbour's own error
    np.testing.assert_allclose(nxt[7:10], obs["segment_2"][12:15], atol=1e-6)
    first, last = obs["segment_0"], obs["segment_2"]
    assert first[15] == 0 and not first[15:25].any(), "segment 0 has no previous neighbour"
    assert last[25] == 0 and not last[25:35].any(), "the last segment has no next neighbour"


@pytest.mark.parametrize("mode", ["dense", "sparse", "progress"])
def test_reward_modes(mode):
    env = sae.parallel_env(num_segments=1, reward_mode=mode, max_cycles=10)
    env.reset(seed=0, options={"goal": [0.0, 0.8, 0.2], "q": np.zeros(6)})
    target = np.array([[0.0, 0.5, 0.5]], np.float32)
    d0 = np.linalg.norm(env.tip_positions[0] - target[0])
    act = np.array([0.5, 0, 0, 0, 0, 0], np.float32)
    _, rew, *_, infos = env.step({COORDINATOR: target, "segment_0": act})
    d = infos["segment_0"]["subgoal_distance"]
    tol = env.cfg.goal_tolerance

    def psi(x):
        return x + 4 * tol * np.log(1 + x / tol)

    expected = {"dense": -d, "sparse": -1.0, "progress": env.cfg.progress_scale * (psi(d0) - psi(d))}[mode]
    assert rew["segment_0"] == pytest.approx(expected, rel=1e-6)


def test_discrete_subgoals_stay_in_the_spaces():
    env = sae.parallel_env(num_segments=2, coordinator_action="discrete", subgoal_period=1)
    env.reset(seed=0, options={"q": np.zeros(12)})  # fully stretched: +z would leave the reach box
    zero = {a: np.zeros(6, np.float32) for a in env.segment_agents}
    obs, *_ = env.step({COORDINATOR: 5, **zero})
    assert env.subgoals[:, 2].max() <= env.cfg.arm.reach
    assert env.observation_space(COORDINATOR).contains(obs[COORDINATOR])
    assert env.state_space.contains(env.state())


@pytest.mark.parametrize("cfg", [{}, {"subgoal_frame": "base"}, {"coordinator_action": "discrete"},
                                 {"coordinator_action": "discrete", "subgoal_frame": "base"},
                                 {"subgoal_source": "random"}])
def test_random_play_stays_in_the_spaces(cfg):
    """Whatever the coordinator asks for (sampled from its own action space), every observation and the state stay
    inside their spaces (base-frame targets reach further than the arm: each is a box around its base)."""
    env = sae.parallel_env(num_segments=3, max_cycles=150, subgoal_period=1, **cfg)
    for seed in range(2):
        obs, _ = env.reset(seed=seed)
        for space in env.action_spaces.values():
            space.seed(seed)
        while env.agents:
            assert all(env.observation_space(a).contains(o) for a, o in obs.items())
            assert env.state_space.contains(env.state())
            obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


def test_no_neighbour_slots():
    env = sae.parallel_env(num_segments=3, neighbor_depth=0)
    obs, _ = env.reset(seed=0)
    assert obs["segment_1"].shape == (15,) == env.observation_space("segment_1").shape


def test_absolute_action_mode_maps_to_joint_range():
    env = sae.parallel_env(num_segments=1, action_mode="absolute", max_joint_step=10.0)
    env.reset(seed=0)
    env.step({COORDINATOR: env.tip_positions.astype(np.float32), "segment_0": np.ones(6, np.float32)})
    np.testing.assert_allclose(env.joint_angles, np.full(6, np.pi / 2), atol=1e-12)


def test_random_subgoal_is_redrawn_after_being_held():
    env = sae.parallel_env(num_segments=1, subgoal_source="random", subgoal_hold=3, subgoal_timeout=1000)
    obs, _ = env.reset(seed=0, options={"q": np.zeros(6)})
    e = env._engine
    e.subgoal_local[...] = e.tip_local  # put the sub-goal exactly at the tip: reached at once
    e.refresh()
    zero = {"segment_0": np.zeros(6, np.float32)}  # (random sub-goals: no coordinator agent)
    goals = []
    for _ in range(5):
        obs, *_, infos = env.step(zero)
        assert infos["segment_0"]["subgoal_reached"] or len(goals) == 4
        goals.append(obs["segment_0"][9:12].copy())
    for k in range(3):  # held for subgoal_hold more steps, then redrawn
        np.testing.assert_allclose(goals[k], goals[0], atol=1e-6)
    assert not np.allclose(goals[3], goals[0])
    assert int(e.subgoal_hits.sum()) == 1 and int(e.subgoal_misses.sum()) == 0


def test_action_penalty_is_subtracted_from_segment_rewards():
    rewards = []
    for pen in (0.0, 0.5):
        env = sae.parallel_env(num_segments=1, action_penalty=pen)
        env.reset(seed=0, options={"q": np.zeros(6)})
        act = np.array([0.5, -1.0, 0, 0, 0, 2.0], np.float32)  # 2.0 is clipped to 1 before the penalty
        _, rew, *_ = env.step({COORDINATOR: env.tip_positions.astype(np.float32), "segment_0": act})
        rewards.append(rew)
    assert rewards[1]["segment_0"] == pytest.approx(rewards[0]["segment_0"] - 0.5 * (0.25 + 1 + 1) / 6)
    assert rewards[1][COORDINATOR] == rewards[0][COORDINATOR], "the global reward is the task's, unpenalised"


def test_hold_penalty_applies_only_within_tolerance():
    act = np.full(6, 0.01, np.float32)  # a tiny move keeps the tip on its sub-goal; a big one leaves it
    for move, within in ((act, True), (np.ones(6, np.float32), False)):
        rewards = []
        for pen in (0.0, 2.0):
            env = sae.parallel_env(num_segments=1, hold_penalty=pen)
            env.reset(seed=0, options={"q": np.zeros(6)})
            _, rew, _, _, infos = env.step({COORDINATOR: env.tip_positions.astype(np.float32), "segment_0": move})
            rewards.append(rew["segment_0"])
        assert infos["segment_0"]["subgoal_reached"] is within
        expected = rewards[0] - 2.0 * float(np.mean(move**2)) * within
        assert rewards[1] == pytest.approx(expected, rel=1e-6)


def test_precision_bonus_and_still_penalty_follow_the_kernel():
    """precision_bonus * (1 - tanh(d / r)) is added, still_penalty * mean(a^2) * (1 - tanh(d / r)) subtracted, on the
    segments' rewards only; the defaults leave the rewards as they were."""
    assert sae.make_config().precision_bonus == 0.0 and sae.make_config().still_penalty == 0.0
    for move in (np.full(6, 0.01, np.float32), np.ones(6, np.float32)):
        out = {}
        for cfg in ({}, {"precision_bonus": 1.5, "precision_radius": 0.1}, {"still_penalty": 3.0,
                                                                             "precision_radius": 0.1}):
            env = sae.parallel_env(num_segments=1, **cfg)
            env.reset(seed=0, options={"q": np.zeros(6)})
            _, rew, _, _, infos = env.step({COORDINATOR: env.tip_positions.astype(np.float32), "segment_0": move})
            out[len(out)] = (rew, infos["segment_0"]["subgoal_distance"])
        (base, d), (bonus, _), (still, _) = out[0], out[1], out[2]
        k = 1.0 - np.tanh(d / 0.1)
        assert bonus["segment_0"] == pytest.approx(base["segment_0"] + 1.5 * k, rel=1e-5)
        assert still["segment_0"] == pytest.approx(base["segment_0"] - 3.0 * float(np.mean(move**2)) * k, rel=1e-5)
        assert bonus[COORDINATOR] == still[COORDINATOR] == base[COORDINATOR]


def test_limit_penalty_is_a_soft_barrier_at_the_joint_limits():
    """limit_penalty * mean(((|u| - margin)^+ / (1 - margin))^2) is subtracted from the segments' rewards only, u the
    angles scaled to [-1, 1] over their ranges (after the step); 0 by default and inside the margin."""
    assert sae.make_config().limit_penalty == 0.0
    q = np.array([1.5, -1.5, 0.0, 0.5, 1.2, -1.4])
    u = (q + 0.01 * np.sign(q)) / (np.pi / 2)  # (a delta action of 0.1 moves each joint 0.01 away from zero)
    out = []
    for cfg in ({}, {"limit_penalty": 2.0, "limit_margin": 0.5}):
        env = sae.parallel_env(num_segments=2, **cfg)
        env.reset(seed=0, options={"q": np.r_[q, np.zeros(6)]})
        move = {f"segment_{i}": (0.1 * np.sign(q) * (1 - i)).astype(np.float32) for i in range(2)}
        out.append(env.step({COORDINATOR: env.tip_positions.astype(np.float32), **move})[1])
    over = np.clip((np.abs(u) - 0.5) / 0.5, 0, None)
    assert out[1]["segment_0"] == pytest.approx(out[0]["segment_0"] - 2.0 * float(np.mean(over**2)), rel=1e-5)
    assert out[1]["segment_1"] == pytest.approx(out[0]["segment_1"])  # (all joints at 0: inside the margin)
    assert out[1][COORDINATOR] == out[0][COORDINATOR]


def test_overdrive_penalty_costs_the_command_the_joints_do_not_follow():
    """overdrive_penalty * mean(w^2), w each raw command (units of max_joint_step) minus the motion it got: the part
    beyond [-1, 1] and the part a joint limit absorbed; segments only, 0 by default."""
    assert sae.make_config().overdrive_penalty == 0.0
    q = np.array([1.55, -1.5, 0.0, 0.5, 0.0, 0.0])  # joint 0 is 0.0208 from its upper limit
    a = np.array([1.0, -3.0, 0.5, 0.0, 2.0, 0.0], dtype=np.float32)
    out = []
    for cfg in ({}, {"overdrive_penalty": 2.0}):
        env = sae.parallel_env(num_segments=2, **cfg)
        env.reset(seed=0, options={"q": np.r_[q, np.zeros(6)]})
        out.append(env.step({COORDINATOR: env.tip_positions.astype(np.float32), "segment_0": a,
                             "segment_1": np.zeros(6, np.float32)})[1])
    moved = np.array([(np.pi / 2 - 1.55) / 0.1, -0.7079632679, 0.5, 0.0, 1.0, 0.0])  # (joint 1: to its lower limit)
    w = a - moved
    assert out[1]["segment_0"] == pytest.approx(out[0]["segment_0"] - 2.0 * float(np.mean(w**2)), rel=1e-5)
    assert out[1]["segment_1"] == pytest.approx(out[0]["segment_1"])
    assert out[1][COORDINATOR] == out[0][COORDINATOR]


@pytest.mark.parametrize("bad", [{"precision_radius": 0.0}, {"precision_bonus": -1.0}, {"still_penalty": float("nan")},
                                 {"limit_penalty": -1.0}, {"limit_margin": 1.0},
                                 {"overdrive_penalty": -0.5}])
def test_precision_settings_are_validated(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        sae.make_config(**bad)
