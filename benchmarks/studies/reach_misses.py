"""How a hierarchy misses reach goals: the closest its end effector came in each missed episode, and where it ended.

    python benchmarks/studies/reach_misses.py [CKPT] [--backend mujoco] [--num-segments 16] [--episodes 60]
        [--max-cycles 200] [--seed 1000]

PettingZoo env, one episode per seed from ``--seed`` on, the hierarchical controller acting for every agent
(``default``: the shipped one). Prints the success rate and, for the missed episodes, the median closest and final
distances to the goal and the share that came within 0.1 m at some step (near misses, as opposed to goals never
approached).
"""

import argparse

import numpy as np
import torch

import agents
import segmented_arm_env as sae

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", nargs="?", default="default")
    p.add_argument("--backend", default="mujoco", choices=["kinematic", "mujoco"])
    p.add_argument("--num-segments", type=int, default=16)
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--max-cycles", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    args = p.parse_args()
    torch.set_num_threads(1)
    controller = agents.load(args.checkpoint, kind="hierarchical", num_segments=args.num_segments)
    env = sae.parallel_env(num_segments=args.num_segments, backend=args.backend, max_cycles=args.max_cycles)
    rows = []
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        controller.reset()
        closest, success = np.inf, False
        while env.agents:
            obs, _, _, _, infos = env.step(controller.act(obs))
            info = infos["coordinator_0"]
            closest, success = min(closest, info["distance_to_goal"]), success or bool(info["is_success"])
        rows.append((success, closest, info["distance_to_goal"]))
    ok, closest, final = (np.array(c) for c in zip(*rows, strict=True))
    missed = ~ok.astype(bool)
    print(f"{args.backend}, N = {args.num_segments}, {args.max_cycles} steps, {args.episodes} episodes: "
          f"success {ok.mean():.1%}")
    if missed.any():
        print(f"  missed: closest median {np.median(closest[missed]):.3f} m, final median "
              f"{np.median(final[missed]):.3f} m, came within 0.1 m: {(closest[missed] < 0.1).mean():.0%}")
