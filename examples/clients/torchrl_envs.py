"""TorchRL on the segmented-arm envs: ``PettingZooWrapper`` with agent groups, and ``GymEnv`` on the GoalEnv.

* ``torchrl.envs.PettingZooWrapper(sae.parallel_env(...), group_map={"coordinator": ["coordinator_0"],
  "segments": ["segment_0", ...]})``: a coordinator group (its ``Box(N, 3)`` sub-goal action, or ``Discrete(7)``
  with ``coordinator_action="discrete"``) and a segment group whose agents share one spec, stacked along an agent
  dimension (``("segments", "observation")`` is ``(N, 35)``, ``("segments", "action")`` is ``(N, 6)``), with the
  global state (``return_state=True``). ``check_env_specs`` passes and a rollout has the specs' shapes.
* ``torchrl.envs.GymEnv("SegmentedArmReach-v0", num_segments=..., reward_mode="sparse")``: the GoalEnv's dict
  observation becomes ``observation``/``achieved_goal``/``desired_goal`` entries; ``check_env_specs`` passes.

    python examples/clients/torchrl_envs.py [--segments 2 4] [--steps 50]
    make test-clients      # tests/clients/test_torchrl_envs.py runs main() small
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs import GymEnv, PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import segmented_arm_env as sae


def pettingzoo_env(num_segments: int = 2, coordinator_action: str = "continuous", max_cycles: int = 50,
                   seed: int = 0) -> PettingZooWrapper:
    par = sae.parallel_env(num_segments=num_segments, coordinator_action=coordinator_action, max_cycles=max_cycles)
    group_map = {"coordinator": [sae.COORDINATOR], "segments": [f"segment_{i}" for i in range(num_segments)]}
    return PettingZooWrapper(par, group_map=group_map, return_state=True, categorical_actions=True, seed=seed)


def gym_env(num_segments: int = 1, max_cycles: int = 50) -> GymEnv:
    return GymEnv("SegmentedArmReach-v0", num_segments=num_segments, reward_mode="sparse", max_cycles=max_cycles)


def main(segments=(2,), steps: int = 20, coordinator_actions=("continuous", "discrete")) -> dict:
    """check_env_specs and a short random rollout on each env; returns the rollouts' shapes and returns."""
    out = {}
    for n in segments:
        for mode in coordinator_actions:
            env = pettingzoo_env(n, mode)
            check_env_specs(env, seed=0)
            td = env.rollout(steps, break_when_any_done=True)
            seg_r = td["next", "segments", "reward"]
            out[("pettingzoo", n, mode)] = {
                "segments_obs": tuple(td["segments", "observation"].shape),
                "segments_action": tuple(td["segments", "action"].shape),
                "coordinator_action": tuple(td["coordinator", "action"].shape),
                "state": tuple(td["state"].shape),
                "segments_return": float(seg_r.sum()),
            }
            print(f"PettingZooWrapper N={n} {mode}: check_env_specs passed, {out[('pettingzoo', n, mode)]}")
            env.close()
        g = gym_env(n)
        check_env_specs(g, seed=0)
        td = g.rollout(steps)
        out[("gym", n)] = {"observation": tuple(td["observation"].shape), "action": tuple(td["action"].shape),
                           "desired_goal": tuple(td["desired_goal"].shape),
                           "return": float(td["next", "reward"].sum())}
        print(f"GymEnv N={n}: check_env_specs passed, {out[('gym', n)]}")
        g.close()
    assert all(torch.isfinite(torch.tensor(v["segments_return" if k[0] == "pettingzoo" else "return"]))
               for k, v in out.items())
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, nargs="+", default=[2, 4])
    p.add_argument("--steps", type=int, default=50)
    a = p.parse_args()
    main(a.segments, a.steps)
