"""``segarm experiment``: reproduce a claim (paper: Table I, Fig. 5, Fig. 6; extend: longer arms)."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from ..experiments import extend, paper


def run(args) -> int:
    torch.set_num_threads(args.threads)
    args.out = args.out or f"runs/{args.which}"
    if args.which == "paper":
        if args.merge:
            rows = paper.merge(args.merge, args.out)
        else:
            rows = paper.run(tuple(args.segments or (2, 4, 8)), tuple(args.seeds), args.arm_steps, args.out,
                             args.local, not args.phase2_only, eval_arms=args.episodes, progress=not args.json,
                             equal_wall=args.equal_wall, methods=tuple(args.methods))
        print(json.dumps(rows) if args.json else (Path(args.out) / "table1.md").read_text())
        return 0
    rows = extend.run(tuple(args.segments or (4, 5, 6, 8, 12, 16)), args.local, args.env_steps, args.episodes,
                      args.seed, args.out, not args.json, tuple(args.train_on), args.rounds, args.agnostic_on)
    print(json.dumps(rows) if args.json else (Path(args.out) / "extend.md").read_text())
    return 0
