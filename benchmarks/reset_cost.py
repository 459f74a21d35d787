"""Step time of the rsl-rl views when some arms finish every step (their episodes end and restart).

    python benchmarks/run.py reset_cost [--arms 4096] [--segments 4] [--fractions 0 0.02 0.1] [--rounds 100]

A fraction of the arms is put one step before ``max_cycles`` before every step, so that the step resets them
(as a policy that succeeds often does with ``terminate_on_success``). One CPU thread, medians over the rounds.
"""

import argparse
import time

import numpy as np
import torch

from segmented_arm_env import FlatArmVecEnv, LocalSegmentsVecEnv


def step_ms(cls, arms: int, segments: int, fraction: float, rounds: int) -> float:
    env = cls(arms, num_segments=segments, seed=0)
    e, gen = env.engine, torch.Generator().manual_seed(0)
    actions = torch.rand(env.num_envs, env.num_actions, generator=gen) * 2 - 1
    k, times = round(fraction * arms), []
    with torch.inference_mode():
        for i in range(rounds + 5):
            e.steps[torch.randperm(arms, generator=gen)[:k]] = e.cfg.max_cycles - 1
            t0 = time.perf_counter()
            env.step(actions if i & 1 else -actions)
            times.append(time.perf_counter() - t0)
    return float(np.median(times[5:])) * 1e3


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", type=int, default=4096)
    p.add_argument("--segments", type=int, default=4)
    p.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.02, 0.1])
    p.add_argument("--rounds", type=int, default=100)
    args = p.parse_args()
    torch.set_num_threads(1)
    print("| view | arms B | N | arms reset per step | step (ms) |\n|---|---|---|---|---|")
    for cls in (FlatArmVecEnv, LocalSegmentsVecEnv):
        for f in args.fractions:
            ms = step_ms(cls, args.arms, args.segments, f, args.rounds)
            print(f"| {cls.__name__} | {args.arms} | {args.segments} | {f:.0%} | {ms:.2f} |")
