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


def _bench(args) -> int:
    import torch

    from .bench import markdown, run_all

    torch.set_num_threads(1)
    rows = run_all(steps=60, rounds=3) if args.quick else run_all()
    print(json.dumps(rows) if args.json else markdown(rows))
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
    b = sub.add_parser("bench", help="env step time vs the bare Pinocchio / MuJoCo call")
    b.add_argument("--json", action="store_true", help="print one JSON list")
    b.add_argument("--quick", action="store_true", help="fewer rounds (smoke run)")
    b.set_defaults(fn=_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
