"""Segment-steps/s of ``LocalSegmentsVecEnv.step`` (FK + obs + reward + resets) vs the batched FK alone.

    python benchmarks/vec_step.py [--device cuda] [--json] [--arms 256 4096 16384] [--segments 4 16 64]

One CPU thread (``torch.set_num_threads(1)``), medians over rounds. Record results in RESULTS.md.
"""

import argparse
import json

import torch

from agents.vecbench import markdown, run_all

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--arms", type=int, nargs="+", default=[256, 4096, 16384])
    p.add_argument("--segments", type=int, nargs="+", default=[4, 16, 64])
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = run_all(args.device, args.arms, args.segments)
    print(json.dumps(rows, indent=1) if args.json else markdown(rows))
