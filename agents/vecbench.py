"""Throughput of the batched engine: ``LocalSegmentsVecEnv.step`` vs the batched FK alone, same run."""

from __future__ import annotations

import contextlib
import io
import time

import numpy as np
import torch

from segmented_arm_env.vec_env import LocalSegmentsVecEnv


def _paired_medians_s(fns, rounds: int, sync) -> list[float]:
    """Median time of each callable over ``rounds``, timed in alternating rounds (a drift in machine speed affects
    all alike), after one warm-up call each."""
    times: list[list[float]] = [[] for _ in fns]
    for fn in fns:
        fn()
    sync()
    for _ in range(rounds):
        for fn, out in zip(fns, times, strict=True):
            t0 = time.perf_counter()
            fn()
            sync()
            out.append(time.perf_counter() - t0)
    return [float(np.median(t)) for t in times]


def bench_vec_step(num_arms: int, num_segments: int, device: str = "cpu", rounds: int = 9) -> dict:
    env = LocalSegmentsVecEnv(num_arms, num_segments=num_segments, device=device, seed=0)
    sync = torch.cuda.synchronize if env.device.type == "cuda" else (lambda: None)
    gen = torch.Generator(device=env.device).manual_seed(0)
    actions = torch.rand(env.num_envs, 6, generator=gen, device=env.device) * 2 - 1
    q = env.engine.q.reshape(num_arms, -1).clone()
    # the floor set by memory alone: writing one critic observation (every row carries its arm's whole state)
    critic = torch.empty_like(env.get_observations()["critic"])
    with torch.inference_mode():
        fk_call = env._arm.fk.frames_and_local  # the FK the step runs
        step, fk, write = _paired_medians_s([lambda: env.step(actions), lambda: fk_call(q),
                                             lambda: critic.fill_(0.0)], rounds, sync)
    rows = num_arms * num_segments
    return {"device": str(env.device), "num_arms": num_arms, "num_segments": num_segments,
            "step_ms": round(step * 1e3, 3), "fk_ms": round(fk * 1e3, 3), "critic_write_ms": round(write * 1e3, 3),
            "segment_steps_per_s": round(rows / step), "fk_segments_per_s": round(rows / fk),
            "ns_per_segment": round(step / rows * 1e9, 1), "ratio_to_fk": round(step / fk, 2)}


def run_all(device: str = "cpu", arms=(256, 4096, 16384), segments=(4, 16, 64), max_rows: int = 2**20) -> list[dict]:
    return [bench_vec_step(b, n, device, rounds=9 if b * n <= 2**16 else 3)
            for b in arms for n in segments if b * n <= max_rows]


def bench_training(iterations: int = 10, num_envs: int = 256, num_segments: int = 4, seed: int = 0) -> dict:
    """Segment-samples/s of PPO in ``segarm train local``'s configuration (rsl-rl collection + update, no logs)."""
    from .local import TRAIN_CFG, train

    with contextlib.redirect_stdout(io.StringIO()):  # (rsl-rl prints its models)
        out = train(num_envs, num_segments, iterations, seed, log_dir=None, progress=False)
    return {"num_arms": num_envs, "num_segments": num_segments, "iterations": iterations,
            "rows": num_envs * num_segments, "steps_per_iteration": TRAIN_CFG["num_steps_per_env"],
            "wall_time_s": round(out["wall_time_s"], 2),
            "segment_samples_per_s": round(out["segment_samples_per_s"])}


def markdown(rows: list[dict]) -> str:
    from .rollout import markdown_table

    return markdown_table(["device", "arms B", "N", "step (ms)", "FK alone (ms)", "critic write alone (ms)",
                           "segment-steps/s", "ns per segment", "ratio to FK"],
                          [[r["device"], r["num_arms"], r["num_segments"], f"{r['step_ms']:.2f}", f"{r['fk_ms']:.2f}",
                            f"{r['critic_write_ms']:.2f}", f"{r['segment_steps_per_s'] / 1e6:.2f}M",
                            f"{r['ns_per_segment']:.0f}", f"{r['ratio_to_fk']:.2f}x"] for r in rows])
