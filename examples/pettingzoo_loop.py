"""A plain PettingZoo loop on the 24-DOF arm: random segment actions, sub-goals = hold the current tips.

    python examples/pettingzoo_loop.py
"""

import numpy as np

import segmented_arm_env as sae

env = sae.parallel_env(num_segments=4, max_cycles=100)
obs, infos = env.reset(seed=0)
total = {a: 0.0 for a in env.possible_agents}
while env.agents:
    actions = {a: env.action_space(a).sample() for a in env.agents}
    actions["coordinator_0"] = env.tip_positions.astype(np.float32)
    obs, rewards, terminations, truncations, infos = env.step(actions)
    for a, r in rewards.items():
        total[a] += r
print("returns:", {a: round(r, 2) for a, r in total.items()})
print("final distance to goal:", round(infos["segment_0"]["distance_to_goal"], 3))
print("state vector:", env.state().shape)
