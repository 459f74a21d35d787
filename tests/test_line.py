"""The ``line`` goal-setter: the classical reference of sub-goals evenly spaced on the base-to-goal line, over the
reward-only local policy."""

import json

import numpy as np
import pytest

import agents
import segmented_arm_env as sae
from agents.cli import main
from agents.experts.line import LineGoalSetter


@pytest.mark.parametrize("n", [1, 3, 5])
def test_line_subgoals_lie_evenly_on_the_base_to_goal_line(n):
    env = sae.parallel_env(num_segments=n)
    obs, _ = env.reset(seed=n)
    controller = agents.load("line", kind="hierarchical", num_segments=n)
    assert isinstance(controller.coordinator, LineGoalSetter)
    meta = controller.segments.meta  # (the reward-only local policy: no demonstrations in its training)
    assert meta.get("demonstrations", 0) == 0 and "demonstration_loss" not in meta
    controller.reset()
    actions = controller.act(obs)
    want = np.arange(1, n + 1)[:, None] / n * env.goal[None]
    np.testing.assert_allclose(actions[sae.COORDINATOR], want, atol=1e-5)
    world, local = controller.coordinator.plan(controller.segments.check(obs), obs[sae.COORDINATOR])
    frames = np.concatenate([np.eye(4)[None], sae.ArmKinematics(env.cfg.arm).tip_frames(env.joint_angles)[:-1]])
    back = np.einsum("nij,nj->ni", frames[:, :3, :3], local) + frames[:, :3, 3]
    np.testing.assert_allclose(back, world, atol=1e-5)  # (the base-frame targets are the same points)


def test_line_reaches_most_goals_at_two_segments(capsys):
    """Measured at 93% of 100 episodes (seed 1000): 20 held-out episodes stay well above 70%."""
    assert main(["evaluate", "line", "--task", "reach", "--num-segments", "2", "--episodes", "20", "--seed", "4242",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["controller"] == "line" and result["local"] == "local-ppo-beta"
    assert result["success_rate"] >= 0.7, result
