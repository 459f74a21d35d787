"""A probe for the batched obstacle checks: the link-capsule clearances eager against ``torch.compile``d.

    python benchmarks/run.py geometry_compile [--arms 4096] [--links 24] [--obstacles 4] [--rounds 15]

One CPU thread, float32, fixed shapes (the engine's per-step call); medians over rounds after a warm-up, and the
compile time of the first call (inductor's C++ backend; cached on disk after the first run). The engine does not
compile anything today: this measures what fusing the chain of elementwise passes would gain.
"""

import argparse
import time

import numpy as np
import torch

from segmented_arm_env.bench import paired_medians
from segmented_arm_env.robot import geometry

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", type=int, default=4096)
    p.add_argument("--links", type=int, default=24)
    p.add_argument("--obstacles", type=int, default=4)
    p.add_argument("--rounds", type=int, default=15)
    args = p.parse_args()
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(0)
    points = torch.rand(args.arms, args.links + 1, 3, generator=gen) * 4 - 2
    spheres = torch.rand(args.arms, args.obstacles, 4, generator=gen)
    eager = geometry.link_obstacle_clearance
    t0 = time.perf_counter()
    compiled = torch.compile(eager, dynamic=False)
    compiled(points, 0.03, spheres)
    compile_s = time.perf_counter() - t0
    diff = float((compiled(points, 0.03, spheres) - eager(points, 0.03, spheres)).abs().max())
    times = paired_medians([lambda: eager(points, 0.03, spheres), lambda: compiled(points, 0.03, spheres)],
                           args.rounds, warmup=True)
    print(f"| B x L x M | eager (ms) | compiled (ms) | speed-up | first call incl. compile (s) | max diff |\n"
          f"|---|---|---|---|---|---|\n| {args.arms} x {args.links} x {args.obstacles} | {times[0] * 1e3:.2f} | "
          f"{times[1] * 1e3:.2f} | {times[0] / times[1]:.2f}x | {compile_s:.1f} | {diff:.1e} |")
    assert np.isfinite(diff) and diff < 1e-5
