"""The batched torch engine and its rsl-rl views: equal to Pinocchio and to the single env."""

import numpy as np
import pytest
import torch

import segmented_arm_env as sae
from segmented_arm_env import ArmKinematics, ArmSpec, SegmentSpec
from segmented_arm_env.robot.torch_kinematics import TorchArmFK
from segmented_arm_env.views.vec_env import FlatArmVecEnv, LocalSegmentsVecEnv, TorchArm

SPECS = [ArmSpec(num_segments=1), ArmSpec(num_segments=4), ArmSpec(num_segments=7),
         ArmSpec(num_segments=3, segment=SegmentSpec(axes=("z", "y", "x", (0, 1, 1), "y", "z"), length=2.0))]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"N{s.num_segments}")
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-9), (torch.float32, 1e-5)])
def test_torch_fk_equals_pinocchio(spec, dtype, tol):
    kin = ArmKinematics(spec)
    q = np.random.default_rng(spec.num_segments).uniform(spec.lower, spec.upper, (64, spec.dof))
    ref = kin.batch_tip_frames(q)
    out = TorchArmFK(spec, dtype=dtype).chain_frames(torch.as_tensor(q, dtype=dtype)).numpy()
    np.testing.assert_allclose(out[:, 0], np.broadcast_to(np.eye(4), (64, 4, 4)), atol=tol)
    np.testing.assert_allclose(out[:, 1:], ref, atol=tol)



@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"N{s.num_segments}")
def test_differentiable_fk_equals_pinocchio_and_has_gradients(spec):
    """The out-of-place FK (for analytic policy gradients) gives the fast path's frames, tips and link points (the
    fast path is held to Pinocchio above), and autograd's derivatives of them match finite differences."""
    fk = TorchArmFK(spec, dtype=torch.float64)
    q = torch.as_tensor(np.random.default_rng(3).uniform(spec.lower, spec.upper, (16, spec.dof)))
    chain, local, points = fk.frames_and_local(q, joints=True)
    bases, tips, tip_local, link_points = fk.differentiable(q)
    for got, want in ((bases, chain[:, :-1]), (tips, chain[:, 1:, :, 3]), (tip_local, local), (link_points, points)):
        torch.testing.assert_close(got, want, atol=1e-12, rtol=0)
    np.testing.assert_allclose(tips.numpy(), ArmKinematics(spec).batch_tip_frames(q.numpy())[:, :, :3, 3], atol=1e-9)
    assert torch.autograd.gradcheck(lambda x: fk.differentiable(x)[3], (q[:2].clone().requires_grad_(True),))

def _copy_state(src, dst):
    """Put the numpy engine's episode state into the torch engine (so RNG draws do not matter)."""
    for name in ("record", "q_cmd", "steps", "since_decision", "decision", "coord_acc", "subgoal_age", "prev_dist"):
        value = torch.as_tensor(np.asarray(getattr(src, name)))
        getattr(dst, name)[...] = value.to(getattr(dst, name).dtype)
    dst.refresh()


@pytest.mark.parametrize("cfg", [{}, {"coordinator_action": "discrete"}, {"action_mode": "absolute"},
                                 {"reward_mode": "sparse", "neighbor_depth": 2},
                                 {"reward_mode": "progress", "action_penalty": 0.3},
                                 {"subgoal_frame": "base", "hold_penalty": 0.5},
                                 {"subgoal_frame": "base", "coordinator_action": "discrete"},
                                 {"subgoal_source": "random", "reward_mode": "progress", "subgoal_timeout": 3},
                                 {"subgoal_source": "random", "subgoal_hold": 0, "goal_tolerance": 0.5},
                                 {"subgoal_source": "random", "reward_mode": "progress", "subgoal_hold": 0,
                                  "goal_tolerance": 0.5}])
def test_torch_engine_equals_single_env_step_by_step(cfg):
    """One engine, two array libraries: the same state and actions give the same observations and rewards."""
    n = 3
    env = sae.parallel_env(num_segments=n, max_cycles=40, subgoal_period=4, **cfg)
    env.reset(seed=5)
    batch = TorchArm(env.cfg, 1, dtype=torch.float64).engine
    _copy_state(env._engine, batch)
    draws = []

    def same_draws(seed):  # both engines draw (random sub-goals) from copies of one stream
        env._arm.np_random, draws[:] = np.random.default_rng(seed), [np.random.default_rng(seed)]

    same_draws(7)
    batch.uniform = lambda shape: torch.as_tensor(draws[0].random(shape))
    rng = np.random.default_rng(0)
    for _ in range(60):
        seg = rng.uniform(-1.2, 1.2, (1, n, 6))
        coord = (rng.integers(0, 7, (1,)) if env.cfg.coordinator_action == "discrete"
                 else (env._engine.tip_local if env.cfg.subgoal_frame == "base" else env.tip_positions[None])
                 + rng.normal(0, 0.3, (1, n, 3)))
        a = env._engine.step(seg, coord)
        b = batch.step(torch.as_tensor(seg), torch.as_tensor(coord))
        # what a step reports is about the targets it was judged on (not about sub-goals redrawn after it)
        np.testing.assert_array_equal(a.subgoal_distance < env.cfg.goal_tolerance, a.subgoal_reached)
        np.testing.assert_array_equal(a.distance < env.cfg.goal_tolerance, a.success)
        for field in ("global_reward", "segment_reward", "coordinator_reward", "distance", "success",
                      "terminated", "truncated", "decided", "subgoal_reached", "subgoal_distance"):
            np.testing.assert_allclose(np.asarray(getattr(a, field), dtype=float),
                                       getattr(b, field).double().numpy(), atol=1e-9, err_msg=field)
        np.testing.assert_allclose(env._engine.segment_observations(), batch.segment_observations().numpy(),
                                   atol=1e-5)
        np.testing.assert_allclose(env._engine.coordinator_observations(),
                                   batch.coordinator_observations().numpy(), atol=1e-5)
        np.testing.assert_allclose(env._engine.states(), batch.states().numpy(), atol=1e-9)
        for engine in (env._engine, batch):  # what a step updated in place equals a recomputation from scratch
            record, prev = engine.record.copy() if engine is env._engine else engine.record.clone(), engine.prev_dist
            engine.refresh()
            np.testing.assert_allclose(np.asarray(engine.record), np.asarray(record), atol=1e-9)
            if engine.progress:
                np.testing.assert_allclose(np.asarray(engine.target_distances()), np.asarray(prev), atol=1e-9)
        if bool(a.terminated[0] | a.truncated[0]):
            env.reset(seed=int(rng.integers(1000)))
            _copy_state(env._engine, batch)
            same_draws(int(rng.integers(1000)))


@pytest.mark.parametrize("cfg", [{"subgoal_source": "random", "reward_mode": "progress"}, {},
                                 {"subgoal_frame": "base", "reward_mode": "progress"}, {"subgoals": False}])
def test_reset_of_some_arms_equals_a_recomputation_and_leaves_the_others(cfg):
    """A reset of a few arms computes their FK and frames only: the same record as a recomputation from scratch,
    the other arms untouched, and what the last step returned unchanged."""
    cfg = dict(cfg)
    subgoals = cfg.pop("subgoals", True)
    arm = TorchArm(sae.make_config(num_segments=3, **cfg), 6, dtype=torch.float64, seed=3, subgoals=subgoals)
    e, gen = arm.engine, torch.Generator().manual_seed(0)
    coord = None
    for _ in range(5):
        if e.coordinated:
            coord = e.tip_local + 0.2 if e.cfg.subgoal_frame == "base" else e.tips + 0.2
        out = e.step(torch.rand(6, 3, 6, generator=gen, dtype=torch.float64) * 2 - 1, coord)
    returned, record = out.distance.clone(), e.record.clone()
    ids = torch.tensor([1, 4])
    e.reset(ids)
    keep = torch.tensor([0, 2, 3, 5])
    torch.testing.assert_close(e.record[keep], record[keep], rtol=0, atol=0)
    assert not torch.equal(e.record[ids], record[ids])
    torch.testing.assert_close(out.distance, returned, rtol=0, atol=0)
    after, prev = e.record.clone(), e.prev_dist.clone()
    e.refresh()
    torch.testing.assert_close(e.record, after, rtol=0, atol=1e-12)
    if e.progress:
        torch.testing.assert_close(e.target_distances(), prev, rtol=0, atol=1e-12)


@pytest.mark.parametrize("cfg", [{}, {"coordinator_action": "discrete"}, {"action_mode": "absolute"},
                                 {"reward_mode": "sparse", "neighbor_depth": 2}, {"reward_mode": "progress"},
                                 {"subgoal_frame": "base"}, {"subgoal_frame": "base", "coordinator_action": "discrete",
                                                             "terminate_on_success": False, "goal_tolerance": 0.5},
                                 {"backend": "mujoco", "frame_skip": 2}])
def test_one_arm_fast_step_equals_the_batched_step(cfg):
    """``step_one`` (the single env's scalar bookkeeping) gives exactly what ``step`` gives, state included."""
    n = 3
    envs = [sae.parallel_env(num_segments=n, max_cycles=25, subgoal_period=4, **cfg) for _ in range(2)]
    for env in envs:
        env.reset(seed=3)
    fast, ref = (env._engine for env in envs)
    assert fast.one_step_ok
    rng = np.random.default_rng(0)
    for _ in range(80):
        seg = rng.uniform(-1.2, 1.2, (1, n, 6))
        held = fast.tip_local if fast.cfg.subgoal_frame == "base" else fast.tips
        coord = (rng.integers(0, 7, (1,)) if fast.cfg.coordinator_action == "discrete"
                 else held + rng.normal(0, 0.3, (1, n, 3)))
        one, expected = fast.step_one(seg, coord), ref.step(seg, coord).first(ref)
        assert one == expected
        for name in ("record", "q_cmd", "steps", "since_decision", "decision", "coord_acc", "prev_dist"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
        if one.terminated or one.truncated:
            seed = int(rng.integers(1000))
            for env in envs:
                env.reset(seed=seed)


def test_one_arm_fast_step_is_only_used_where_it_applies():
    assert sae.parallel_env()._engine.one_step_ok
    for cfg in ({"subgoal_source": "random"}, {"action_penalty": 0.1}, {"hold_penalty": 0.1}):
        assert not sae.parallel_env(**cfg)._engine.one_step_ok
    assert not TorchArm(sae.make_config(), 1).engine.one_step_ok


def test_local_vec_env_rows_share_done_and_time_outs():
    env = LocalSegmentsVecEnv(5, num_segments=3, max_cycles=7, seed=1)
    assert env.num_envs == 15 and env.num_actions == 6 and env.cfg.subgoal_source == "random"
    obs = env.get_observations()
    assert obs.batch_size == torch.Size([15])
    d = sae.parallel_env(num_segments=3).observation_space("segment_0").shape[0]
    assert obs["policy"].shape == (15, d) and obs["critic"].shape == (15, d + 12 * 3 + 4)
    for _ in range(7):
        obs, rew, dones, extras = env.step(torch.full((15, 6), 0.3))
        e = env.engine  # policy: each segment's observation; critic: that, then its arm's state (both as documented)
        torch.testing.assert_close(obs["policy"], e.segment_observations().reshape(15, d))
        torch.testing.assert_close(obs["critic"], torch.cat([obs["policy"], e.states().repeat_interleave(3, 0)], -1))
        assert rew.shape == (15,) and dones.shape == (15,) and "time_outs" in extras and "log" in extras
        per_arm = dones.reshape(5, 3)
        assert (per_arm == per_arm[:, :1]).all(), "all rows of an arm share its done"
    assert dones.all() and extras["time_outs"].all(), "max_cycles reached: every arm times out"
    assert (env.engine.steps == 0).all(), "finished arms were reset by step()"
    assert "/subgoal_distance" in extras["log"]


def test_vec_env_rejects_bad_actions_and_keeps_state():
    env = LocalSegmentsVecEnv(4, num_segments=2, seed=0)
    q = env.engine.q.clone()
    for bad, err in [(torch.zeros(8, 5), ValueError), (torch.full((8, 6), float("nan")), ValueError),
                     (np.zeros((8, 6)), TypeError), (torch.zeros(8, 6, dtype=torch.complex64), TypeError)]:
        with pytest.raises(err, match="actions"):
            env.step(bad)
    assert torch.equal(env.engine.q, q)


@pytest.mark.parametrize("cls", [LocalSegmentsVecEnv, FlatArmVecEnv])
def test_actions_that_require_grad_are_taken_as_data(cls):
    """A policy's output stepped without no_grad (rsl-rl steps under inference mode; a user's loop may not)."""
    env, twin = cls(3, num_segments=2, seed=0), cls(3, num_segments=2, seed=0)
    weight = torch.full((env.num_envs, env.num_actions), 0.5, requires_grad=True)
    for _ in range(3):
        obs, rewards, dones, _ = env.step(weight * 1.0)
        ref = twin.step(torch.full((env.num_envs, env.num_actions), 0.5))[0]
        assert not obs["critic"].requires_grad and not rewards.requires_grad
        torch.testing.assert_close(obs["critic"], ref["critic"], rtol=0, atol=0)
    assert not env.engine.record.requires_grad


def test_flat_vec_env():
    env = FlatArmVecEnv(6, num_segments=2, seed=0, max_cycles=5)
    assert env.num_envs == 6 and env.num_actions == 12
    obs = env.get_observations()
    assert obs["policy"].shape == (6, 12 + 6 + 3 + 3)
    for _ in range(5):
        obs, rew, dones, extras = env.step(torch.full((6, 12), 0.5))
        e = env.engine  # the documented layout: q, tips, goal, goal - end effector (of the arms as they are now)
        expected = torch.cat([e.q.reshape(6, -1), e.tips.reshape(6, -1), e.goal, e.goal - e.tips[:, -1]], -1)
        torch.testing.assert_close(obs["policy"], expected)
    assert dones.all() and extras["time_outs"].all()


def test_seeded_vec_env_is_deterministic():
    a, b = LocalSegmentsVecEnv(8, seed=3), LocalSegmentsVecEnv(8, seed=3)
    torch.manual_seed(0)
    acts = torch.rand(20, 32, 6) * 2 - 1
    for t in range(20):
        oa, ra, *_ = a.step(acts[t])
        ob, rb, *_ = b.step(acts[t])
        assert torch.equal(oa["policy"], ob["policy"]) and torch.equal(ra, rb)
    assert not torch.equal(LocalSegmentsVecEnv(8, seed=4).engine.goal, a.engine.goal)


def test_vec_env_rejects_mujoco_and_bad_sizes():
    with pytest.raises(ValueError, match="backend"):
        LocalSegmentsVecEnv(4, backend="mujoco")
    with pytest.raises(ValueError, match="num_envs"):
        LocalSegmentsVecEnv(0)
    with pytest.raises(ValueError, match="num_segments"):
        LocalSegmentsVecEnv(4, num_segments=0)
    for device in ("tpu", *(() if torch.cuda.is_available() else ("cuda",))):
        with pytest.raises(ValueError, match="device"):
            FlatArmVecEnv(4, device=device)


@pytest.mark.parametrize("cls", [LocalSegmentsVecEnv, FlatArmVecEnv])
def test_recycled_observation_buffers_never_change_what_a_caller_keeps(cls):
    env = cls(8, num_segments=3, seed=0)
    act = torch.zeros(env.num_envs, env.num_actions)
    for mode in (torch.inference_mode, torch.no_grad, torch.inference_mode):  # both kinds of tensor, in turn
        with mode():
            obs = env.step(act)[0]
            kept = {k: obs[k].clone() for k in ("policy", "critic")}
            part = obs["critic"][:, :5]  # a view kept on its own
            part_before = part.clone()
            tensor = env.step(act)[0]["policy"]  # a tensor kept without its TensorDict
            tensor_before = tensor.clone()
            held = env.get_observations()  # what rsl-rl does: keep the TensorDict of step t across step t + 1
            held_before = held["policy"].clone()
            for _ in range(4):
                env.step(act + 0.3)
            assert all(torch.equal(obs[k], kept[k]) for k in kept) and torch.equal(part, part_before)
            assert torch.equal(tensor, tensor_before) and torch.equal(held["policy"], held_before)
            del obs, part, tensor, held
            seen = set()
            for _ in range(6):  # released buffers are handed out again: a few addresses, not one per step
                seen.add(env.step(act)[0]["critic"].data_ptr())
            assert len(seen) <= env._buffers.size
