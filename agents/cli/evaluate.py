"""``segarm evaluate``: a checkpoint ('default': shipped; 'scripted': the IK reference) on held-out seeds."""

from __future__ import annotations

import json

import torch

from ..evaluation.batched import evaluate_batched
from ..evaluation.protocols import hazard_reach, hold_and_move_last, local_subgoals, reach, reach_controller
from ..policies.local import LocalController


def run(args) -> int:
    torch.set_num_threads(1)  # (single-env rollouts: small tensors, one thread is fastest)
    n, progress, backend = args.num_segments, not args.json, {"backend": args.backend}
    if args.local is not None and args.task in ("local", "hold"):
        raise ValueError(f"--local: replaces a hierarchical checkpoint's local policy (--task reach, obstacles, "
                         f"failures); --task {args.task} evaluates the checkpoint itself")
    if args.task == "local":
        result = local_subgoals(LocalController(args.checkpoint, n), n, args.episodes, args.seed,
                                progress=progress, **backend)
        if args.vec_steps:
            result["batched"] = evaluate_batched(args.checkpoint, seed=args.seed, num_segments=n, kind="local",
                                                 steps=args.vec_steps)
    elif args.task == "hold":
        result = hold_and_move_last(LocalController(args.checkpoint, n), n, args.episodes, args.seed,
                                    progress=progress, **backend)
    elif args.task == "reach":  # see reach_controller for who plays which agent
        make, env_cfg, info = reach_controller(args.checkpoint, n, args.local)
        result = {**reach(make, n, args.episodes, args.seed, progress=progress, **env_cfg, **backend), **info}
    else:  # obstacles, failures: reach with them (observed by the learned goal-setter, the others blind)
        make, env_cfg, info = reach_controller(args.checkpoint, n, args.local)
        hazard = {"num_obstacles": args.num_obstacles} if args.task == "obstacles" else \
            {"joint_failures": args.joint_failures}
        result = {**hazard_reach(make, n, args.episodes, args.task, args.seed, info.get("observes_obstacles", False),
                                 progress, **hazard, **env_cfg, **backend), **info}
    result.update(checkpoint=str(args.checkpoint), backend=args.backend)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>18}: {value}")
    return 0
