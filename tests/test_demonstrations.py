"""The IK expert and DAgger: the expert reaches and holds (checked with Pinocchio), cloning gives a PPO-ready actor."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import segmented_arm_env as sae
from agents.checkpoints import load_checkpoint, policy_from_checkpoint
from agents.experts.ik import SegmentIKExpert
from agents.train.local import train


def _random_targets(kin, rng, k):
    spec = kin.spec
    return np.stack([kin.tip_positions(rng.uniform(spec.lower, spec.upper))[0] for _ in range(k)])


def test_expert_solutions_reach_random_targets_and_respect_the_limits():
    spec = sae.ArmSpec(num_segments=1)
    kin, rng = sae.ArmKinematics(spec), np.random.default_rng(0)
    targets = _random_targets(kin, rng, 64)
    q0 = np.zeros((64, 6))
    sol = SegmentIKExpert(spec.segment).solve(torch.as_tensor(q0), torch.as_tensor(targets)).numpy()
    assert (sol >= spec.lower - 1e-12).all() and (sol <= spec.upper + 1e-12).all()
    errors = [np.linalg.norm(kin.tip_positions(s)[0] - t) for s, t in zip(sol, targets, strict=True)]
    assert np.mean(np.array(errors) < 1e-3) >= 0.98  # targets are tips of random valid configurations


def test_expert_drives_straight_at_the_rate_limit_and_stands_still_on_target():
    spec = sae.ArmSpec(num_segments=1)
    kin = sae.ArmKinematics(spec)
    expert = SegmentIKExpert(spec.segment, max_joint_step=0.1)
    q = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, (8, 6)))
    here = torch.as_tensor(np.stack([kin.tip_positions(x)[0] for x in q.numpy()]))
    assert expert.act(q, here).abs().max() < 1e-6  # already there: no motion
    far = torch.as_tensor(_random_targets(kin, np.random.default_rng(2), 8))
    act = expert.act(q, far)
    assert act.abs().max() <= 1 + 1e-9 and math.isclose(float(act.abs().amax(-1).max()), 1.0)
    for _ in range(60):  # closed loop on the true kinematics
        q = torch.clamp(q + 0.1 * expert.act(q, far), torch.as_tensor(spec.lower), torch.as_tensor(spec.upper))
    tips = np.stack([kin.tip_positions(x)[0] for x in q.numpy()])
    assert np.linalg.norm(tips - far.numpy(), axis=-1).max() < 1e-3


def test_dagger_then_ppo_smoke(tmp_path):
    result = train(num_envs=8, num_segments=2, iterations=2, seed=0, log_dir=str(tmp_path), demonstrations=2,
                   progress=False)
    assert len(result["dagger_losses"]) == 2 and all(math.isfinite(x) for x in result["dagger_losses"])
    data = load_checkpoint(result["checkpoint"])
    assert data["infos"]["demonstrations"] == 2
    policy, _ = policy_from_checkpoint(result["checkpoint"])
    cloned = train(num_envs=8, num_segments=2, iterations=0, seed=0, log_dir=str(tmp_path / "bc"),
                   demonstrations=1, progress=False)
    assert load_checkpoint(cloned["checkpoint"])["infos"]["demonstrations"] == 1
    out = policy(TensorDict({"policy": torch.zeros(3, data["infos"]["obs_dim"])}, batch_size=[3]))
    assert out.shape == (3, 6) and torch.isfinite(out).all()


def test_demonstration_loss_pulls_ppo_towards_the_expert_and_anneals_away(tmp_path):
    """PPO with the decaying behaviour-cloning term (agents.algorithms.dagger.DemonstrationLoss): every iteration the
    expert labels states of the rollout, the actor's mean moves towards its actions, the rate decays by ``decay``,
    and below the floor the term stops (PPO alone)."""
    from agents.algorithms.dagger import DemonstrationLoss, clone_loss, weights
    from agents.train.local import make_runner

    torch.manual_seed(0)
    runner, env = make_runner(16, 2, 0, None, subgoal_frame="base", max_cycles=20, goal_tolerance=0.03)
    expert = SegmentIKExpert(env.cfg.arm.segment, env.cfg.max_joint_step)
    x = env.get_observations()["policy"].clone()
    y = expert.act_on_observations(x.double()).float()
    with torch.no_grad():
        before = float(clone_loss(runner.alg.actor, x, y, weights(y)))
    term = DemonstrationLoss(runner.alg, expert, 3e-3, decay=0.5, steps=20, batch_size=256, labels=256, floor=5e-4)
    runner.learn(2)
    assert term.updates == 2 and term.ring.len == 512 and np.isfinite(term.loss)
    assert term.learning_rate == pytest.approx(3e-3 * 0.25) and term.active
    with torch.no_grad():
        assert float(clone_loss(runner.alg.actor, x, y, weights(y))) < 0.7 * before
    runner.learn(2)  # 3.75e-4 < floor after the first: then PPO alone, no labels
    assert term.updates == 3 and term.ring.len == 768 and not term.active
    with pytest.raises(ValueError, match="decay"):
        DemonstrationLoss(runner.alg, expert, 1e-3, decay=1.5)


def test_demo_loss_smoke_train_records_it(tmp_path):
    from agents.cli import main

    assert main(["train", "local", "--num-envs", "8", "--num-segments", "2", "--iterations", "2", "--threads", "1",
                 "--demo-loss", "1e-3", "--demo-decay", "0.9", "--log-dir", str(tmp_path)]) == 0
    infos = load_checkpoint(str(tmp_path / "model_1.pt"))["infos"]
    assert infos["demonstration_loss"] == {"learning_rate": 1e-3, "decay": 0.9, "from_iteration": 0}
    assert main(["train", "local", "--num-envs", "8", "--num-segments", "2", "--iterations", "1", "--threads", "1",
                 "--resume", str(tmp_path / "model_1.pt"), "--log-dir", str(tmp_path / "more")]) == 0
    infos = load_checkpoint(str(tmp_path / "more" / "model_2.pt"))["infos"]  # PPO alone on top: its teaching stays
    assert infos["demonstration_loss"]["decay"] == 0.9 and infos["resumed_from"] == str(tmp_path / "model_1.pt")
