"""How far the MuJoCo servos lag their commands, and what it costs the shipped hierarchy, per servo bandwidth.

    python benchmarks/studies/servo_lag.py [--segments 4 16] [--bandwidths 50 100 200] [--episodes 100] [--seed 1000]

The shipped learned hierarchy plays reach episodes on the MuJoCo backend with ``SegmentSpec(bandwidth=w)``. After
every env step: the largest |measured - commanded| joint angle of each segment. Printed per (N, w): reach success,
mean steps, and that lag's median and 95th percentile at the first and the last segment.
"""

import argparse
import dataclasses

import numpy as np
import torch

import agents
import segmented_arm_env as sae
from segmented_arm_env.bench import markdown_table


def lag_run(n: int, bandwidth: float, episodes: int, seed: int) -> dict:
    arm = sae.ArmSpec(num_segments=n, segment=dataclasses.replace(sae.SegmentSpec(), bandwidth=bandwidth))
    env = sae.parallel_env(num_segments=n, backend="mujoco", arm=arm)
    controller = agents.load("default", kind="hierarchical", num_segments=n)
    data = env.unwrapped._engine.backend.data
    lag, success, steps = [], [], 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        controller.reset()
        while env.agents:
            obs, _, _, _, infos = env.step(controller.act(obs))
            lag.append(np.abs(data.qpos - data.ctrl).reshape(n, 6).max(1))
            steps += 1
        success.append(infos["segment_0"]["is_success"])
    lag = np.array(lag)
    return {"num_segments": n, "bandwidth": bandwidth, "success_rate": float(np.mean(success)),
            "mean_steps": steps / episodes, "first": np.percentile(lag[:, 0], [50, 95]),
            "last": np.percentile(lag[:, -1], [50, 95])}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, nargs="+", default=[4, 16])
    p.add_argument("--bandwidths", type=float, nargs="+", default=[50.0, 100.0, 200.0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=1000)
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = []
    for n in args.segments:
        for w in args.bandwidths:
            r = lag_run(n, w, args.episodes, args.seed)
            rows.append([n, f"{w:g}", f"{100 * r['success_rate']:.1f}%", f"{r['mean_steps']:.1f}",
                         " / ".join(f"{x:.4f}" for x in r["first"]), " / ".join(f"{x:.4f}" for x in r["last"])])
            print(rows[-1], flush=True)
    print(markdown_table(["N", "bandwidth (rad/s)", "reach success", "mean steps", "lag, first segment: median / p95 "
                          "(rad)", "lag, last segment: median / p95 (rad)"], rows))


if __name__ == "__main__":
    main()
