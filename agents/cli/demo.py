"""``segarm demo``: rollouts of the shipped hierarchy (or the scripted reference), a success table and a GIF."""

from __future__ import annotations

import json

import torch

import segmented_arm_env as sae

from ..evaluation.protocols import reach_controller
from ..evaluation.rollout import evaluate, recording_env, summary, table, video_path, write_video

WHAT = {"hierarchical": "shipped hierarchy: the learned goal-setter (one network sets every segment's sub-goal, in "
                        "its base frame; no IK while it acts) + the shared local policy in every segment",
        "scripted": "scripted reference: Pinocchio DLS-IK oracle coordinator + per-segment DLS tracking (no learning)",
        "avoid": "obstacle-aware scripted reference: clearance-keeping DLS-IK oracle, every segment tracking its "
                 "planned angles (no learning)"}


def run(args) -> int:
    torch.set_num_threads(1)  # (single-env rollouts: small tensors, one thread is fastest)
    if args.gif:
        video_path(args.gif)  # (a bad path fails before the rollouts)
    n = args.num_segments
    checkpoint = "default" if args.controller == "hierarchical" else args.controller
    make, _, info = reach_controller(checkpoint, n)
    observe = info.get("observes_obstacles", False)  # (the learned goal-setter; "avoid" reads the scene itself)
    slots = {"num_obstacles": args.num_obstacles} if observe and args.num_obstacles else {}
    env, controller = recording_env(make, num_segments=n, backend=args.backend, **slots)
    scene = sae.parallel_env(num_segments=n, num_obstacles=args.num_obstacles) if args.num_obstacles else None
    seen = "observed" if observe else ("read from the scene" if args.controller == "avoid" else "unobserved")
    hazards = f", {args.num_obstacles} obstacle(s) in the way, {seen}" if scene is not None else ""
    print(f"{WHAT[args.controller]}; {6 * n}-DOF arm ({n} segments, {args.backend} backend{hazards})")
    frames: list | None = [] if args.gif else None  # (every episode played, in the order of the table)
    stats = evaluate(env, controller, args.episodes, seed=args.seed, scene=scene, frames=frames)
    print(table(stats))
    result = summary(stats, n)
    if scene is None:
        del result["collision_rate"]
    print(json.dumps(result))
    if args.gif:
        print(f"wrote {write_video(frames, args.gif)} ({len(frames)} frames, {len(stats)} episodes)")
    env.close()
    return 0
