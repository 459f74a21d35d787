"""The shipped hierarchy, trained on the kinematic backend, on MuJoCo physics (gravity, position actuators), and a
GIF of one episode.

    MUJOCO_GL=egl python examples/mujoco_backend.py
"""

import agents
import segmented_arm_env as sae
from agents.evaluation import run_episode, write_video

for n in (4, 8):
    env = sae.parallel_env(num_segments=n, backend="mujoco", render_mode="rgb_array", render_width=320,
                           render_height=320)
    controller = agents.load("default", kind="hierarchical", num_segments=n)
    results = [run_episode(env, controller, seed) for seed in range(10)]
    print(f"{n} segments on MuJoCo: {sum(r.success for r in results)}/10 goals reached, "
          f"{sum(r.steps for r in results) / 10:.0f} steps on average")
    frames: list = []
    run_episode(env, controller, 0, frames)
    print("wrote", write_video(frames, f"mujoco_{n}_segments.gif"))
    env.close()
