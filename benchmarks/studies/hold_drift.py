"""How still the shipped local policy holds: every sub-goal held where its tip starts, for 100 steps.

    python benchmarks/studies/hold_drift.py [--segments 4 9] [--episodes 10]

The coordinator holds the initial tips, as world-frame points (``subgoal_frame="world"``) or each in its segment's
base frame (``"base"``). Reported: the largest action of the first step (at zero error), the worst tip-to-sub-goal
distance over the episode (median and max over episodes) and the worst at the end.
"""

import argparse

import numpy as np

import agents
import segmented_arm_env as sae
from segmented_arm_env.views.multiagent import COORDINATOR


def drift(n: int, frame: str, episodes: int, steps: int = 100) -> dict:
    env = sae.parallel_env(num_segments=n, max_cycles=steps, terminate_on_success=False, subgoal_frame=frame)
    controller = agents.load("default", kind="local", num_segments=n)
    first, worst, final = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        controller.reset()
        hold = (env.tip_positions if frame == "world" else env._engine.tip_local[0]).astype(np.float32)
        distances = []
        for t in range(steps):
            actions = controller.act(obs)
            if t == 0:
                first.append(max(float(np.abs(a).max()) for a in actions.values()))
            obs, _, _, _, infos = env.step({**actions, COORDINATOR: hold})
            distances.append(max(infos[a]["subgoal_distance"] for a in env.segment_agents))
        worst.append(max(distances))
        final.append(distances[-1])
    return {"num_segments": n, "subgoal_frame": frame, "first_action_max": float(np.median(first)),
            "worst_median": float(np.median(worst)), "worst_max": float(max(worst)), "final_max": float(max(final))}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, nargs="+", default=[4, 9])
    p.add_argument("--episodes", type=int, default=10)
    args = p.parse_args()
    print("| N | sub-goals held in | first action, max | worst drift (median / max) | at the end, max |")
    print("|---|---|---|---|---|")
    for n in args.segments:
        for frame in ("base", "world"):
            r = drift(n, frame, args.episodes)
            print(f"| {n} | {frame} | {r['first_action_max']:.3f} | {r['worst_median']:.3f} / {r['worst_max']:.3f} m "
                  f"| {r['final_max']:.3f} m |")
