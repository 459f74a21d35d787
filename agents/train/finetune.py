"""Phase 2b: the shared local policy trained on under a coordinator's sub-goal plans (coordinator frozen): the IK-step
DQN's, with DAgger of the IK expert and PPO (:func:`finetune_local`), or a learned goal-setter's, by PPO alone
(:func:`finetune_under_goal_setter`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

from ..algorithms.dqn import DQNConfig
from ..algorithms.ppo import distribution_of
from ..checkpoints import is_goal_setter, load_checkpoint, read, resolve
from ..policies import goal_setter as sg
from ..policies.ik_step import STEPS, IKStepDQN
from . import local
from .ik_step_dqn import save


def finetune_local(checkpoint: str | Path, iterations: int = 0, num_envs: int = 64, seed: int = 0,
                   log_dir: str = "runs/hierarchical", explore: float = 0.0,
                   num_segments: int | Sequence[int] | None = None, local_checkpoint: str | None = None,
                   demonstrations: int = 6) -> dict:
    """The local policy of a coordinator checkpoint, trained on under its plans.

    ``demonstrations`` DAgger rounds (the hierarchy drives, the IK expert labels every segment state it visits),
    then ``iterations`` of PPO. Starts from the local policy the coordinator was trained over
    (``local_checkpoint``, or the source recorded in ``checkpoint``); ``explore`` is the chance that a deciding arm
    takes a random plan, so the local policy also meets the plans the coordinator might try. An N-agnostic
    coordinator is fine-tuned on ``num_segments``: one N, or several (DAgger on all of them at once, as many
    segment rows each; ``num_envs`` arms of the first).
    Returns the new local checkpoint and a hierarchical checkpoint pairing it with the coordinator.
    """
    sizes = [num_segments] if num_segments is None or isinstance(num_segments, int) else list(num_segments)
    data = load_checkpoint(checkpoint, "coordinator", sizes[0] or 4)
    agnostic = bool(data.get("agnostic", False))
    if not agnostic:
        if len(sizes) > 1:
            raise ValueError(f"num_segments: a coordinator trained for N={data['num_segments']} fine-tunes on that N "
                             f"only, got {sizes}; train one with --agnostic for several")
        sizes = [int(data["num_segments"])]
    gen = torch.Generator().manual_seed(seed)
    log = Path(log_dir)
    start = resolve(local_checkpoint or data.get("local_source", "default"))  # full rsl-rl checkpoint

    def coordinator_for(n: int):
        coord = IKStepDQN(checkpoint, n)

        def coordinator(env) -> torch.Tensor:
            f = env.fields()
            a = coord.act(f.tips, f.goal, coord.reach)
            rand = torch.randint(len(STEPS), a.shape, generator=gen)
            return coord.plans(env, torch.where(torch.rand(a.shape, generator=gen) < explore, rand, a))

        return coord, coordinator

    n = sizes[0]
    coord, coordinator = coordinator_for(n)
    result = local.train(num_envs=num_envs, num_segments=n, iterations=iterations, seed=seed,
                         log_dir=str(log / "local"), resume=str(start), coordinator=coordinator,
                         demonstrations=demonstrations, terminate_on_success=True,
                         subgoal_frame=data["env_cfg"].get("subgoal_frame", "world"),
                         also={m: coordinator_for(m)[1] for m in sizes[1:]})
    path = log / f"hierarchical_n{n}.pt"
    qnet = coord.qnet
    optim = torch.optim.Adam(qnet.parameters())
    optim.load_state_dict(data["optimizer"])
    save(path, qnet, optim, int(data["env_steps"]), DQNConfig.from_dict(data["dqn_config"]), int(data["num_segments"]),
         result["checkpoint"], data["env_cfg"], agnostic)
    return {**result, "hierarchical_checkpoint": str(path)}


def finetune_under_goal_setter(checkpoint: str | Path, iterations: int = 100, num_envs: int = 64,
                               num_segments: int = 4, seed: int = 0, log_dir: str = "runs/phase2b",
                               progress: bool = True, critic_warmup: int = 20, freeze_normalizer: bool = True) -> dict:
    """Phase 2b from reward alone: the local policy of a learned goal-setter's hierarchy trained on by PPO under that
    goal-setter's sub-goals (frozen), on the reach task of ``num_segments`` arms: no demonstrations, no expert.

    The goal-setter decides as it does when it plays (every ``subgoal_period`` steps or once every sub-goal is
    reached, displacements of each segment's tip in its base frame); the segments learn on their sub-goal rewards,
    with the local policy's own reward settings, from the actor it was trained as (its critic is fresh where N
    differs; ``critic_warmup`` iterations fit the critic to these sub-goals first, the actor frozen;
    ``freeze_normalizer`` keeps the actor's observation normalisation as trained). Returns the new local checkpoint
    and ``hierarchical_checkpoint``: the goal-setter paired with it (its teacher record kept; no teacher is added)."""
    data = read(resolve(checkpoint, "hierarchical"))
    if not is_goal_setter(data):
        raise ValueError(f"checkpoint {checkpoint}: not a learned goal-setter (kind {data.get('kind')!r})")
    net = sg.load_net(data, checkpoint)
    source = data.get("info", {}).get("local_source")
    if source is None:
        raise ValueError(f"checkpoint {checkpoint}: records no local_source (the local policy it was trained over)")
    start = resolve(source, "local")
    before = load_checkpoint(start)["infos"]

    @torch.no_grad()
    def coordinator(env) -> torch.Tensor:  # (B, N, 3) sub-goals in the segments' base frames
        f, reach = env.fields(), env.engine.segment_reach
        return (f.tip_local + sg.displacement(net, sg.field_features(f))).clamp(-reach, reach)

    coordinator.description = f"goal-setter {checkpoint}"
    env_cfg = {**before.get("env_cfg", {}), "task": "reach", "terminate_on_success": True, "subgoal_frame": "base"}
    for key in ("max_cycles", "subgoal_period"):  # (the hierarchy's episodes and decisions, not pre-training's)
        env_cfg.pop(key, None)
    log = Path(log_dir)
    result = local.train(num_envs=num_envs, num_segments=num_segments, iterations=iterations, seed=seed,
                         log_dir=str(log / "local"), resume=str(start), coordinator=coordinator, progress=progress,
                         ppo=before.get("ppo"), distribution=distribution_of(before), critic_warmup=critic_warmup,
                         freeze_normalizer=freeze_normalizer, **env_cfg)
    part = load_checkpoint(result["checkpoint"])
    info = {**data.get("info", {}), "local_source": str(result["checkpoint"]),
            "phase2b": {"from": str(source), "iterations": iterations, "num_envs": num_envs,
                        "num_segments": num_segments, "seed": seed, "critic_warmup": critic_warmup,
                        "freeze_normalizer": freeze_normalizer}}
    path = sg.save(log / "hierarchical.pt", net, data["head"], part, info)
    return {**result, "hierarchical_checkpoint": str(path)}
