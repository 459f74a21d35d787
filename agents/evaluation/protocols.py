"""Evaluation protocols on the PettingZoo env, driven through the public controller API (``act(obs)``)."""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

import segmented_arm_env as sae
from segmented_arm_env.tasks import task_class
from segmented_arm_env.views.multiagent import COORDINATOR

from .. import load
from ..checkpoints import checkpoint_kind
from ..policies.flat import flat_label
from ..policies.goal_setter import LearnedGoalSetter
from ..policies.hierarchical import LINE_LOCAL, avoiding, ik_hierarchy, scripted, teacher
from ..policies.local import LocalController
from .rollout import asdict, evaluate, summary

__all__ = ["HAZARDS", "hazard_reach", "hold_and_move_last", "local_subgoals", "reach", "reach_controller"]


def _check_episodes(episodes) -> None:
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes: expected an integer >= 1, got {episodes!r}")


def local_subgoals(controller, num_segments: int, episodes: int, seed: int = 0, timeout: int = 40,
                   progress: bool = True, records: list | None = None, **env_cfg) -> dict:
    """Each episode gives every segment one random sub-goal (held in its own base frame): reached in time?

    ``records``: a list to append one row per episode and segment to (what ``segarm evaluate`` writes as CSV)."""
    _check_episodes(episodes)
    env = sae.parallel_env(num_segments=num_segments, subgoal_source="random", subgoal_timeout=timeout,
                           max_cycles=timeout, terminate_on_success=False, **env_cfg)
    reached = np.zeros((episodes, num_segments), dtype=bool)
    final = np.zeros((episodes, num_segments))
    for ep in tqdm(range(episodes), disable=not progress, desc="local episodes", leave=False):
        obs, _ = env.reset(seed=seed + ep)
        controller.reset()
        while env.agents and not reached[ep].all():
            obs, _, _, _, infos = env.step(controller.act(obs))  # (random sub-goals: the segments alone)
            for i in range(num_segments):
                info = infos[f"segment_{i}"]
                if not reached[ep, i]:
                    reached[ep, i] = info["subgoal_reached"]
                    final[ep, i] = info["subgoal_distance"]
    if records is not None:
        records += [{"seed": seed + ep, "segment": i, "success": bool(reached[ep, i]), "final_error": final[ep, i]}
                    for ep in range(episodes) for i in range(num_segments)]
    return {"task": "local", "num_segments": num_segments, "episodes": episodes, "seed": seed,
            "success_rate": float(reached.mean()), "per_segment": reached.mean(0).tolist(),
            "mean_final_error": float(final.mean())}


def hold_and_move_last(controller, num_segments: int, episodes: int, seed: int = 0, steps: int = 60,
                       progress: bool = True, records: list | None = None, **env_cfg) -> dict:
    """The last segment gets a new random sub-goal; every other segment must hold its tip where it is.

    Success: all segments within tolerance of their sub-goals at the end of the episode. ``records``: a list to
    append one row per episode to.
    """
    _check_episodes(episodes)
    env = sae.parallel_env(num_segments=num_segments, subgoal_period=steps, max_cycles=steps,
                           terminate_on_success=False, **env_cfg)
    seg_kin = sae.ArmKinematics(env.cfg.arm.with_segments(1))
    arm_kin = sae.ArmKinematics(env.cfg.arm)
    rng = np.random.default_rng(seed)
    ok, errors = [], []
    lo, hi = env.cfg.arm.segment.lower, env.cfg.arm.segment.upper
    for ep in tqdm(range(episodes), disable=not progress, desc="hold episodes", leave=False):
        obs, _ = env.reset(seed=seed + ep)
        controller.reset()
        targets = env.tip_positions.copy()
        base = arm_kin.tip_frames(env.joint_angles)[-2] if num_segments > 1 else np.eye(4)
        local = seg_kin.tip_positions(rng.uniform(lo, hi))[0]
        targets[-1] = base[:3, :3] @ local + base[:3, 3]
        infos = {}
        while env.agents:
            actions = controller.act(obs)
            actions[COORDINATOR] = targets.astype(np.float32)
            obs, _, _, _, infos = env.step(actions)
        dists = [infos[f"segment_{i}"]["subgoal_distance"] for i in range(num_segments)]
        ok.append(all(d < env.cfg.goal_tolerance for d in dists))
        errors.append(float(np.mean(dists)))
    if records is not None:
        records += [{"seed": seed + ep, "success": ok[ep], "final_error": errors[ep]} for ep in range(episodes)]
    return {"task": "hold", "num_segments": num_segments, "episodes": episodes, "seed": seed,
            "success_rate": float(np.mean(ok)), "mean_final_error": float(np.mean(errors))}


def reach(make_controller, num_segments: int, episodes: int, seed: int = 0, progress: bool = True,
          records: list | None = None, **env_cfg) -> dict:
    """Global reach task: success = end effector within tolerance of the goal before ``max_cycles``.
    ``records``: a list to append each episode's :class:`EpisodeStats` (as a dict) to."""
    _check_episodes(episodes)
    env = sae.parallel_env(num_segments=num_segments, **env_cfg)
    stats = evaluate(env, make_controller(env), episodes, seed=seed, progress=progress)
    if records is not None:
        records += [asdict(s) for s in stats]
    result = {"task": "reach", "seed": seed, **summary(stats, num_segments)}
    del result["collision_rate"]  # (free space)
    return result


HAZARDS = {name: dict(task_class(name).defaults) for name in ("obstacles", "failures")}
"""The protocols' defaults: reach past one sphere in the way; reach with four unobserved stuck joints."""


def hazard_reach(make_controller, num_segments: int, episodes: int, task: str = "obstacles", seed: int = 0,
                 observe: bool = False, progress: bool = True, records: list | None = None,
                 **hazard_cfg) -> dict:
    """Reach with obstacles or joint failures (``task``, options over :data:`HAZARDS`): success = the goal reached
    with no collision in the episode. A scene env draws each seed's obstacles and failures, and the controller's
    env gets them at reset: without obstacle slots (the controller blind to them, as the shipped policies and the
    scripted reference are), or with them (``observe``). The JSON adds ``collision_rate`` where obstacles exist;
    ``records`` as in :func:`reach`."""
    _check_episodes(episodes)
    cfg = {**HAZARDS[task], **hazard_cfg}
    scene = sae.parallel_env(num_segments=num_segments, **cfg)
    play = {k: v for k, v in cfg.items() if k not in ("num_obstacles", "obstacle_placement", "joint_failures")}
    if observe and cfg.get("num_obstacles"):
        play["num_obstacles"] = cfg["num_obstacles"]  # (the slots; the obstacles themselves are the scene's)
    env = sae.parallel_env(num_segments=num_segments, **play)
    stats = evaluate(env, make_controller(env), episodes, seed=seed, progress=progress, scene=scene)
    if records is not None:
        records += [asdict(s) for s in stats]
    result = {"task": task, "seed": seed, **summary(stats, num_segments), **{k: cfg[k] for k in HAZARDS[task]}}
    if not cfg.get("num_obstacles"):
        del result["collision_rate"]
    return result


TEACHERS = ("teacher", "blind-teacher")
CLASSICAL = ("scripted", "avoid", "line", *TEACHERS)  # (names in place of a checkpoint: the classical references)


def reach_controller(checkpoint: str, num_segments: int, local: str | None = None) -> tuple:
    """How a checkpoint plays the reach task: ``(make_controller(env), env settings, description)``.

    ``"scripted"``: the classical reference (IK-oracle coordinator + DLS in every segment); ``"avoid"``: its
    obstacle-aware variant (:mod:`agents.experts.avoid`); ``"line"``: sub-goals evenly spaced on the base-to-goal
    line (:mod:`agents.experts.line`) over the reward-only local policy ``local-ppo-beta`` (or ``local``);
    ``"teacher"`` / ``"blind-teacher"``: the learned goal-setter's DAgger teacher (obstacle-aware, or blind to the
    obstacles) over the shipped hierarchy's local policy (or ``local``), the teacher a student imitates; a hierarchical
    checkpoint (``"default"`` included), a flat one or a MAPPO / IPPO one plays every agent (a flat or MAPPO / IPPO
    one on its training episode length); a local one drives the segments under the IK-oracle coordinator.
    ``local``: a local-policy checkpoint driving the segments of a hierarchical one in place of its own.
    """
    n = num_segments
    kind = "classical" if checkpoint in CLASSICAL else checkpoint_kind(checkpoint)
    if checkpoint in TEACHERS:  # (a teacher over a local policy: the default hierarchy's, or --local)
        segments = load("default", "hierarchical", n, local=local).segments
        return ((lambda env: teacher(env, segments, blind=checkpoint == "blind-teacher")), {},
                {"coordinator": f"{checkpoint}-planner", "controller": checkpoint, "local": str(local or "default")})
    if checkpoint == "line":  # sub-goals on the base-to-goal line over the reward-only local policy (or ``local``)
        def line(env):
            c = env.cfg
            return load("line", "hierarchical", n, local=local, subgoal_frame=c.subgoal_frame,
                        subgoal_period=c.subgoal_period, goal_tolerance=c.goal_tolerance)

        return line, {}, {"coordinator": "line", "controller": "line", "local": str(local or LINE_LOCAL)}
    if local is not None and kind != "hierarchical":
        raise ValueError(f"local: a local policy replaces a hierarchical checkpoint's own; {checkpoint!r} is not one")
    if checkpoint == "scripted":
        return scripted, {}, {"coordinator": "ik-oracle", "controller": "scripted"}
    if checkpoint == "avoid":
        return avoiding, {}, {"coordinator": "clearance-ik-oracle", "controller": "avoid"}
    if kind == "hierarchical":  # the learned goal-setter observes the obstacles; the IK-step DQN does not
        controller = load(checkpoint, "hierarchical", n, local=local)
        learned = isinstance(controller.coordinator, LearnedGoalSetter)
        info = {"coordinator": "learned" if learned else "dqn-ik-steps", "observes_obstacles": learned}

        def make(env):  # (for the env's sub-goal frame, and the period and tolerance a relay keeps)
            c = env.cfg
            return load(checkpoint, "hierarchical", n, local=local, subgoal_frame=c.subgoal_frame,
                        subgoal_period=c.subgoal_period, goal_tolerance=c.goal_tolerance)

        return make, {}, {**info, **({"local": str(local)} if local is not None else {})}
    if kind in ("flat", "flat_dqn"):
        controller = load(checkpoint, "flat", n)
        cycles = int(controller.env_cfg.get("max_cycles", 200))
        return ((lambda env: controller), {"max_cycles": cycles},
                {"coordinator": None, "controller": flat_label(controller.algo), "max_cycles": cycles})
    if kind == "marl":  # MAPPO / IPPO: the shared segment policy on the goal, no sub-goals
        controller = load(checkpoint, "marl", n)
        cycles = int(controller.env_cfg.get("max_cycles", 200))
        return ((lambda env: controller), {"max_cycles": cycles},
                {"coordinator": None, "controller": controller.algo, "max_cycles": cycles})
    segments = LocalController(checkpoint, n)
    return (lambda env: ik_hierarchy(env, segments)), {}, {"coordinator": "ik-oracle"}
