"""Speed of the envs: the env step against the bare library call, and the batched engine against its FK alone.

Both are timed in the same run, in alternating rounds (a drift in machine speed affects both alike). Used by
``benchmarks/env_step.py``, ``benchmarks/vec_step.py`` and ``segarm bench``.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable

import mujoco
import numpy as np
import pinocchio as pin
import torch

import segmented_arm_env as sae
from segmented_arm_env.robot.models import build_mujoco
from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv


def paired_medians(fns: list[Callable[[], object]], rounds: int, calls: int = 1, warmup: bool = False,
                   sync: Callable[[], object] = lambda: None,
                   clock: Callable[[], float] = time.perf_counter) -> list[float]:
    """Median over ``rounds`` of the mean time (s) of ``calls`` calls of each callable, timed in alternating rounds
    (``warmup``: after one untimed call each; ``sync`` after each timed batch, e.g. ``torch.cuda.synchronize``;
    ``clock``: wall-clock by default, ``time.thread_time`` for this thread's CPU time, which leaves out the time
    other processes hold the core)."""
    times: list[list[float]] = [[] for _ in fns]
    if warmup:
        for fn in fns:
            fn()
        sync()
    for _ in range(rounds):
        for fn, out in zip(fns, times, strict=True):
            t0 = clock()
            for _ in range(calls):
                fn()
            sync()
            out.append((clock() - t0) / calls)
    return [float(np.median(t)) for t in times]


def bench_env_step(num_segments: int, backend: str, steps: int = 300, rounds: int = 15, seed: int = 0) -> dict:
    """Per-step median of ``parallel_env.step`` vs the bare library call (Pinocchio FK or ``mj_step``)."""
    env = sae.parallel_env(num_segments=num_segments, backend=backend, max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    coordinator = sae.COORDINATOR
    actions = {a: rng.uniform(-0.2, 0.2, env.action_space(a).shape).astype(np.float32) for a in env.agents}
    actions[coordinator] = env.tip_positions.astype(np.float32)
    # two action dicts of opposite signs, alternated, so the arm oscillates instead of resting at a joint limit
    flipped = {a: -v if a != coordinator else v for a, v in actions.items()}
    turns = itertools.cycle((actions, flipped))

    def env_step():
        env.step(next(turns))

    if backend == "kinematic":
        kin = sae.ArmKinematics(env.cfg.arm)  # the env's model (its own data: the env's FK reads Pinocchio's)
        q = rng.uniform(-0.5, 0.5, 6 * num_segments)

        def bare():
            pin.forwardKinematics(kin.model, kin.data, q)
            pin.updateFramePlacements(kin.model, kin.data)

        name = "pinocchio forwardKinematics + updateFramePlacements"
    else:  # the same physical state as the env's, and the same two alternating commands
        m, ours_data = build_mujoco(env.cfg.arm), env._arm.engine.backend.data
        d = mujoco.MjData(m)
        env_step()
        commands = [ours_data.ctrl.copy()]
        env_step()
        commands.append(ours_data.ctrl.copy())
        d.qpos[:], d.qvel[:] = ours_data.qpos, ours_data.qvel
        controls, frame_skip = itertools.cycle(commands), env.cfg.frame_skip

        def bare():
            d.ctrl[:] = next(controls)
            mujoco.mj_step(m, d, frame_skip)

        name = f"mujoco.mj_step(m, d, {frame_skip})"
    ours, raw = (t * 1e6 for t in paired_medians([env_step, bare], rounds, calls=steps))
    return {"backend": backend, "num_segments": num_segments, "env_step_us": round(ours, 2),
            "bare_us": round(raw, 3), "bare_call": name, "ratio": round(ours / raw, 2)}


def run_env_step(kinematic=(1, 4, 16, 64), mujoco_sizes=(1, 4, 8), steps: int = 300, rounds: int = 15) -> list[dict]:
    rows = [bench_env_step(n, "kinematic", steps, rounds) for n in kinematic]
    rows += [bench_env_step(n, "mujoco", max(steps // 5, 20), rounds) for n in mujoco_sizes]
    return rows


def bench_vec_step(num_arms: int, num_segments: int, device: str = "cpu", rounds: int = 9) -> dict:
    """``LocalSegmentsVecEnv.step`` vs the batched FK it runs, and vs writing one critic observation."""
    env = LocalSegmentsVecEnv(num_arms, num_segments=num_segments, device=device, seed=0)
    sync = torch.cuda.synchronize if env.device.type == "cuda" else (lambda: None)
    gen = torch.Generator(device=env.device).manual_seed(0)
    actions = torch.rand(env.num_envs, 6, generator=gen, device=env.device) * 2 - 1
    q = env.engine.q.reshape(num_arms, -1).clone()
    # the floor set by memory alone: writing one critic observation (every row carries its arm's whole state)
    critic = torch.empty_like(env.get_observations()["critic"])
    with torch.inference_mode():
        fk_call = env._arm.fk.frames_and_local  # the FK the step runs
        step, fk, write = paired_medians([lambda: env.step(actions), lambda: fk_call(q), lambda: critic.fill_(0.0)],
                                         rounds, warmup=True, sync=sync)
    rows = num_arms * num_segments
    return {"device": str(env.device), "num_arms": num_arms, "num_segments": num_segments,
            "step_ms": round(step * 1e3, 3), "fk_ms": round(fk * 1e3, 3), "critic_write_ms": round(write * 1e3, 3),
            "segment_steps_per_s": round(rows / step), "fk_segments_per_s": round(rows / fk),
            "ns_per_segment": round(step / rows * 1e9, 1), "ratio_to_fk": round(step / fk, 2)}


def run_vec_step(device: str = "cpu", arms=(256, 4096, 16384), segments=(4, 16, 64),
                 max_rows: int = 2**20) -> list[dict]:
    return [bench_vec_step(b, n, device, rounds=9 if b * n <= 2**16 else 3)
            for b in arms for n in segments if b * n <= max_rows]


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A markdown table from a header and rows of already formatted cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def env_step_markdown(rows: list[dict]) -> str:
    return markdown_table(["backend", "N", "env step (us)", "bare call (us)", "ratio", "bare call"],
                          [[r["backend"], r["num_segments"], f"{r['env_step_us']:.1f}", f"{r['bare_us']:.2f}",
                            f"{r['ratio']:.2f}x", f"`{r['bare_call']}`"] for r in rows])


def vec_step_markdown(rows: list[dict]) -> str:
    return markdown_table(["device", "arms B", "N", "step (ms)", "FK alone (ms)", "critic write alone (ms)",
                           "segment-steps/s", "ns per segment", "ratio to FK"],
                          [[r["device"], r["num_arms"], r["num_segments"], f"{r['step_ms']:.2f}", f"{r['fk_ms']:.2f}",
                            f"{r['critic_write_ms']:.2f}", f"{r['segment_steps_per_s'] / 1e6:.2f}M",
                            f"{r['ns_per_segment']:.0f}", f"{r['ratio_to_fk']:.2f}x"] for r in rows])
