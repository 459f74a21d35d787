"""``segarm evaluate``: a checkpoint ('default': shipped; 'scripted': the IK reference) on held-out seeds."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from ..evaluation.batched import evaluate_batched
from ..evaluation.protocols import hazard_reach, hold_and_move_last, local_subgoals, reach, reach_controller
from ..evaluation.report import write_report
from ..policies.local import LocalController


def out_dir(args) -> Path | None:
    """Where the CSV, markdown and PNG go: ``--out``, by default runs/evaluate/{checkpoint}_{task}_n{N}_seed{S}
    (``--out ''``: nowhere)."""
    if args.out is not None:
        return Path(args.out) if args.out else None
    name = Path(str(args.checkpoint)).stem
    return Path("runs", "evaluate", f"{name}_{args.task}_n{args.num_segments}_seed{args.seed}")


def run(args) -> int:
    torch.set_num_threads(1)  # (single-env rollouts: small tensors, one thread is fastest)
    n, progress, records = args.num_segments, not args.json, []
    common = {"progress": progress, "records": records, "backend": args.backend}
    if args.local is not None and args.task in ("local", "hold"):
        raise ValueError(f"--local: replaces a hierarchical checkpoint's local policy (--task reach, obstacles, "
                         f"failures); --task {args.task} evaluates the checkpoint itself")
    if args.task == "local":
        result = local_subgoals(LocalController(args.checkpoint, n), n, args.episodes, args.seed, **common)
        if args.vec_steps:
            result["batched"] = evaluate_batched(args.checkpoint, seed=args.seed, num_segments=n, kind="local",
                                                 steps=args.vec_steps)
    elif args.task == "hold":
        result = hold_and_move_last(LocalController(args.checkpoint, n), n, args.episodes, args.seed, **common)
    elif args.task == "reach":  # see reach_controller for who plays which agent
        make, env_cfg, info = reach_controller(args.checkpoint, n, args.local)
        result = {**reach(make, n, args.episodes, args.seed, **common, **env_cfg), **info}
    else:  # obstacles, failures: reach with them (observed by the learned goal-setter, the others blind)
        make, env_cfg, info = reach_controller(args.checkpoint, n, args.local)
        hazard = {"num_obstacles": args.num_obstacles} if args.task == "obstacles" else \
            {"joint_failures": args.joint_failures}
        result = {**hazard_reach(make, n, args.episodes, args.task, args.seed, info.get("observes_obstacles", False),
                                 **common, **hazard, **env_cfg), **info}
    result.update(checkpoint=str(args.checkpoint), backend=args.backend)
    out = out_dir(args)
    if out is not None:
        result["files"] = write_report(result, records, out)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>18}: {value}")
    return 0
