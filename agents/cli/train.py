"""``segarm train``: every recipe ends alike (:func:`finish`): learning curves, held-out evaluation, shipping."""

from __future__ import annotations

import json
import os
import sys

import torch

from segmented_arm_env.config import EnvConfig

from ..algorithms.dqn import DQNConfig
from ..algorithms.ppo import TRAIN_CFG
from ..checkpoints import ship
from ..curves import export
from ..evaluation.batched import evaluate_batched
from ..policies.goal_setter import with_local
from ..train import flat as flat_recipes
from ..train import goal_setter_apg, goal_setter_ppo, goal_setter_rl
from ..train import goal_setter_dagger as goal_setter_recipes
from ..train import ik_step_dqn as ik_step_recipes
from ..train import local as local_recipe
from ..train import marl as marl_recipes
from ..train.finetune import finetune_local, finetune_under_goal_setter
from . import recipes


def auto_threads() -> int:
    """CPU threads for training: the cores the last minute's load leaves free (at least 1). On a shared machine two
    OpenMP threads on one free core cost 3x: they spin at every barrier (benchmarks/RESULTS.md)."""
    cores = os.cpu_count() or 1
    try:
        busy = os.getloadavg()[0]
    except OSError:  # (no load average on this platform)
        busy = 0.0
    return max(1, min(cores, int(cores - busy + 0.5)))


def distributed(args) -> int:
    """This process's rank under ``torchrun`` (``WORLD_SIZE`` > 1; else 0), ``args`` set for rsl-rl's multi-GPU path:
    the device ``cuda:LOCAL_RANK``, the seed + rank (each process its own arms), ranks > 0 logging into
    ``{log_dir}/rank{RANK}`` (rsl-rl averages the gradients and keeps the weights equal; rank 0 evaluates and
    ships). Only the rsl-rl recipes (local, mappo, ippo, flat and ik-step-dqn with ``--algo ppo``) run so."""
    world, rank = int(os.getenv("WORLD_SIZE", "1")), int(os.getenv("RANK", "0"))
    if world <= 1:
        return 0
    if not (args.what in ("local", "mappo", "ippo")
            or (args.what in ("flat", "ik-step-dqn") and getattr(args, "algo", None) == "ppo")):
        raise ValueError(f"torchrun (WORLD_SIZE={world}): only the rsl-rl PPO recipes run on several GPUs "
                         f"(local, mappo, ippo, flat/ik-step-dqn --algo ppo), got {args.what!r}")
    if not str(args.device).startswith("cuda"):
        raise ValueError(f"--device: torchrun (WORLD_SIZE={world}) needs --device cuda (one GPU per process, NCCL), "
                         f"got {args.device!r}")
    args.device = f"cuda:{int(os.getenv('LOCAL_RANK', '0'))}"
    args.seed += rank
    if rank and args.log_dir:
        args.log_dir = f"{args.log_dir}/rank{rank}"
    elif rank:
        args.log_dir = f"runs/{args.what}_rank{rank}"
    return rank


def run(args) -> int:
    """Train the recipe ``args.what`` (``segarm train RECIPE``) with its config (:mod:`agents.cli.recipes`)."""
    cfg = recipes.config(args)
    torch.set_num_threads(cfg.threads or auto_threads())
    rank = distributed(cfg)
    if rank:
        cfg.ship = False
    return RUN[cfg.what](cfg)


def finish(args, result: dict, checkpoint: str, kind: str | None = None, log_dir: str | None = None,
           tags: list[str] | None = None, title: str = "", eval_key: str = "eval", ship_as: str | None = None) -> int:
    """Export the learning curves of ``tags`` (CSV + PNG + markdown) from ``log_dir``, evaluate ``checkpoint`` on
    held-out seeds into ``result[eval_key]``, ship it as the ``"default"`` of ``ship_as``, print ``result``."""
    if int(os.getenv("WORLD_SIZE", "1")) > 1 and int(os.getenv("RANK", "0")):  # (torchrun: rank 0 reports)
        return 0
    curve = None if tags is None else export(log_dir, f"{log_dir}/learning_curve", tags, title=title)
    result[eval_key] = evaluate_batched(checkpoint, 256, args.seed + 10_000, args.num_segments, kind=kind)
    if curve is not None:
        result["learning_curve"] = [str(p) for p in curve]
    if ship_as is not None:
        result["shipped"] = str(ship(checkpoint, ship_as, " ".join(["segarm", *sys.argv[1:]])))
    print(json.dumps(result, indent=1))
    return 0


def _dqn_config(args, **extra) -> DQNConfig:
    env_steps = 6000 if args.env_steps is None else args.env_steps
    if env_steps < 1:
        raise ValueError(f"--env-steps: expected an integer >= 1 for DQN, got {env_steps}")
    return DQNConfig(num_arms=args.num_envs or 128, env_steps=env_steps, eps_decay=max(1, env_steps // 2),
                     eps_schedule=args.eps_schedule, **extra)


def local(args: recipes.Local) -> int:
    log_dir = args.log_dir or "runs/local"
    iterations = 700 if args.iterations is None else args.iterations
    env_cfg, ppo = dict(args.env), dict(args.ppo)
    known = set(EnvConfig.__dataclass_fields__) - {"num_segments"}
    if set(env_cfg) - known:
        raise ValueError(f"--env: unknown setting(s) {sorted(set(env_cfg) - known)}; known: {sorted(known)}")
    ppo_keys = set(TRAIN_CFG["algorithm"]) | {"use_mixed_precision", "normalize_advantage_per_mini_batch",
                                              "use_clipped_value_loss"}
    if set(ppo) - ppo_keys:
        raise ValueError(f"--ppo: unknown setting(s) {sorted(set(ppo) - ppo_keys)}; known: {sorted(ppo_keys)}")
    coordinator = None
    if args.replay_hard is not None:
        if args.hold_subgoals is None or args.hold_top:
            raise ValueError("--replay-hard: needs --hold-subgoals P (without --hold-top)")
        coordinator = local_recipe.HardReplay(args.hold_subgoals, args.replay_hard, args.seed, args.device)
    elif args.hold_subgoals is not None:
        coordinator = local_recipe.hold_or_reach(args.hold_subgoals, args.seed, args.device, args.hold_top)
    result = local_recipe.train(num_envs=args.num_envs or 256, num_segments=args.num_segments, iterations=iterations,
                                seed=args.seed, log_dir=log_dir, resume=args.resume, device=args.device,
                                demonstrations=args.demonstrations, ppo={"algorithm": ppo} if ppo else None,
                                coordinator=coordinator, demo_loss=args.demo_loss, demo_decay=args.demo_decay,
                                distribution=args.distribution,
                                **env_cfg)
    tags = ["/subgoal_distance", "/subgoal_hits", "/subgoal_misses", "Train/mean_reward"] if iterations else []
    if args.demonstrations:
        tags = ["dagger/loss", "dagger/subgoal_success", *tags]
    return finish(args, result, result["checkpoint"], "local", log_dir, tags,
                  f"local policy, {args.num_segments} segments, seed {args.seed}",
                  ship_as="local" if args.ship else None)


def goal_setter(args: recipes.GoalSetter) -> int:
    """The learned goal-setter: DAgger of the clearance IK teacher (--iterations rounds, from --start if given), then
    RL (--env-steps, 0: none): --algo td3 (default) or dqn (the branching head), ppo (the continuous head,
    on-policy, anchored to the imitation) or apg (the continuous head, analytic policy gradients)."""
    log_dir = args.log_dir or "runs/subgoals"
    head = "dqn" if args.algo == "dqn" else "continuous"
    sizes, arms = tuple(args.sizes), args.num_envs or 64
    mix = tuple(goal_setter_recipes.TASKS[k] for k in args.mix)
    result, checkpoint = {}, args.start
    rounds = 30 if args.iterations is None else args.iterations
    if rounds:
        cfg = goal_setter_recipes.ImitationConfig(rounds=rounds, num_arms=arms, sizes=sizes,
                                                  teacher_rounds=args.teacher_rounds, learning_rate=args.learning_rate,
                                                  final_learning_rate=args.final_learning_rate, updates=args.updates,
                                                  near_weight=args.near_weight,
                                                  clearance_weight=args.clearance_weight,
                                                  clearance_within=args.clearance_within,
                                                  teacher_influence=args.teacher_influence,
                                                  blind_teacher=args.blind_teacher)
        imitation = goal_setter_recipes.imitate(args.local, args.seed, cfg, log_dir, head=head, mix=mix,
                                                start=checkpoint, save_every=args.save_every)
        result["imitation"] = {k: imitation[k] for k in ("checkpoint", "wall_time_s")}
        checkpoint = imitation["checkpoint"]
    if checkpoint is None:
        raise ValueError("--iterations 0 needs --start: the goal-setter RL starts from")
    env_steps = args.env_steps or 0
    if not rounds and not env_steps and args.local != "default":  # no training: the --start goal-setter over --local
        checkpoint = str(with_local(checkpoint, args.local, log_dir))
    if env_steps and args.algo == "apg":  # first-order RL through the differentiable kinematic arm
        cfg = goal_setter_apg.APGConfig(iterations=max(1, env_steps // args.horizon), horizon=args.horizon,
                                        num_arms=arms, sizes=sizes, clearance_weight=args.barrier_weight)
        every = None if args.save_every is None else max(1, args.save_every // cfg.horizon)  # (in iterations)
        rl = goal_setter_apg.train(checkpoint, args.local, args.seed, cfg, log_dir, mix=mix, save_every=every)
        result["rl"] = {k: rl[k] for k in ("checkpoint", "wall_time_s")}
        checkpoint = rl["checkpoint"]
    elif env_steps and args.algo == "ppo":  # on-policy, anchored to the imitation
        rl = goal_setter_ppo.train(checkpoint, args.local, args.seed, goal_setter_ppo.PPOConfig(
            env_steps=env_steps, num_arms=arms, sizes=sizes), log_dir, mix=mix, save_every=args.save_every)
        result["rl"] = {k: rl[k] for k in ("checkpoint", "wall_time_s")}
        checkpoint = rl["checkpoint"]
    elif env_steps:
        rl = goal_setter_rl.reinforce(checkpoint, args.local, args.seed, goal_setter_rl.RLConfig(
            env_steps=env_steps, num_arms=arms, sizes=sizes), log_dir, head=head, mix=mix, save_every=args.save_every)
        result["rl"] = {k: rl[k] for k in ("checkpoint", "wall_time_s")}
        checkpoint = rl["checkpoint"]
    tags = ["subgoals/loss", "subgoals/distance_to_goal", f"subgoals/success_{sizes[0]}_0"]
    return finish(args, result, checkpoint, "hierarchical", log_dir, tags,
                  f"learned goal-setter ({head}), seed {args.seed}", ship_as="hierarchical" if args.ship else None)


def ik_step_dqn(args: recipes.IKStepDQN) -> int:
    if args.algo == "ppo":  # the continuous variant
        log_dir = args.log_dir or f"runs/coordinator_ppo_n{args.num_segments}"
        result = ik_step_recipes.train_ppo(args.num_segments, args.num_envs or 128, args.iterations or 700,
                                           args.seed, log_dir, args.local)
        return finish(args, result, result["checkpoint"], "coordinator_ppo")
    log_dir = args.log_dir or f"runs/coordinator_n{args.num_segments}"
    result = ik_step_recipes.train(args.num_segments, args.local, args.seed, _dqn_config(args), log_dir=log_dir,
                                   resume=args.resume, agnostic=args.agnostic, subgoal_frame=args.subgoal_frame)
    return finish(args, result, result["checkpoint"], "hierarchical", log_dir,
                  ["coordinator/episode_success", "coordinator/loss", "coordinator/epsilon"],
                  f"IK-step DQN, {args.num_segments} segments, seed {args.seed}",
                  ship_as="hierarchical" if args.ship else None)


def ik_step_finetune(args: recipes.IKStepFinetune) -> int:
    """Phase 2a (the IK-step DQN, local frozen; or --coordinator), then 2b (the local policy under its plans)."""
    log_dir = args.log_dir or f"runs/hierarchical_n{args.num_segments}"
    result = {}
    coordinator = args.coordinator
    if coordinator is None:
        result["phase_2a"] = ik_step_recipes.train(args.num_segments, args.local, args.seed, _dqn_config(args),
                                                       log_dir=f"{log_dir}/coordinator",
                                                       subgoal_frame=args.subgoal_frame, agnostic=args.agnostic)
        coordinator = result["phase_2a"]["checkpoint"]
    result["eval_2a"] = evaluate_batched(coordinator, 256, args.seed + 10_000, args.num_segments, kind="hierarchical")
    rounds = args.demonstrations if args.demonstrations or args.iterations else 6  # neither given: DAgger, 6
    phase_b = finetune_local(coordinator, args.iterations or 0, args.num_envs or 64, args.seed, log_dir,
                             num_segments=args.finetune_segments or args.num_segments,
                             local_checkpoint=None if args.local == "default" else args.local, demonstrations=rounds)
    result["phase_2b"] = phase_b
    return finish(args, result, phase_b["hierarchical_checkpoint"], "hierarchical", eval_key="eval_2b",
                  ship_as="hierarchical" if args.ship else None)


def flat(args: recipes.Flat) -> int:
    algo = args.algo or "ppo"
    log_dir = args.log_dir or f"runs/flat_{algo}_n{args.num_segments}"
    if algo == "ppo":
        result = flat_recipes.train(num_envs=args.num_envs or 512, num_segments=args.num_segments,
                                    iterations=args.iterations or 700, seed=args.seed, log_dir=log_dir,
                                    resume=args.resume, device=args.device)
        tags = ["/episode_success", "/distance_to_goal", "Train/mean_reward"]
    else:
        result = flat_recipes.train_dqn(args.num_segments, args.seed, _dqn_config(args, eps_end=0.1), log_dir=log_dir)
        tags = ["flat_dqn/episode_success", "flat_dqn/distance_to_goal", "flat_dqn/loss"]
    return finish(args, result, result["checkpoint"], "flat" if algo == "ppo" else "flat_dqn", log_dir, tags,
                  f"flat {algo}, {args.num_segments} segments, seed {args.seed}",
                  ship_as="flat" if args.ship and algo == "ppo" else None)


def marl(args: recipes.MAPPO) -> int:
    """MAPPO (centralised critic) or IPPO (each segment's own critic): one shared segment policy, global reward."""
    log_dir = args.log_dir or f"runs/{args.what}_n{args.num_segments}"
    result = marl_recipes.train(args.what, num_envs=args.num_envs or 512, num_segments=args.num_segments,
                                iterations=700 if args.iterations is None else args.iterations, seed=args.seed,
                                log_dir=log_dir, resume=args.resume, device=args.device)
    return finish(args, result, result["checkpoint"], "marl", log_dir,
                  ["/episode_success", "/distance_to_goal", "Train/mean_reward"],
                  f"{args.what.upper()}, {args.num_segments} segments, seed {args.seed}",
                  ship_as="marl" if args.ship else None)


def goal_setter_dqn(args: recipes.GoalSetterDQN) -> int:
    """The DQN goal-setter from reward alone (:mod:`agents.train.goal_setter_dqn`)."""
    from ..train import goal_setter_dqn as recipe

    cfg = recipe.RewardDQNConfig(env_steps=args.env_steps, num_arms=args.num_envs, sizes=tuple(args.sizes),
                                 her=args.her, eps_start=args.eps_start, eval_arms=args.eval_arms,
                                 n_step=args.n_step)
    mix = tuple(goal_setter_recipes.TASKS[k] for k in args.mix)
    trained = recipe.train(args.local, args.seed, cfg, args.log_dir, mix=mix, start=args.start)
    result = {k: trained[k] for k in ("checkpoint", "wall_time_s")}
    return finish(args, result, result["checkpoint"], "hierarchical", args.log_dir,
                  [*(f"goal_setter_dqn/success_{n}" for n in args.sizes), "goal_setter_dqn/q_mean",
                   "goal_setter_dqn/return_mean"],
                  f"reward-only DQN goal-setter, sizes {args.sizes}, seed {args.seed}",
                  ship_as="hierarchical" if args.ship else None)


def goal_setter_apg_recipe(args: recipes.GoalSetterAPG) -> int:
    """The continuous goal-setter from reward alone (:mod:`agents.train.goal_setter_apg`, from a random start)."""
    cfg = goal_setter_apg.APGConfig(iterations=args.iterations, horizon=args.horizon, num_arms=args.num_envs,
                                    sizes=tuple(args.sizes), learning_rate=args.learning_rate,
                                    clearance_weight=args.barrier_weight)
    mix = tuple(goal_setter_recipes.TASKS[k] for k in args.mix)
    trained = goal_setter_apg.train(args.start, args.local, args.seed, cfg, args.log_dir, mix=mix, reward_only=True)
    result = {k: trained[k] for k in ("checkpoint", "wall_time_s")}
    tags = [f"subgoals/success_{n}_{j}" for n in args.sizes for j in range(len(mix))]
    return finish(args, result, result["checkpoint"], "hierarchical", args.log_dir, [*tags, "subgoals/loss"],
                  f"reward-only continuous goal-setter (APG), sizes {args.sizes}, seed {args.seed}",
                  ship_as="hierarchical" if args.ship else None)


def local_finetune(args: recipes.LocalFinetune) -> int:
    """Phase 2b from reward alone: the local policy under a learned goal-setter (:func:`finetune_under_goal_setter`)."""
    trained = finetune_under_goal_setter(args.start, args.iterations, args.num_envs, args.num_segments, args.seed,
                                         args.log_dir, critic_warmup=args.critic_warmup)
    result = {k: trained[k] for k in ("checkpoint", "hierarchical_checkpoint", "wall_time_s")}
    tags = ["/episode_success", "/subgoal_distance", "Train/mean_reward"]
    return finish(args, result, result["hierarchical_checkpoint"], "hierarchical", f"{args.log_dir}/local", tags,
                  f"phase 2b under {args.start}, {args.num_segments} segments, seed {args.seed}",
                  ship_as="hierarchical" if args.ship else None)


def flat_td3(args: recipes.TD3) -> int:
    """Flat DDPG or TD3 (the recipe's name) with fixed or adaptive exploration (:mod:`agents.train.td3`)."""
    from ..train import td3 as recipe

    log_dir = args.log_dir or f"runs/{args.what}_{args.exploration}_n{args.num_segments}"
    trained = recipe.train(args.num_segments, args.what, args.exploration, args.seed, args.env_steps, args.num_envs,
                           log_dir, save_every=args.save_every, reward=args.reward, updates=args.updates,
                           her=args.her_goals if args.her else 0, demonstrations=args.demonstrations,
                           curiosity=args.curiosity, episode_length=args.episode_length)
    result = {"checkpoint": trained["checkpoint"], "wall_time_s": trained["wall_time_s"],
              "last": trained["history"][-1]}
    tags = [f"{args.what}/{k}" for k in ("success_rate", "mean_return", "epsilon", "q", "critic_loss")]
    extras = [s for s, on in (("HER", args.her), (f"{args.demonstrations} demonstrations", args.demonstrations),
                              (f"curiosity {args.curiosity}", args.curiosity)) if on]
    return finish(args, result, result["checkpoint"], "flat", log_dir, tags,
                  f"flat {args.what.upper()} ({', '.join([f'{args.exploration} exploration', *extras])}), "
                  f"{args.num_segments} segments, seed {args.seed}", ship_as="flat" if args.ship else None)


RUN = {"local": local, "goal-setter": goal_setter, "goal-setter-dqn": goal_setter_dqn,
       "goal-setter-apg": goal_setter_apg_recipe, "ik-step-dqn": ik_step_dqn,
       "ik-step-finetune": ik_step_finetune, "local-finetune": local_finetune, "flat": flat, "mappo": marl,
       "ippo": marl, "ddpg": flat_td3,
       "td3": flat_td3}  # (each recipe of agents.cli.recipes: the function that trains it)
