"""The obstacle and failure protocols: segarm evaluate --task obstacles|failures, demo --num-obstacles, and the
obstacle-aware classical reference against the blind one on the same episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest

import segmented_arm_env as sae
from agents.cli import main
from agents.evaluation.protocols import TEACHERS, hazard_reach, reach_controller
from agents.evaluation.rollout import evaluate
from agents.experts import avoid
from agents.policies.goal_setter import MAX_STEP
from agents.policies.hierarchical import avoiding
from segmented_arm_env.engine import oracle


def _json(capsys, argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_evaluate_obstacles_and_failures_json(capsys):
    out = _json(capsys, ["evaluate", "scripted", "--task", "obstacles", "--num-obstacles", "2", "--num-segments",
                         "2", "--episodes", "3", "--seed", "7", "--json"])
    assert {"success_rate", "mean_final_error", "episodes", "num_segments", "collision_rate"} <= set(out)
    assert (out["task"], out["num_obstacles"], out["episodes"], out["num_segments"]) == ("obstacles", 2, 3, 2)
    out = _json(capsys, ["evaluate", "default", "--task", "failures", "--joint-failures", "2", "--num-segments",
                         "2", "--episodes", "2", "--json"])
    assert out["task"] == "failures" and out["joint_failures"] == 2 and "collision_rate" not in out


@pytest.mark.parametrize("episodes, seed", [(1, 1), pytest.param(2, 0, marks=pytest.mark.slow)])  # (seed 0: 200 steps)
def test_demo_with_an_obstacle(tmp_path, capsys, episodes, seed):
    gif = tmp_path / "d.gif"
    assert main(["demo", "--num-obstacles", "1", "--episodes", str(episodes), "--seed", str(seed), "--num-segments",
                 "2", "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    assert "obstacle(s) in the way" in out and '"collision_rate"' in out and gif.stat().st_size > 0


def test_every_controller_meets_the_same_episodes():
    """The scene draws each seed's obstacles; the blind controllers' env (no obstacle slots) gets them at reset."""
    scene = sae.parallel_env(num_segments=2, num_obstacles=2)
    env = sae.parallel_env(num_segments=2)
    seen = []

    class Record:
        def reset(self):
            seen.append((env.goal.copy(), env.obstacles.copy(), env.joint_angles.copy()))

        def act(self, obs):
            return {a: np.zeros(6, np.float32) for a in env.segment_agents} | {sae.COORDINATOR: env.tip_positions}

    evaluate(env, Record(), 3, seed=20, progress=False, scene=scene)
    assert env.observation_space("segment_0").shape == (35,)  # blind
    for k, (goal, obstacles, q) in enumerate(seen):
        scene.reset(seed=20 + k)
        assert np.array_equal(goal, scene.goal) and np.array_equal(obstacles, scene.obstacles)
        assert np.array_equal(q, scene.joint_angles) and len(obstacles) == 2


def test_the_obstacle_aware_reference_avoids_what_the_blind_one_hits():
    results = {}
    for name in ("scripted", "avoid"):
        make, cfg, _ = reach_controller(name, 4)
        results[name] = hazard_reach(make, 4, 30, "obstacles", seed=300, progress=False, **cfg)
    blind, aware = results["scripted"], results["avoid"]
    assert blind["collision_rate"] >= 0.2 and aware["collision_rate"] <= 0.1
    assert aware["success_rate"] >= blind["success_rate"] + 0.15


def test_the_obstacle_aware_reference_reaches_past_the_spheres_at_any_size():
    """Issue 13's reachability (>= 99% of 500 episodes, benchmarks/RESULTS.md), on a few held-out episodes."""
    for n, k in ((4, 3), (8, 1), (16, 1)):
        make, cfg, _ = reach_controller("avoid", n)
        result = hazard_reach(make, n, 12, "obstacles", seed=9500, progress=False, num_obstacles=k, **cfg)
        assert result["success_rate"] >= 11 / 12 and result["collision_rate"] <= 1 / 12, (n, k, result)


def _scene(n: int, seed: int):
    scene = sae.parallel_env(num_segments=n, num_obstacles=1)
    scene.reset(seed=seed)
    return scene


def test_the_avoid_plan_never_steps_into_the_safety_margin():
    """Every bounded plan step keeps each link at least SAFETY from the obstacles (or no nearer than it was)."""
    for seed in range(40, 60):
        scene = _scene(4, seed)
        planner = avoid.ClearancePlanner(scene.cfg.arm)
        q = scene.joint_angles.copy()
        for _ in range(25):
            before = planner._clearance(q, scene.obstacles)
            q = planner.plan_angles(q, scene.goal, spheres=scene.obstacles)
            assert planner._clearance(q, scene.obstacles) >= min(avoid.SAFETY, before) - 1e-9


def test_the_detour_lets_a_goal_near_a_sphere_be_reached():
    """A goal closer to a sphere than the margin is still the target once the straight path clears the sphere."""
    sphere = np.array([[0.0, 0.0, 0.0, 0.2]])
    goal = np.array([0.3, 0.0, 0.0])  # 0.1 from the surface: inside the 0.25 margin
    assert np.array_equal(avoid.detour(np.array([1.0, 0.0, 0.0]), goal, sphere, 0.25), goal)
    blocked = avoid.detour(np.array([-1.0, 0.0, 0.0]), goal, sphere, 0.25)  # the path crosses the sphere
    assert np.linalg.norm(blocked - sphere[0, :3]) > 0.2 and not np.array_equal(blocked, goal)


def test_the_avoid_segments_track_the_planned_angles():
    env = sae.parallel_env(num_segments=3, num_obstacles=1)
    obs, _ = env.reset(seed=8)
    controller = avoiding(env)
    controller.reset()
    obs, *_ = env.step(controller.act(obs))  # the first plan
    plan = controller.coordinator.angles.copy()
    obs, *_ = env.step(controller.act(obs))  # the segments move to it (a plan step is within one rate limit)
    assert np.allclose(env.joint_angles, plan, atol=1e-9)
    tips = avoiding(env, track="tips")
    assert not isinstance(tips.segments, avoid.PlanTracker)
    with pytest.raises(ValueError, match="track"):
        avoiding(env, track="angles")


def test_the_avoid_coordinator_relaxes_its_influence_when_stalled():
    env = sae.parallel_env(num_segments=2, num_obstacles=1)
    obs, _ = env.reset(seed=3)
    coordinator = avoid.ClearanceGoalSetter(env, patience=3)
    start = coordinator.influence
    for _ in range(4):  # the env does not move: no plan brings the end effector nearer
        coordinator.plan(None, obs[sae.COORDINATOR])
    assert coordinator.influence == 0.5 * start
    coordinator.reset()
    assert coordinator.influence == start and coordinator.angles is None


def test_the_goal_setters_teacher_plays_over_the_local_policy():
    """``teacher`` / ``blind-teacher``: the DAgger teacher's sub-goals (a bounded plan step, each tip moved at most
    MAX_STEP per axis in its base frame) over the shipped local policy; the blind one runs into what the other
    avoids."""
    env = sae.parallel_env(num_segments=3, num_obstacles=1)
    env.reset(seed=5)
    make, _, info = reach_controller("teacher", 3)
    coordinator = make(env).coordinator
    assert isinstance(coordinator, avoid.TeacherGoalSetter) and info["controller"] == "teacher"
    kin = coordinator.planner.kin
    world, base = coordinator.plan(None, None)
    now = oracle.targets(kin, env.joint_angles)[1]
    assert np.abs(base - now).max() <= MAX_STEP + 1e-6 and np.abs(base - now).max() > 0.01
    frames = kin.current_chain_frames()[:-1]  # (world: the base-frame targets in the base frames now)
    assert np.allclose(oracle.to_local(frames, world.astype(float)), base, atol=1e-5)
    results = {}
    for name in TEACHERS:
        make, cfg, _ = reach_controller(name, 4)
        results[name] = hazard_reach(make, 4, 30, "obstacles", seed=300, progress=False, **cfg)
    assert results["blind-teacher"]["collision_rate"] >= 0.2 and results["teacher"]["collision_rate"] <= 0.05
    assert results["teacher"]["success_rate"] >= results["blind-teacher"]["success_rate"] + 0.15
