"""The pixels observation's cost: the Gymnasium env's step with ``observation_mode="pixels"`` vs the state step,
and vs three bare ``mujoco.Renderer.render`` calls of the same size, same process, alternating rounds.

    python benchmarks/run.py pixel_step [--segments 1] [--size 128] [--depth] [--rounds 9] [--steps 20] [--json]

Kinematic backend, ``SegmentedArmReachEnv``; actions drawn beforehand, episodes never end (``max_cycles`` 10^9,
``terminate_on_success=False``). Frames/s counts camera images (three per step). The renderer is MuJoCo's offscreen
one on ``MUJOCO_GL`` (EGL here; on a machine without a GPU it rasterises on the CPU).
"""

import argparse
import json
import os

import mujoco
import numpy as np

import segmented_arm_env as sae
from segmented_arm_env.bench import paired_medians
from segmented_arm_env.views.pixels import CameraRig


def measure(n: int, size: int, depth: bool, rounds: int, steps: int) -> dict:
    common = {"num_segments": n, "max_cycles": 10**9, "terminate_on_success": False}
    state = sae.SegmentedArmReachEnv(**common)
    pixels = sae.SegmentedArmReachEnv(**common, observation_mode="pixels", pixel_size=size, pixel_depth=depth)
    for env in (state, pixels):
        env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (2, 6 * n)).astype(np.float32)
    rig = CameraRig(state.cfg.arm, size)
    renderer = mujoco.Renderer(rig.model, size, size)
    data = mujoco.MjData(rig.model)
    mujoco.mj_kinematics(rig.model, data)

    def bare() -> None:  # (three cameras' scene update and render, nothing else)
        for cam in rig.cameras:
            renderer.update_scene(data, camera=cam)
            renderer.render()

    turn = [0]

    def step(env) -> None:
        turn[0] ^= 1
        env.step(actions[turn[0]])

    t_state, t_pixels, t_bare = paired_medians([lambda: step(state), lambda: step(pixels), bare], rounds,
                                               calls=steps, warmup=True)
    return {"num_segments": n, "size": size, "depth": depth, "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
            "state_step_ms": 1e3 * t_state, "pixels_step_ms": 1e3 * t_pixels, "bare_render_x3_ms": 1e3 * t_bare,
            "pixels_vs_state": t_pixels / t_state, "pixels_vs_bare_render": t_pixels / t_bare,
            "frames_per_s": 3 / t_pixels}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, nargs="+", default=[1])
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--depth", action="store_true")
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    rows = [measure(n, args.size, args.depth, args.rounds, args.steps) for n in args.segments]
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print("| N | size | state step (ms) | pixels step (ms) | 3 bare renders (ms) | pixels / state | pixels / bare "
              "| camera frames/s |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['num_segments']} | {r['size']}{' + depth' if r['depth'] else ''} | {r['state_step_ms']:.3f} | "
                  f"{r['pixels_step_ms']:.2f} | {r['bare_render_x3_ms']:.2f} | {r['pixels_vs_state']:.0f}x | "
                  f"{r['pixels_vs_bare_render']:.2f}x | {r['frames_per_s']:.0f} |")
