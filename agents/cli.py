"""The ``segarm`` command."""

from __future__ import annotations

import argparse
import json
import sys


def _demo(args) -> int:
    import segmented_arm_env as sae

    from .controllers import ScriptedController
    from .rollout import evaluate, run_episode, summary, table, write_video

    env = sae.parallel_env(num_segments=args.num_segments, backend=args.backend, render_mode="rgb_array")
    controller = ScriptedController(env)
    print(f"Scripted reference on a {6 * args.num_segments}-DOF arm ({args.num_segments} segments, "
          f"{args.backend} backend): Pinocchio DLS-IK oracle coordinator + per-segment DLS tracking (no learning).")
    stats = evaluate(env, controller, args.episodes, seed=args.seed)
    print(table(stats))
    print(json.dumps(summary(stats, args.num_segments)))
    if args.gif:
        frames: list = []
        run_episode(env, controller, args.seed, frames)
        print(f"wrote {write_video(frames, args.gif)} ({len(frames)} frames)")
    env.close()
    return 0


def _train(args) -> int:
    import torch

    from .curves import export
    from .local import evaluate_random_subgoals, train

    torch.set_num_threads(args.threads)
    result = train(num_envs=args.num_envs, num_segments=args.num_segments, iterations=args.iterations,
                   seed=args.seed, log_dir=args.log_dir, resume=args.resume, device=args.device)
    csv_path, png_path = export(args.log_dir, f"{args.log_dir}/learning_curve",
                                ["/subgoal_distance", "/subgoal_hits", "/subgoal_misses", "Train/mean_reward"],
                                title=f"local policy, {args.num_segments} segments, seed {args.seed}")
    result["eval"] = evaluate_random_subgoals(result["checkpoint"], num_segments=args.num_segments,
                                              seed=args.seed + 10_000)
    result["learning_curve"] = [str(csv_path), str(png_path)]
    if args.ship:
        import shutil

        from .checkpoints import SHIPPED

        SHIPPED.mkdir(exist_ok=True)
        shutil.copy(result["checkpoint"], SHIPPED / "local_default.pt")
        result["shipped"] = str(SHIPPED / "local_default.pt")
    print(json.dumps(result, indent=1))
    return 0


def _evaluate(args) -> int:
    from . import evaluate as ev
    from .local import LocalController, evaluate_random_subgoals

    n, progress = args.num_segments, not args.json
    if args.task == "local":
        result = ev.local_subgoals(LocalController(args.checkpoint, n), n, args.episodes, args.seed,
                                   progress=progress)
        if args.vec_steps:
            result["batched"] = evaluate_random_subgoals(args.checkpoint, n, seed=args.seed, steps=args.vec_steps)
    elif args.task == "hold":
        result = ev.hold_and_move_last(LocalController(args.checkpoint, n), n, args.episodes, args.seed,
                                       progress=progress)
    else:  # reach: the IK-oracle coordinator sets the sub-goals, the checkpoint drives the segments
        result = ev.reach(lambda env: ev.IKHierarchy(env, LocalController(args.checkpoint, n)), n, args.episodes,
                          args.seed, progress=progress)
        result["coordinator"] = "ik-oracle"
    result["checkpoint"] = str(args.checkpoint)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>18}: {value}")
    return 0


def _bench(args) -> int:
    import torch

    from . import bench, vecbench

    torch.set_num_threads(1)
    env_rows = bench.run_all(steps=60, rounds=3) if args.quick else bench.run_all()
    vec_rows = vecbench.run_all(arms=(256,), segments=(4,)) if args.quick else vecbench.run_all()
    if args.json:
        print(json.dumps({"env_step": env_rows, "vec_step": vec_rows}))
    else:
        print(bench.markdown(env_rows), vecbench.markdown(vec_rows), sep="\n\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="segarm", description="Hyper-redundant segmented arm: envs, agents, benchmarks.")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="scripted IK-oracle rollout: success table and a GIF")
    d.add_argument("--num-segments", type=int, default=4)
    d.add_argument("--backend", choices=["kinematic", "mujoco"], default="kinematic")
    d.add_argument("--episodes", type=int, default=5)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--gif", default="demo.gif", help="output GIF/MP4 path ('' to skip)")
    d.set_defaults(fn=_demo)
    t = sub.add_parser("train", help="train a policy (rsl-rl PPO; TensorBoard logs, checkpoints, learning curve)")
    t.add_argument("what", choices=["local"], help="local: the shared segment policy on random sub-goals")
    t.add_argument("--num-envs", type=int, default=256, help="arms simulated at once")
    t.add_argument("--num-segments", type=int, default=4)
    t.add_argument("--iterations", type=int, default=700)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--log-dir", default="runs/local")
    t.add_argument("--resume", default=None, help="checkpoint to continue from")
    t.add_argument("--device", default="cpu")
    t.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    t.add_argument("--ship", action="store_true", help="copy the final checkpoint into the package as 'default'")
    t.set_defaults(fn=_train)
    e = sub.add_parser("evaluate", help="evaluate a checkpoint ('default' = shipped) on held-out seeds")
    e.add_argument("checkpoint", help="a checkpoint file, or 'default' for the one shipped in the package")
    e.add_argument("--task", choices=["local", "reach", "hold"], default="local",
                   help="local: random sub-goals per segment; hold: move the last sub-goal, hold the others; "
                        "reach: 24-DOF goals with the IK-oracle coordinator setting sub-goals")
    e.add_argument("--num-segments", type=int, default=4)
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=1000)
    e.add_argument("--vec-steps", type=int, default=0, help="also evaluate this many batched steps (local task)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(fn=_evaluate)
    b = sub.add_parser("bench", help="env step vs the bare Pinocchio / MuJoCo call; batched engine throughput")
    b.add_argument("--json", action="store_true", help="print one JSON object {env_step: [...], vec_step: [...]}")
    b.add_argument("--quick", action="store_true", help="fewer rounds (smoke run)")
    b.set_defaults(fn=_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
