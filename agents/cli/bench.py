"""``segarm bench``: the env benchmarks (``segmented_arm_env.bench``) and the PPO training throughput."""

from __future__ import annotations

import contextlib
import io
import json

import torch

from segmented_arm_env.bench import env_step_markdown, run_env_step, run_vec_step, vec_step_markdown

from ..algorithms.ppo import TRAIN_CFG
from ..train.local import train


def bench_training(iterations: int = 10, num_envs: int = 256, num_segments: int = 4, seed: int = 0) -> dict:
    """Segment-samples/s of PPO in ``segarm train local``'s configuration (rsl-rl collection + update, no logs)."""
    with contextlib.redirect_stdout(io.StringIO()):  # (rsl-rl prints its models)
        out = train(num_envs, num_segments, iterations, seed, log_dir=None, progress=False)
    return {"num_arms": num_envs, "num_segments": num_segments, "iterations": iterations,
            "rows": num_envs * num_segments, "steps_per_iteration": TRAIN_CFG["num_steps_per_env"],
            "wall_time_s": round(out["wall_time_s"], 2),
            "segment_samples_per_s": round(out["segment_samples_per_s"])}


def run(args) -> int:
    torch.set_num_threads(1)
    env_rows = run_env_step(steps=60, rounds=3) if args.quick else run_env_step()
    vec_rows = run_vec_step(arms=(256,), segments=(4,)) if args.quick else run_vec_step()
    training = bench_training(iterations=1 if args.quick else 10)
    if args.json:
        print(json.dumps({"env_step": env_rows, "vec_step": vec_rows, "training": training}))
    else:
        print(env_step_markdown(env_rows), vec_step_markdown(vec_rows), sep="\n\n")
        print(f"\nPPO training (segarm train local, {training['rows']} rows, {training['iterations']} iterations): "
              f"{training['segment_samples_per_s'] / 1e3:.1f}k segment-samples/s")
    return 0
