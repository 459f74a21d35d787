"""How often random obstacles can be placed, and how many sit on the path, on the batched engine.

    python benchmarks/studies/placement.py [--arms 4096] [--seed 2]

For N in {4, 8, 16}, 1 and 3 obstacles, both placements: the fraction of obstacle slots filled (a placement keeps
clear of the start pose, the base and the goal; none valid leaves the slot empty) and, for ``"path"``, the fraction
whose centre lies within the jitter (0.1 * sqrt 3) of the segment from the start end effector to the goal (the
rest fell back to a workspace draw: the goal lay along the start pose).
"""

import argparse

import torch

import segmented_arm_env as sae
from segmented_arm_env.views.vec_env import TorchArm

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", type=int, default=4096)
    p.add_argument("--seed", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(1)
    print("| N | obstacles | placement | placed | on the path |\n|---|---|---|---|---|")
    for n in (4, 8, 16):
        for m in (1, 3):
            for placement in ("path", "workspace"):
                cfg = sae.make_config(num_segments=n, num_obstacles=m, obstacle_placement=placement)
                arm = TorchArm(cfg, args.arms, dtype=torch.float64, seed=args.seed)
                e = arm.engine
                present = e.sphere_present[:, :m] > 0
                on_path = ""
                if placement == "path":
                    start = arm.fk.frames_and_local(e.q.reshape(args.arms, -1), joints=True)[2][:, -1][:, None]
                    goal, centre = e.goal[:, None], e.spheres[:, :m, :3]
                    t = (((centre - start) * (goal - start)).sum(-1) / ((goal - start) ** 2).sum(-1)).clamp(0, 1)
                    off = (start + t[..., None] * (goal - start) - centre).norm(dim=-1)
                    on_path = f"{100 * float((off[present] <= 0.1 * 3**0.5 + 1e-9).float().mean()):.1f}%"
                print(f"| {n} | {m} | {placement} | {100 * float(present.float().mean()):.2f}% | {on_path} |")
