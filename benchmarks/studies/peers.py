"""Our ``parallel_env`` step against the nearest peer, Gymnasium-Robotics' MaMuJoCo ``ManySegmentSwimmer``, in one
run (alternating rounds; actions drawn beforehand; steps per second).

    pip install gymnasium-robotics   # in a venv beside this package (it is not a dependency)
    python benchmarks/studies/peers.py [--rounds 15] [--steps 300]

Ours: the default config (kinematic backend) and MuJoCo, N = 4 and 8; theirs: ManySegmentSwimmer ``4x1`` and
``8x1`` (one joint per agent, MuJoCo physics). An episode that ends is reset outside the timed steps' count.
"""

import argparse
import itertools

import numpy as np

import segmented_arm_env as sae
from segmented_arm_env.bench import paired_medians


def stepper(env, actions: list[dict]):
    turns = itertools.cycle(actions)

    def step():
        _, _, term, trunc, _ = env.step(next(turns))
        if any(term.values()) or any(trunc.values()) or not env.agents:
            env.reset()

    return step


def ours(n: int, backend: str):
    env = sae.parallel_env(num_segments=n, backend=backend, max_cycles=10**9, terminate_on_success=False)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{**{a: rng.uniform(-0.2, 0.2, 6).astype(np.float32) for a in env.segment_agents},
             sae.COORDINATOR: env.tip_positions.astype(np.float32)} for _ in range(16)]
    return stepper(env, acts)


def theirs(n: int):
    from gymnasium_robotics import mamujoco_v1

    env = mamujoco_v1.parallel_env("ManySegmentSwimmer", f"{n}x1")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}
            for _ in range(16)]
    return stepper(env, acts)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--steps", type=int, default=300)
    args = p.parse_args()
    cases = {f"segmented_arm_env N={n} ({b})": ours(n, b) for n in (4, 8) for b in ("kinematic", "mujoco")}
    cases.update({f"MaMuJoCo ManySegmentSwimmer {n}x1": theirs(n) for n in (4, 8)})
    times = paired_medians(list(cases.values()), args.rounds, calls=args.steps, warmup=True)
    print("| env | steps/s | us per step |\n|---|---|---|")
    for name, t in zip(cases, times, strict=True):
        print(f"| {name} | {1 / t:,.0f} | {t * 1e6:.1f} |")
