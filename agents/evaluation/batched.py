"""Batched evaluation of any checkpoint on the batched engine: many arms at once, on held-out seeds.

:func:`evaluate_batched` takes every kind of checkpoint: a hierarchical one (the learned goal-setter, or the DQN
coordinator over IK plans), the continuous
coordinator, flat PPO or DQN (one reach episode per arm), or a local policy (random sub-goals per segment).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

import torch
from tensordict import TensorDict

from segmented_arm_env.config import make_config
from segmented_arm_env.views.decision_env import DecisionVecEnv
from segmented_arm_env.views.vec_env import FlatArmVecEnv, LocalSegmentsVecEnv

from ..checkpoints import checkpoint_kind, is_goal_setter, load_checkpoint, policy_from_checkpoint
from ..experts.ik import IKPlanner
from ..policies.flat import flat_label, greedy_actor
from ..policies.goal_setter import load_net
from ..policies.ik_step import IKStepDQN, continuous_observation, step_size
from ..policies.local import local_actions
from ..train.goal_setter_dagger import evaluate as subgoal_rollout
from ..train.marl import SegmentsReachVecEnv, first_episodes  # (the view lives with its trainer)

EVAL_TOLERANCE = 0.05  # the local task's tolerance (the policy is trained on a tighter one)
Plan = Callable[[DecisionVecEnv], torch.Tensor]  # view -> (B, N, 3) sub-goals in the view's frame (its fields())


@torch.inference_mode()
def reach_rollout(plan: Plan, policy, num_segments: int, num_arms: int = 256, seed: int = 0,
                  device: str = "cpu", **cfg) -> dict:
    """One reach episode per arm, ``plan`` coordinating the local ``policy``; success = end effector within
    tolerance before ``max_cycles``."""
    env = DecisionVecEnv(num_arms, num_segments, partial(local_actions, policy), device, seed, auto_reset=False,
                         terminate_on_success=False, **cfg)
    cycles = env.cfg.max_cycles
    success = torch.zeros(num_arms, dtype=torch.bool, device=env.device)
    final = torch.zeros(num_arms, dtype=torch.float32, device=env.device)
    steps = torch.full((num_arms,), cycles, device=env.device)
    for t in range(cycles):
        coord = plan(env) if bool(env.deciding.any()) else None
        out = env.step(coord)[3]["outcome"]
        new = out.success & ~success
        final = torch.where(new | ~success, out.distance, final)  # frozen at the first success
        steps = torch.where(new, t + 1, steps)
        success |= out.success
    return {"task": "reach", "num_segments": num_segments, "episodes": num_arms, "seed": seed,
            "success_rate": float(success.float().mean()), "mean_final_error": float(final.mean()),
            "mean_steps": float(steps.float().mean())}


def flat_episodes(env: FlatArmVecEnv, act) -> dict:
    """Run the first episode of every arm of ``env`` with ``act(obs) -> actions``; success rate and final error."""
    obs = env.get_observations()
    done_once = torch.zeros(env.num_envs, dtype=torch.bool)
    success, final = torch.zeros(env.num_envs, dtype=torch.bool), torch.zeros(env.num_envs)
    for _ in range(env.max_episode_length):  # every first episode ends by max_cycles
        obs, _, dones, _ = env.step(act(obs))
        ended = dones & ~done_once
        success |= ended & env.last_success
        final = torch.where(ended, env.last_distance.float(), final)
        done_once |= dones
    return {"episodes": env.num_envs, "success_rate": float(success.float().mean()),
            "mean_final_error": float(final.mean())}


def random_subgoals(policy, env: LocalSegmentsVecEnv, steps: int) -> dict:
    """Fraction of random sub-goals reached per segment in ``steps`` steps of ``env``, and their final error."""
    obs = env.get_observations()
    ended, errors = 0, 0.0  # a sub-goal's final error: its distance in the step it was redrawn (or its episode ended)
    with torch.inference_mode():
        for _ in range(steps):
            obs, *_ = env.step(policy(obs).clamp(-1.0, 1.0))
            renewed = env.subgoal_counts()[2] == 0
            ended += int(renewed.sum())
            errors += float(env.last_subgoal_distance[renewed].sum())
    hits, misses = (c.sum(0).double() for c in env.subgoal_counts()[:2])
    return {"success_rate": float(hits.sum() / (hits + misses).sum().clamp(min=1)),
            "per_segment": (hits / (hits + misses).clamp(min=1)).tolist(), "subgoals": int((hits + misses).sum()),
            "mean_final_error": errors / max(1, ended)}


def evaluate_batched(checkpoint: str | Path, num_arms: int = 256, seed: int = 0, num_segments: int | None = None,
                     kind: str | None = None, steps: int = 400, device: str = "cpu", **env_cfg) -> dict:
    """Greedy (mean) performance of a checkpoint on ``num_arms`` arms of seed ``seed``.

    ``kind`` (default: what the file holds, ``"default"`` meaning the shipped hierarchy): ``"hierarchical"``,
    ``"coordinator_ppo"``, ``"flat"``, ``"flat_dqn"``, ``"marl"`` (MAPPO / IPPO): one reach episode per arm, on the
    settings it was trained with (the sub-goal frame, a flat or MAPPO / IPPO policy's episode length); ``"local"``:
    ``steps`` steps of random sub-goals per segment, within ``EVAL_TOLERANCE``. ``num_segments``: the arm (default:
    the checkpoint's own, 4 for the N-agnostic coordinator and the local policy). ``env_cfg`` overrides the env
    settings.
    """
    kind = kind or checkpoint_kind(checkpoint)
    if kind == "hierarchical":
        return _hierarchical(checkpoint, num_arms, seed, num_segments or 4, device, env_cfg)
    if kind == "coordinator_ppo":
        return _coordinator_ppo(checkpoint, num_arms, seed, num_segments, device, env_cfg)
    if kind in ("flat", "flat_dqn"):
        return _flat(checkpoint, kind, num_arms, seed, num_segments, device, env_cfg)
    if kind == "marl":
        return _marl(checkpoint, num_arms, seed, num_segments, device, env_cfg)
    if kind == "local":
        policy, meta = policy_from_checkpoint(checkpoint, device)
        n = num_segments or 4
        env = LocalSegmentsVecEnv(num_arms, num_segments=n, device=device, seed=seed,
                                  **{**meta.get("env_cfg", {}), "goal_tolerance": EVAL_TOLERANCE, **env_cfg})
        result = random_subgoals(policy, env, steps)
        return {"task": "local", "num_segments": n, "success_rate": result["success_rate"],
                "per_segment": result["per_segment"], "subgoals": result["subgoals"], "seed": seed,
                "mean_final_error": result["mean_final_error"]}
    raise ValueError(f"kind: expected 'hierarchical', 'coordinator_ppo', 'flat', 'flat_dqn', 'marl' or 'local', "
                     f"got {kind!r}")


def _check_trained(n: int, num_segments: int | None) -> None:
    if num_segments is not None and num_segments != n:
        raise ValueError(f"num_segments: this checkpoint was trained for {n} segments, got {num_segments}")


def _hierarchical(checkpoint, num_arms: int, seed: int, num_segments: int, device: str, env_cfg: dict) -> dict:
    data = load_checkpoint(checkpoint, "hierarchical", num_segments)
    if is_goal_setter(data):  # the learned goal-setter, in the env it trains in
        net = load_net(data, checkpoint)
        policy = policy_from_checkpoint(checkpoint, device, "hierarchical", num_segments)[0]
        return {**subgoal_rollout(net, num_segments, num_arms, seed, policy=policy, **env_cfg),
                "task": "reach", "seed": seed, "coordinator": "learned"}
    coord = IKStepDQN(checkpoint, num_segments)
    n = coord.num_segments
    policy = policy_from_checkpoint(checkpoint, device, "hierarchical", n)[0]
    env_cfg = {"subgoal_frame": coord.subgoal_frame, **env_cfg}  # as trained

    def plan(env):
        f = env.fields()
        return coord.plans(env, coord.act(f.tips, f.goal, coord.reach))

    result = reach_rollout(plan, policy, n, num_arms, seed, device, **env_cfg)
    return {**result, "coordinator": "dqn"}


def _coordinator_ppo(checkpoint, num_arms: int, seed: int, num_segments: int | None, device: str,
                     env_cfg: dict) -> dict:
    actor, meta = policy_from_checkpoint(checkpoint, device, "coordinator_ppo")
    n = int(meta["num_segments_trained"])
    _check_trained(n, num_segments)
    local = policy_from_checkpoint(meta["local_source"], device)[0]
    arm = make_config(num_segments=n).arm
    planner, reach = IKPlanner(arm), float(arm.reach)

    def plan(env):
        obs = TensorDict({"policy": continuous_observation(env.fields(), reach)}, batch_size=[env.num_envs])
        return planner(env, step_size(actor(obs)[:, 0]))

    env_cfg = {"subgoal_frame": meta.get("subgoal_frame", "world"), **env_cfg}
    return {**reach_rollout(plan, local, n, num_arms, seed, device, **env_cfg), "coordinator": "ppo"}


@torch.inference_mode()
def _flat(checkpoint, kind: str, num_arms: int, seed: int, num_segments: int | None, device: str,
          env_cfg: dict) -> dict:
    if kind == "flat":
        policy, meta = policy_from_checkpoint(checkpoint, device, "flat")
        n, trained_cfg = int(meta["num_segments_trained"]), meta["env_cfg"]
        act = lambda obs: policy(obs).clamp(-1.0, 1.0)  # noqa: E731
    else:
        greedy, data = greedy_actor(checkpoint, device)
        n, trained_cfg, meta = int(data["num_segments"]), data["env_cfg"], {}
        act = lambda obs: greedy(obs["policy"])  # noqa: E731
    _check_trained(n, num_segments)
    env = FlatArmVecEnv(num_arms, num_segments=n, device=device, seed=seed, **{**trained_cfg, **env_cfg})
    controller = flat_label(meta.get("algo", "ppo") if kind == "flat" else "dqn")  # (flat checkpoints: PPO, TD3, ...)
    return {"task": "reach", "num_segments": n, "seed": seed, "controller": controller, **flat_episodes(env, act)}


def _marl(checkpoint, num_arms: int, seed: int, num_segments: int | None, device: str, env_cfg: dict) -> dict:
    policy, meta = policy_from_checkpoint(checkpoint, device, "marl")
    n = num_segments or int(meta["num_segments_trained"])  # (the shared segment policy runs on any N)
    env = SegmentsReachVecEnv(num_arms, num_segments=n, device=device, seed=seed, critic="local",
                              **{**meta["env_cfg"], **env_cfg})
    act = lambda obs: policy(obs).clamp(-1.0, 1.0)  # noqa: E731
    return {"task": "reach", "num_segments": n, "seed": seed, "controller": meta.get("algo", "marl"),
            **first_episodes(env, act)}
