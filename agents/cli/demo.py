"""``segarm demo``: rollouts of the shipped hierarchy (or the scripted reference), a success table and a GIF."""

from __future__ import annotations

import json

import segmented_arm_env as sae

from ..evaluation.protocols import reach_controller
from ..evaluation.rollout import evaluate, run_episode, summary, table, video_path, write_video


def run(args) -> int:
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
