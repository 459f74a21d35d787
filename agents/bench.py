"""Speed of the env step against the bare library call, measured in the same run (``segarm bench``)."""

from __future__ import annotations

import itertools
import time

import mujoco
import numpy as np
import pinocchio as pin

import segmented_arm_env as sae
from segmented_arm_env.models import build_mujoco


def _paired_medians_us(ours, bare, steps: int, rounds: int) -> tuple[float, float]:
    """Medians over ``rounds`` of the mean time per call over ``steps`` calls (microseconds), of two callables timed
    in alternating rounds, so that a drift in machine speed affects both alike."""
    per: tuple[list, list] = ([], [])
    for _ in range(rounds):
        for fn, out in ((ours, per[0]), (bare, per[1])):
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            out.append((time.perf_counter() - t0) / steps)
    return float(np.median(per[0]) * 1e6), float(np.median(per[1]) * 1e6)


def bench_env_step(num_segments: int, backend: str, steps: int = 300, rounds: int = 15, seed: int = 0) -> dict:
    """Per-step median of ``parallel_env.step`` vs the bare library call (Pinocchio FK or ``mj_step``)."""
    env = sae.parallel_env(num_segments=num_segments, backend=backend, max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = {a: rng.uniform(-0.2, 0.2, env.action_space(a).shape).astype(np.float32) for a in env.agents}
    actions[sae.COORDINATOR] = env.tip_positions.astype(np.float32)
    # two action dicts of opposite signs, alternated, so the arm oscillates instead of resting at a joint limit
    flipped = {a: -v if a != sae.COORDINATOR else v for a, v in actions.items()}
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
    ours, raw = _paired_medians_us(env_step, bare, steps, rounds)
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
