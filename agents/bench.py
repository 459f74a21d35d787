"""Speed of the env step against the bare library call, measured in the same run (``segarm bench``)."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pinocchio as pin

import segmented_arm_env as sae
from segmented_arm_env.models import build_mujoco


def _median_us(fn, steps: int, rounds: int) -> float:
    """Median over ``rounds`` of the mean time per call over ``steps`` calls, in microseconds."""
    per = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        per.append((time.perf_counter() - t0) / steps)
    return float(np.median(per) * 1e6)


def bench_env_step(num_segments: int, backend: str, steps: int = 300, rounds: int = 15, seed: int = 0) -> dict:
    """Per-step median of ``parallel_env.step`` vs the bare library call (Pinocchio FK or ``mj_step``)."""
    env = sae.parallel_env(num_segments=num_segments, backend=backend, max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = {a: rng.uniform(-0.2, 0.2, env.action_space(a).shape).astype(np.float32) for a in env.agents}
    actions[sae.COORDINATOR] = env.tip_positions.astype(np.float32)
    def env_step():
        for a in env.segment_agents:  # flip the sign so the arm oscillates instead of resting at a joint limit
            actions[a] *= -1.0
        env.step(actions)

    ours = _median_us(env_step, steps, rounds)
    if backend == "kinematic":
        kin = env._arm.fk.arm
        q = rng.uniform(-0.5, 0.5, 6 * num_segments)

        def bare():
            pin.forwardKinematics(kin.model, kin.data, q)
            pin.updateFramePlacements(kin.model, kin.data)

        name = "pinocchio forwardKinematics + updateFramePlacements"
    else:
        m = build_mujoco(env.cfg.arm)
        d = mujoco.MjData(m)  # the same physical state as the env's (same pose, commands and contacts)
        ours_data = env._arm.engine.backend.data
        d.qpos[:], d.qvel[:], d.ctrl[:] = ours_data.qpos, ours_data.qvel, ours_data.ctrl
        frame_skip = env.cfg.frame_skip

        def bare():
            mujoco.mj_step(m, d, frame_skip)

        name = f"mujoco.mj_step(m, d, {frame_skip})"
    raw = _median_us(bare, steps, rounds)
    return {"backend": backend, "num_segments": num_segments, "env_step_us": round(ours, 2),
            "bare_us": round(raw, 3), "bare_call": name, "ratio": round(ours / raw, 2)}


def run_all(kinematic=(1, 4, 16, 64), mujoco_sizes=(1, 4, 8), steps: int = 300, rounds: int = 15) -> list[dict]:
    rows = [bench_env_step(n, "kinematic", steps, rounds) for n in kinematic]
    rows += [bench_env_step(n, "mujoco", max(steps // 5, 20), rounds) for n in mujoco_sizes]
    return rows


def markdown(rows: list[dict]) -> str:
    from .rollout import markdown_table

    return markdown_table(["backend", "N", "env step (us)", "bare call (us)", "ratio", "bare call"],
                          [[r["backend"], r["num_segments"], f"{r['env_step_us']:.1f}", f"{r['bare_us']:.2f}",
                            f"{r['ratio']:.2f}x", f"`{r['bare_call']}`"] for r in rows])
