"""The env step and the batched step of this code against an earlier commit's, in one process (alternating
rounds, so that the shared machine's drifts hit both alike).

    python benchmarks/studies/ab_versions.py [--rev d30121c] [--rounds 21] [--clock {wall,cpu}]

The earlier ``segmented_arm_env`` is extracted with ``git archive`` into a scratch folder and imported under
another name (its modules import each other relatively). Reported: per-step medians (us for ``parallel_env``,
ms for ``LocalSegmentsVecEnv`` with one CPU thread) and new / old. ``--clock cpu`` times this thread's CPU time
instead of wall-clock (on a shared machine, the time other jobs hold the core is left out of both).
"""

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import segmented_arm_env as new
from segmented_arm_env.bench import paired_medians


def load_old(rev: str):
    root = Path(tempfile.mkdtemp(prefix="sae_old_"))
    repo = Path(__file__).resolve().parents[2]
    archive = subprocess.run(["git", "-C", str(repo), "archive", rev, "segmented_arm_env"], capture_output=True,
                             check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(root)], input=archive, check=True)
    (root / "segmented_arm_env").rename(root / "sae_old")
    sys.path.insert(0, str(root))
    import sae_old

    return sae_old


def single(mod, n: int):
    env = mod.parallel_env(num_segments=n, max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = {a: rng.uniform(-0.2, 0.2, 6).astype(np.float32) for a in env.segment_agents}
    acts["coordinator_0"] = env.tip_positions.astype(np.float32)
    flipped = {a: -v if a != "coordinator_0" else v for a, v in acts.items()}
    turns = itertools.cycle((acts, flipped))
    return lambda: env.step(next(turns))


def batched(mod, arms: int, n: int):
    env = mod.LocalSegmentsVecEnv(arms, num_segments=n, seed=0)
    actions = torch.rand(env.num_envs, 6, generator=torch.Generator().manual_seed(0)) * 2 - 1

    def run():
        with torch.inference_mode():
            env.step(actions)

    return run


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", default="d30121c")
    p.add_argument("--rounds", type=int, default=21)
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    args = p.parse_args()
    clock = time.perf_counter if args.clock == "wall" else time.thread_time
    torch.set_num_threads(1)
    old = load_old(args.rev)
    rows = {}
    for n in (1, 4, 16):
        t = paired_medians([single(old, n), single(new, n)], args.rounds, calls=300, warmup=True, clock=clock)
        rows[f"parallel_env.step N={n} (us)"] = [t[0] * 1e6, t[1] * 1e6]
    for b, n in ((4096, 4), (256, 16)):
        t = paired_medians([batched(old, b, n), batched(new, b, n)], args.rounds, warmup=True, clock=clock)
        rows[f"LocalSegmentsVecEnv.step {b}x{n} (ms)"] = [t[0] * 1e3, t[1] * 1e3]
    print(f"| step | {args.rev} | now | now / {args.rev} |\n|---|---|---|---|")
    for name, (a, b) in rows.items():
        print(f"| {name} | {a:.2f} | {b:.2f} | {b / a:.3f} |")
    print(json.dumps({k: [round(x, 3) for x in v] for k, v in rows.items()}))
