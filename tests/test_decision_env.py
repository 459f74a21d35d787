"""The coordinator's batched view and the named fields agents read (``fields()``)."""

from pathlib import Path

import pytest
import torch

from agents.evaluation.batched import evaluate_batched, reach_rollout
from agents.experts.fabrik import GeometricGoalSetter
from agents.train import goal_setter_dagger as recipe
from segmented_arm_env.config import make_config
from segmented_arm_env.engine.observations import ArmFields
from segmented_arm_env.views.decision_env import DecisionVecEnv
from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

pytestmark = pytest.mark.pins  # (numbers recorded on one machine: `make test` runs these again under
# ATEN_CPU_CAPABILITY=default, another kernel path)

# the default hierarchy before local-ppo-demo (now in tests/data, not shipped): the goal-setter over the local policy
# these runs were recorded with
CLONE_LOCAL = str(Path(__file__).parent / "data" / "goal_setter_clone_local.pt")


def still(obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(*obs.shape[:2], 6)


def test_fields_are_the_live_record_by_name():
    env = DecisionVecEnv(3, 2, still, seed=0, num_obstacles=1)
    f, e = env.fields(), env.engine
    assert isinstance(f, ArmFields)
    assert f.q.shape == (3, 2, 6) and f.tips.shape == (3, 2, 3) and f.goal.shape == (3, 3)
    assert f.bases.shape[:3] == (3, 2, 3) and f.deciding.dtype == torch.bool
    assert f.obstacles.shape == (3, 4, 4) and f.present.shape == (3, 4) and f.collided.shape == (3,)
    assert f.q.data_ptr() == e.q.data_ptr() and f.tips.data_ptr() == e.tips.data_ptr()  # views, not copies
    free = LocalSegmentsVecEnv(2, num_segments=2).fields()
    assert free.obstacles is None and free.present is None and free.collided is None


def test_subgoals_apply_at_decisions_only():
    env = DecisionVecEnv(4, 2, still, seed=1, subgoal_period=3, max_cycles=50)
    target = env.fields().tips.clone() * 0.9  # (inside the reach box)
    _, reward, done, extras = env.step(target)
    assert extras["decided"].all() and torch.equal(env.fields().subgoal_world, target)
    assert set(extras) >= {"time_outs", "log", "outcome", "decided", "closed", "terminal", "collided"}
    assert reward.shape == (4,) and extras["collided"] is None and "final_observation" not in extras
    _, _, _, extras = env.step(target * 0.9)  # between decisions: ignored
    assert not extras["decided"].any() and torch.equal(env.fields().subgoal_world, target)
    env.final = lambda f: f.tips.clone()
    assert env.step(None)[3]["final_observation"].shape == (4, 2, 3)
    with pytest.raises(TypeError, match="local"):
        DecisionVecEnv(1, 2)


def test_auto_reset_off_keeps_stepping_finished_arms():
    env = DecisionVecEnv(2, 2, still, seed=0, max_cycles=2, auto_reset=False)
    for _ in range(3):
        _, _, done, _ = env.step(None)
    assert done.all() and (env.engine.steps == 3).all()


def test_seeded_rollouts_match_the_engine_loops_they_replaced():
    """Recorded from the loops that drove the engine directly (before the view): same seed, same numbers."""
    arm = make_config(num_segments=3).arm
    policy = recipe.actor(recipe.local_part(CLONE_LOCAL))[0]
    fabrik = reach_rollout(GeometricGoalSetter(arm), policy, 3, num_arms=8, seed=2, subgoal_frame="world",
                           max_cycles=60)
    assert fabrik["success_rate"] == 0.75 and fabrik["mean_steps"] == 30.0
    assert fabrik["mean_final_error"] == pytest.approx(0.2377421111, abs=1e-5)  # (float32 over 60 closed-loop steps)
    # (the shipped goal-setter: checked against the engine loop with the first learned network, 32.625 steps
    # and 0.0337079875 m; re-recorded through the view for each network shipped since, the clone-local one the last)
    learned = evaluate_batched(CLONE_LOCAL, num_arms=8, seed=1, num_segments=3)
    assert learned["success_rate"] == 1.0 and learned["mean_steps"] == 30.125
    assert learned["mean_final_error"] == pytest.approx(0.0358192436, abs=1e-5)


def test_seeded_goal_setter_dagger_matches_the_engine_loop_it_replaced():
    """A short seeded DAgger run of the goal-setter: recorded when GoalSetterEnv drove the engine in its own loop (the
    teacher is again that of the recording, avoid.TEACHER: the later reference changes are off for it)."""
    config = recipe.ImitationConfig(rounds=2, steps=12, num_arms=8, sizes=(3,), updates=3, batch=16, teacher_rounds=2,
                                    teacher_influence=0.5)  # (the teacher's influence when it was recorded)
    torch.manual_seed(0)
    history = recipe.imitate(CLONE_LOCAL, seed=3, config=config, log_dir=None, progress=False)["history"]
    assert [h["arm_steps"] for h in history] == [384, 768]
    assert history[0]["distance_to_goal"] == pytest.approx(2.0460011661, abs=1e-6)  # (the teacher acts everywhere)
    assert [h["success_3_2"] for h in history] == [0.0, 1.0]
    # (training closes the loop: float32 rounding of other CPUs and library versions moves these by up to 2e-4)
    assert history[0]["loss"] == pytest.approx(0.3263184031, rel=1e-3)
    assert history[1]["loss"] == pytest.approx(0.3083425065, rel=1e-3)
    assert history[1]["distance_to_goal"] == pytest.approx(1.3333142549, rel=1e-3)
