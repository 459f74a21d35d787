"""Step cost with obstacles and joint failures against the free-space step, same process, alternating rounds.

    python benchmarks/run.py hazard_step [--segments 4] [--arms 4096] [--rounds 15] [--clock wall|thread] [--json]

Single env (``parallel_env``, kinematic): free space vs 4 random obstacles (``max_obstacles=4``), and vs 4 stuck
joints. Batched (``LocalSegmentsVecEnv`` and ``FlatArmVecEnv``, B arms, one CPU thread): the same. Actions are
drawn beforehand; medians over the rounds. ``--clock thread`` times this thread's CPU time instead of the wall
clock (steadier where other jobs share the machine).
"""

import argparse
import functools
import itertools
import json
import time

import numpy as np
import torch

import segmented_arm_env as sae
from segmented_arm_env.bench import paired_medians

CASES = {"free": {}, "4 obstacles": {"num_obstacles": 4}, "4 stuck joints": {"joint_failures": 4}}


def single(n: int, rounds: int, steps: int = 300) -> dict:
    fns = []
    for cfg in CASES.values():
        env = sae.parallel_env(num_segments=n, max_cycles=10**9, terminate_on_success=False, **cfg)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        acts = {a: rng.uniform(-0.2, 0.2, 6).astype(np.float32) for a in env.segment_agents}
        acts[sae.COORDINATOR] = env.tip_positions.astype(np.float32)
        flipped = {a: -v if a != sae.COORDINATOR else v for a, v in acts.items()}
        turns = itertools.cycle((acts, flipped))

        fns.append(lambda env=env, turns=turns: env.step(next(turns)))
    times = paired_medians(fns, rounds, calls=steps, warmup=True)
    return {name: t * 1e6 for name, t in zip(CASES, times, strict=True)}


def batched(cls, arms: int, n: int, rounds: int) -> dict:
    fns = []
    for cfg in CASES.values():
        env = cls(arms, num_segments=n, seed=0, **cfg)
        actions = torch.rand(env.num_envs, env.num_actions, generator=torch.Generator().manual_seed(0)) * 2 - 1

        def run(env=env, actions=actions):
            with torch.inference_mode():
                env.step(actions)

        fns.append(run)
    times = paired_medians(fns, rounds, warmup=True)
    return {name: t * 1e3 for name, t in zip(CASES, times, strict=True)}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, default=4)
    p.add_argument("--arms", type=int, default=4096)
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--clock", choices=("wall", "thread"), default="wall")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.clock == "thread":
        paired_medians = functools.partial(paired_medians, clock=time.thread_time)
    rows = {"parallel_env (us)": single(args.segments, args.rounds)}
    for cls in (sae.LocalSegmentsVecEnv, sae.FlatArmVecEnv):
        rows[f"{cls.__name__} B={args.arms} (ms)"] = batched(cls, args.arms, args.segments, max(3, args.rounds // 3))
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(f"| view, N={args.segments} | " + " | ".join(CASES) + " | obstacles / free | failures / free |")
        print("|---|" + "---|" * (len(CASES) + 2))
        for view, r in rows.items():
            print(f"| {view} | " + " | ".join(f"{v:.2f}" for v in r.values())
                  + f" | {r['4 obstacles'] / r['free']:.2f}x | {r['4 stuck joints'] / r['free']:.2f}x |")
