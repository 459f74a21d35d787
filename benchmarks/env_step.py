"""Per-step median of the parallel env vs the bare library call in the same run.

    python benchmarks/run.py env_step [--json] [--quick]

Kinematic backend: N in {1, 4, 16, 64}, against Pinocchio ``forwardKinematics + updateFramePlacements``.
MuJoCo backend: N in {1, 4, 8}, against ``mujoco.mj_step(m, d, frame_skip)``. Record results in RESULTS.md.
"""

import argparse
import json

import torch

from segmented_arm_env.bench import env_step_markdown, run_env_step

if __name__ == "__main__":
    torch.set_num_threads(1)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true", help="fewer rounds (a smoke run)")
    args = p.parse_args()
    rows = run_env_step(steps=60, rounds=3) if args.quick else run_env_step()
    print(json.dumps(rows, indent=1) if args.json else env_step_markdown(rows))
