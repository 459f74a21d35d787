"""The ``segarm`` command."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _demo(args) -> int:
    import segmented_arm_env as sae

    from .evaluate import reach_controller
    from .rollout import evaluate, run_episode, summary, table, video_path, write_video

    if args.gif:
        video_path(args.gif)  # (a bad path fails before the rollouts)
    env = sae.parallel_env(num_segments=args.num_segments, backend=args.backend, render_mode="rgb_array")
    n = args.num_segments
    scripted = args.controller == "scripted"
    controller = reach_controller("scripted" if scripted else "default", n)[0](env)
    what = ("scripted reference: Pinocchio DLS-IK oracle coordinator + per-segment DLS tracking (no learning)"
            if scripted else "shipped hierarchy: DQN coordinator (sub-goal plans through Pinocchio IK, each in its "
            "segment's base frame) + the shared local policy in every segment")
    print(f"{what}; {6 * n}-DOF arm ({n} segments, {args.backend} backend)")
    stats = evaluate(env, controller, args.episodes, seed=args.seed)
    print(table(stats))
    print(json.dumps(summary(stats, n)))
    if args.gif:
        frames: list = []
        run_episode(env, controller, args.seed, frames)
        print(f"wrote {write_video(frames, args.gif)} ({len(frames)} frames)")
    env.close()
    return 0


def _train(args) -> int:
    import torch

    torch.set_num_threads(args.threads)
    return {"coordinator": _train_coordinator, "hierarchical": _train_hierarchical, "flat": _train_flat,
            "local": _train_local}[args.what](args)


def _train_hierarchical(args) -> int:
    """Phase 2a (DQN coordinator, local frozen; or --coordinator), then 2b (the local policy under its plans)."""
    from .coordinator import DQNConfig, evaluate_batched, finetune_local, train

    log_dir = args.log_dir or f"runs/hierarchical_n{args.num_segments}"
    result = {}
    coordinator = args.coordinator
    if coordinator is None:
        cfg = DQNConfig(num_arms=args.num_envs or 128, env_steps=args.env_steps,
                        eps_decay=max(1, args.env_steps // 2), eps_schedule=args.eps_schedule)
        result["phase_2a"] = train(args.num_segments, args.local, args.seed, cfg, log_dir=f"{log_dir}/coordinator",
                                   subgoal_frame=args.subgoal_frame, agnostic=args.agnostic)
        coordinator = result["phase_2a"]["checkpoint"]
    result["eval_2a"] = evaluate_batched(coordinator, 256, args.seed + 10_000, args.num_segments)
    rounds = args.demonstrations if args.demonstrations or args.iterations else 6  # neither given: DAgger, 6
    phase_b = finetune_local(coordinator, args.iterations or 0, args.num_envs or 64, args.seed, log_dir,
                             num_segments=args.finetune_segments or args.num_segments,
                             local_checkpoint=None if args.local == "default"
                             else args.local, demonstrations=rounds)
    result["phase_2b"] = phase_b
    result["eval_2b"] = evaluate_batched(phase_b["hierarchical_checkpoint"], 256, args.seed + 10_000,
                                         args.num_segments)
    if args.ship:
        result["shipped"] = _ship(phase_b["hierarchical_checkpoint"], "hierarchical_default_any.pt")
    print(json.dumps(result, indent=1))
    return 0


def _train_flat(args) -> int:
    from .curves import export

    args.algo = args.algo or "ppo"
    log_dir = args.log_dir or f"runs/flat_{args.algo}_n{args.num_segments}"
    if args.algo == "ppo":
        from .flat import evaluate_batched, train

        result = train(num_envs=args.num_envs or 512, num_segments=args.num_segments, iterations=args.iterations or 700,
                       seed=args.seed, log_dir=log_dir, resume=args.resume, device=args.device)
        tags = ["/episode_success", "/distance_to_goal", "Train/mean_reward"]
    else:
        from . import flat_dqn
        from .dqn import DQNConfig

        cfg = DQNConfig(num_arms=args.num_envs or 128, env_steps=args.env_steps, eps_end=0.1,
                        eps_decay=max(1, args.env_steps // 2), eps_schedule=args.eps_schedule)
        result = flat_dqn.train(args.num_segments, args.seed, cfg, log_dir=log_dir)
        evaluate_batched = flat_dqn.evaluate_batched
        tags = ["flat_dqn/episode_success", "flat_dqn/distance_to_goal", "flat_dqn/loss"]
    curve = export(log_dir, f"{log_dir}/learning_curve", tags,
                   title=f"flat {args.algo}, {args.num_segments} segments, seed {args.seed}")
    result["eval"] = evaluate_batched(result["checkpoint"], 256, args.seed + 10_000)
    result["learning_curve"] = [str(p) for p in curve]
    if args.ship and args.algo == "ppo":
        result["shipped"] = _ship(result["checkpoint"], "flat_default.pt")
    print(json.dumps(result, indent=1))
    return 0


def _ship(path: str, name: str) -> str:
    import shutil

    from .checkpoints import SHIPPED

    SHIPPED.mkdir(exist_ok=True)
    shutil.copy(path, SHIPPED / name)
    return str(SHIPPED / name)


def _train_coordinator(args) -> int:
    from .coordinator import DQNConfig, evaluate_batched, train
    from .curves import export

    if args.algo == "ppo":  # the continuous variant
        from . import coordinator_ppo

        log_dir = args.log_dir or f"runs/coordinator_ppo_n{args.num_segments}"
        result = coordinator_ppo.train(args.num_segments, args.num_envs or 128, args.iterations or 700, args.seed,
                                       log_dir,
                                       args.local)
        result["eval"] = coordinator_ppo.evaluate_batched(result["checkpoint"], 256, args.seed + 10_000)
        print(json.dumps(result, indent=1))
        return 0

    log_dir = args.log_dir or f"runs/coordinator_n{args.num_segments}"
    cfg = DQNConfig(num_arms=args.num_envs or 128, env_steps=args.env_steps, eps_decay=max(1, args.env_steps // 2),
                    eps_schedule=args.eps_schedule)
    result = train(args.num_segments, args.local, args.seed, cfg, log_dir=log_dir, resume=args.resume,
                   agnostic=args.agnostic, subgoal_frame=args.subgoal_frame)
    curve = export(log_dir, f"{log_dir}/learning_curve",
                   ["coordinator/episode_success", "coordinator/loss", "coordinator/epsilon"],
                   title=f"DQN coordinator, {args.num_segments} segments, seed {args.seed}")
    result["eval"] = evaluate_batched(result["checkpoint"], 256, args.seed + 10_000, args.num_segments)
    result["learning_curve"] = [str(p) for p in curve]
    if args.ship:
        name = "any" if args.agnostic else f"n{args.num_segments}"
        result["shipped"] = _ship(result["checkpoint"], f"hierarchical_default_{name}.pt")
    print(json.dumps(result, indent=1))
    return 0


def _train_local(args) -> int:
    from .curves import export
    from .local import evaluate_random_subgoals, train

    args.log_dir = args.log_dir or "runs/local"
    iterations = 700 if args.iterations is None else args.iterations
    result = train(num_envs=args.num_envs or 256, num_segments=args.num_segments, iterations=iterations,
                   seed=args.seed, log_dir=args.log_dir, resume=args.resume, device=args.device,
                   demonstrations=args.demonstrations)
    tags = ["/subgoal_distance", "/subgoal_hits", "/subgoal_misses", "Train/mean_reward"] if iterations else []
    if args.demonstrations:
        tags = ["dagger/loss", "dagger/subgoal_success", *tags]
    curve = export(args.log_dir, f"{args.log_dir}/learning_curve", tags,
                   title=f"local policy, {args.num_segments} segments, seed {args.seed}")
    result["eval"] = evaluate_random_subgoals(result["checkpoint"], num_segments=args.num_segments,
                                              seed=args.seed + 10_000)
    result["learning_curve"] = [str(p) for p in curve]
    if args.ship:
        result["shipped"] = _ship(result["checkpoint"], "local_default.pt")
    print(json.dumps(result, indent=1))
    return 0


def _evaluate(args) -> int:
    from . import evaluate as ev
    from .local import LocalController, evaluate_random_subgoals

    n, progress, backend = args.num_segments, not args.json, {"backend": args.backend}
    if args.task == "local":
        result = ev.local_subgoals(LocalController(args.checkpoint, n), n, args.episodes, args.seed,
                                   progress=progress, **backend)
        if args.vec_steps:
            result["batched"] = evaluate_random_subgoals(args.checkpoint, n, seed=args.seed, steps=args.vec_steps)
    elif args.task == "hold":
        result = ev.hold_and_move_last(LocalController(args.checkpoint, n), n, args.episodes, args.seed,
                                       progress=progress, **backend)
    else:  # reach: see evaluate.reach_controller for who plays which agent
        make, env_cfg, info = ev.reach_controller(args.checkpoint, n)
        result = {**ev.reach(make, n, args.episodes, args.seed, progress=progress, **env_cfg, **backend), **info}
    result.update(checkpoint=str(args.checkpoint), backend=args.backend)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>18}: {value}")
    return 0


def _render(args) -> int:
    import segmented_arm_env as sae

    from .evaluate import reach_controller
    from .rollout import run_episode, video_path, write_video

    video_path(args.out)  # (a bad path fails before the rollout)
    make, env_cfg, info = reach_controller(args.checkpoint, args.num_segments)
    env = sae.parallel_env(num_segments=args.num_segments, backend=args.backend, render_mode="rgb_array",
                           render_width=args.width, render_height=args.height, **env_cfg)
    frames: list = []
    stats = run_episode(env, make(env), args.seed, frames)
    env.close()
    path = write_video(frames, args.out, fps=args.fps)
    print(json.dumps({"out": str(path), "frames": len(frames), "checkpoint": str(args.checkpoint),
                      "num_segments": args.num_segments, "backend": args.backend, "seed": args.seed,
                      "success": stats.success, "final_error": stats.final_error, "steps": stats.steps, **info}))
    return 0


def _experiment(args) -> int:
    import torch

    from .experiments import extend, paper

    torch.set_num_threads(args.threads)
    args.out = args.out or f"runs/{args.which}"
    if args.which == "paper":
        rows = paper.run(tuple(args.segments or (2, 4, 8)), tuple(args.seeds), args.arm_steps, args.out, args.local,
                         not args.phase2_only, eval_arms=args.episodes, progress=not args.json)
        print(json.dumps(rows) if args.json else (Path(args.out) / "table1.md").read_text())
        return 0
    rows = extend.run(tuple(args.segments or (4, 5, 6, 8, 12, 16)), args.local, args.env_steps, args.episodes,
                      args.seed, args.out, progress=not args.json, subgoal_frame=args.subgoal_frame,
                      agnostic_on=args.agnostic_on)
    print(json.dumps(rows) if args.json else (Path(args.out) / "extend.md").read_text())
    return 0


def _bench(args) -> int:
    import torch

    from . import bench, vecbench

    torch.set_num_threads(1)
    env_rows = bench.run_all(steps=60, rounds=3) if args.quick else bench.run_all()
    vec_rows = vecbench.run_all(arms=(256,), segments=(4,)) if args.quick else vecbench.run_all()
    training = vecbench.bench_training(iterations=1 if args.quick else 10)
    if args.json:
        print(json.dumps({"env_step": env_rows, "vec_step": vec_rows, "training": training}))
    else:
        print(bench.markdown(env_rows), vecbench.markdown(vec_rows), sep="\n\n")
        print(f"\nPPO training (segarm train local, {training['rows']} rows, {training['iterations']} iterations): "
              f"{training['segment_samples_per_s'] / 1e3:.1f}k segment-samples/s")
    return 0


def _integer(minimum: int):
    """An argparse type: an integer >= ``minimum`` (argparse names the option in its error)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


POSITIVE, NON_NEGATIVE = _integer(1), _integer(0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="segarm", description="Hyper-redundant segmented arm: envs, agents, benchmarks.")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="rollouts of the shipped hierarchical policy: success table and a GIF")
    d.add_argument("--controller", choices=["hierarchical", "scripted"], default="hierarchical",
                   help="hierarchical: shipped DQN coordinator + local policy; scripted: the classical IK reference")
    d.add_argument("--num-segments", type=POSITIVE, default=4)
    d.add_argument("--backend", choices=["kinematic", "mujoco"], default="kinematic")
    d.add_argument("--episodes", type=POSITIVE, default=5)
    d.add_argument("--seed", type=NON_NEGATIVE, default=0)
    d.add_argument("--gif", default="demo.gif", help="output GIF/MP4 path ('' to skip)")
    d.set_defaults(fn=_demo)
    t = sub.add_parser("train", help="train a policy (rsl-rl PPO; TensorBoard logs, checkpoints, learning curve)")
    t.add_argument("what", choices=["local", "coordinator", "hierarchical", "flat"],
                   help="local: the shared segment policy on random sub-goals (rsl-rl PPO); coordinator: the DQN "
                        "goal-setter over a frozen local policy; hierarchical: that, then the local policy "
                        "fine-tuned under the coordinator's plans; flat: one PPO policy over all 6N joints")
    t.add_argument("--algo", choices=["ppo", "dqn"], default=None,
                   help="flat: rsl-rl PPO (default, --iterations) or DQN over discretised joint steps (--env-steps);"
                        " coordinator: DQN (default, --env-steps) or the continuous PPO variant (--iterations)")
    t.add_argument("--num-envs", type=POSITIVE, default=None,
                   help="arms simulated at once (local 256, coordinator 128)")
    t.add_argument("--num-segments", type=POSITIVE, default=4)
    t.add_argument("--iterations", type=NON_NEGATIVE, default=None,
                   help="PPO iterations (local, flat, coordinator --algo ppo: default 700; hierarchical: PPO in phase "
                        "2b, default 0)")
    t.add_argument("--coordinator", default=None,
                   help="hierarchical: skip phase 2a and fine-tune under this coordinator ('default': the shipped one)")
    t.add_argument("--env-steps", type=POSITIVE, default=6000, help="DQN (coordinator, flat dqn): batched env steps")
    t.add_argument("--local", default="default", help="coordinator: the frozen local policy checkpoint")
    t.add_argument("--agnostic", action="store_true",
                   help="coordinator: N-agnostic input (goal - end effector, end effector, goal): runs on any N")
    t.add_argument("--eps-schedule", choices=["linear", "exponential"], default="linear",
                   help="coordinator: epsilon decay")
    t.add_argument("--subgoal-frame", choices=["base", "world"], default="base",
                   help="coordinator, hierarchical: sub-goals each in its segment's base frame (default) or in the "
                        "world frame")
    t.add_argument("--demonstrations", type=NON_NEGATIVE, default=0,
                   help="DAgger rounds from the IK expert (agents/demonstrations.py); local: before PPO; "
                        "hierarchical: phase 2b, on the states the hierarchy visits (default 6)")
    t.add_argument("--finetune-segments", type=POSITIVE, nargs="+", default=None,
                   help="hierarchical with an N-agnostic coordinator: phase 2b on arms of these sizes at once "
                        "(default: --num-segments)")
    t.add_argument("--seed", type=NON_NEGATIVE, default=0)
    t.add_argument("--log-dir", default=None, help="default: runs/local, runs/coordinator_n{N}")
    t.add_argument("--resume", default=None, help="checkpoint to continue from")
    t.add_argument("--device", default="cpu")
    t.add_argument("--threads", type=POSITIVE, default=2, help="torch CPU threads")
    t.add_argument("--ship", action="store_true",
                   help="copy the final checkpoint into the package as 'default' (coordinator: for this "
                        "--num-segments, or for every N with --agnostic; hierarchical: for every N; flat: PPO, "
                        "for its N)")
    t.set_defaults(fn=_train)
    e = sub.add_parser("evaluate", help="evaluate a checkpoint ('default' = shipped) on held-out seeds")
    # 'default' means the shipped local policy for --task local/hold, the shipped hierarchy for --task reach
    e.add_argument("checkpoint", help="a checkpoint file, 'default' for the one shipped in the package, or "
                                      "'scripted' (--task reach) for the classical IK reference")
    e.add_argument("--task", choices=["local", "reach", "hold"], default="local",
                   help="local: random sub-goals per segment; hold: move the last sub-goal, hold the others; "
                        "reach: global goals; a hierarchical checkpoint ('default' included) plays every agent, "
                        "a local one runs under the IK-oracle coordinator")
    e.add_argument("--num-segments", type=POSITIVE, default=4)
    e.add_argument("--episodes", type=POSITIVE, default=100)
    e.add_argument("--seed", type=NON_NEGATIVE, default=1000)
    e.add_argument("--backend", choices=["kinematic", "mujoco"], default="kinematic",
                   help="the env's physics (the shipped policies were trained on the kinematic backend)")
    e.add_argument("--vec-steps", type=NON_NEGATIVE, default=0,
                   help="also evaluate this many batched steps (local task)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(fn=_evaluate)
    r = sub.add_parser("render", help="a GIF/MP4 of one reach episode (goal and sub-goal markers drawn)")
    r.add_argument("checkpoint", nargs="?", default="default",
                   help="'default' (the shipped hierarchy), 'scripted' (the classical IK reference), or a "
                        "hierarchical, flat or local checkpoint file (a local one under the IK-oracle coordinator)")
    r.add_argument("--num-segments", type=POSITIVE, default=4)
    r.add_argument("--backend", choices=["kinematic", "mujoco"], default="kinematic")
    r.add_argument("--seed", type=NON_NEGATIVE, default=0, help="the episode's seed (goal and start pose)")
    r.add_argument("--out", default="rollout.gif", help="output path: .gif, or .mp4 (needs imageio-ffmpeg)")
    r.add_argument("--fps", type=POSITIVE, default=25)
    r.add_argument("--width", type=POSITIVE, default=480)
    r.add_argument("--height", type=POSITIVE, default=480)
    r.set_defaults(fn=_render)
    x = sub.add_parser("experiment", help="reproduce a claim; writes CSV, PNG and a markdown table")
    x.add_argument("which", choices=["paper", "extend"],
                   help="paper: hierarchy vs flat PPO vs flat DQN on 12/24/48 DOF (Fig. 5, Fig. 6, Table I); "
                        "extend: the 4-segment local policy, unchanged, on longer arms (coordinator retrained per N)")
    x.add_argument("--segments", type=POSITIVE, nargs="+", default=None,
                   help="arm sizes (paper: 2 4 8; extend: 4 5 6 8 12 16)")
    x.add_argument("--seeds", type=NON_NEGATIVE, nargs="+", default=[0, 1, 2], help="paper: training seeds")
    x.add_argument("--arm-steps", type=POSITIVE, default=1_000_000,
                   help="paper: training budget per run (arm-steps; phase 2 for the hierarchy)")
    x.add_argument("--phase2-only", action="store_true",
                   help="paper: do not add the local policy's pre-training cost to the flat methods' budget")
    x.add_argument("--local", default="default", help="the frozen local policy checkpoint")
    x.add_argument("--env-steps", type=POSITIVE, default=6000, help="extend: DQN training budget per N (batched steps)")
    x.add_argument("--episodes", type=POSITIVE, default=256, help="held-out evaluation episodes per run")
    x.add_argument("--seed", type=NON_NEGATIVE, default=0, help="extend: training seed")
    x.add_argument("--out", default=None, help="output folder (default runs/paper, runs/extend)")
    x.add_argument("--threads", type=POSITIVE, default=2, help="torch CPU threads")
    x.add_argument("--agnostic-on", type=POSITIVE, default=8,
                   help="extend: train the N-agnostic coordinator on this many segments (0: skip it)")
    x.add_argument("--subgoal-frame", choices=["base", "world"], default="base",
                   help="extend: how the coordinators hand out sub-goals (each segment's base frame, or world)")
    x.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    x.set_defaults(fn=_experiment)
    b = sub.add_parser("bench", help="env step vs the bare Pinocchio / MuJoCo call; batched engine throughput")
    b.add_argument("--json", action="store_true", help="print one JSON object {env_step: [...], vec_step: [...]}")
    b.add_argument("--quick", action="store_true", help="fewer rounds (smoke run)")
    b.set_defaults(fn=_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except ValueError as exc:  # bad input (a checkpoint, a size, a path): said in one line, exit status 2
        print(f"segarm {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
