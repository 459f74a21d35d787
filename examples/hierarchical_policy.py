"""The shipped hierarchy (DQN coordinator + shared local policy) playing every agent of a PettingZoo env.

    python examples/hierarchical_policy.py
"""

import agents
import segmented_arm_env as sae

for n in (4, 8, 16):
    env = sae.parallel_env(num_segments=n)
    controller = agents.load("default", kind="hierarchical", num_segments=n)
    reached = 0
    for seed in range(20):
        obs, infos = env.reset(seed=seed)
        controller.reset()
        while env.agents:
            obs, rewards, terminations, truncations, infos = env.step(controller.act(obs))
        reached += infos["segment_0"]["is_success"]
    print(f"{n} segments: {reached}/20 goals reached")
