"""Segment-steps/s of ``LocalSegmentsVecEnv.step`` (FK + obs + reward + resets) vs the batched FK alone.

    python benchmarks/run.py vec_step [--device cuda] [--json] [--arms 256 4096 16384] [--segments 4 16 64]
                                  [--train-iterations 10]

One CPU thread (``torch.set_num_threads(1)``), medians over rounds; then the PPO training throughput of
``segarm train local`` (segment-samples/s, CPU). Record results in RESULTS.md.
"""

import argparse
import json

import torch

from agents.cli.bench import bench_training
from segmented_arm_env.bench import run_vec_step, vec_step_markdown

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--arms", type=int, nargs="+", default=[256, 4096, 16384])
    p.add_argument("--segments", type=int, nargs="+", default=[4, 16, 64])
    p.add_argument("--json", action="store_true")
    p.add_argument("--train-iterations", type=int, default=10, help="0: skip the training throughput")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = run_vec_step(args.device, args.arms, args.segments)
    training = bench_training(args.train_iterations) if args.train_iterations else None
    if args.json:
        print(json.dumps({"vec_step": rows, "training": training}, indent=1))
    else:
        print(vec_step_markdown(rows))
        if training:
            print(f"\nPPO training ({training['rows']} rows x {training['steps_per_iteration']} steps, "
                  f"{training['iterations']} iterations, {training['wall_time_s']} s): "
                  f"{training['segment_samples_per_s']:,} segment-samples/s")
