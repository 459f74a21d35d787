"""One shared segment policy trained with Stable-Baselines3 PPO through SuperSuit's vectorisation.

The segments-only env (``subgoal_source="random"``: no coordinator, every agent has the same 35-float observation
and ``Box(-1, 1, (6,))`` action) becomes a vector env with one row per segment
(``supersuit.pettingzoo_env_to_vec_env_v1``), ``concat_vec_envs_v1`` stacks a few copies of it and wraps it as an
SB3 ``VecEnv``; PPO then trains a single policy on every segment's experience (parameter sharing). No wrapper of
ours is involved.

Seeding: SuperSuit 3.11's ``ConcatVecEnv`` has no ``seed()``, which SB3 >= 2 calls when ``PPO(seed=...)`` is given
(``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'``, a SuperSuit/SB3 mismatch, not the env's), so
this example seeds torch/numpy with SB3's ``set_random_seed`` and the envs with SuperSuit's own
``reset(seed=...)`` instead, and builds PPO with ``seed=None``.

    python examples/clients/supersuit_sb3_ppo.py [--steps 20000] [--segments 4] [--subgoal-source ik]
    make test-clients      # tests/clients/test_sb3_supersuit.py runs main() at a few hundred steps
"""

from __future__ import annotations

import argparse

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

import segmented_arm_env as sae


def make_vec_env(num_segments: int = 2, copies: int = 2, max_cycles: int = 50, subgoal_source: str = "random"):
    """SB3 VecEnv of ``copies`` segments-only arms: ``copies * num_segments`` rows, one per segment.

    ``subgoal_source="ik"`` (the env's IK oracle hands out the sub-goals) is segments-only as well."""
    env = sae.parallel_env(num_segments=num_segments, subgoal_source=subgoal_source, max_cycles=max_cycles)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="stable_baselines3")


def main(steps: int = 256, num_segments: int = 2, copies: int = 2, seed: int = 0,
         subgoal_source: str = "random") -> dict:
    """Trains PPO for ``steps`` env steps (each counting every segment row); returns the model and its action."""
    set_random_seed(seed)
    venv = make_vec_env(num_segments, copies, subgoal_source=subgoal_source)
    venv.venv.reset(seed=seed)  # SuperSuit's ConcatVecEnv seeds its copies at reset
    n_steps = max(8, steps // venv.num_envs)
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(64, n_steps * venv.num_envs), n_epochs=2,
                verbose=0, device="cpu")
    model.learn(total_timesteps=steps)
    obs = venv.reset()
    batch_actions, _ = model.predict(obs, deterministic=True)  # every segment row at once
    one_action, _ = model.predict(obs[0], deterministic=True)  # one segment's observation (35,)
    loss = model.logger.name_to_value.get("train/loss")
    venv.close()
    out = {"model": model, "num_envs": venv.num_envs, "obs_shape": obs.shape, "batch_actions": batch_actions,
           "action": one_action, "timesteps": model.num_timesteps, "loss": loss}
    print(f"PPO on {venv.num_envs} segment rows: {model.num_timesteps} steps, last loss {loss}, "
          f"action shape {one_action.shape}")
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2048)
    p.add_argument("--segments", type=int, default=2)
    p.add_argument("--copies", type=int, default=2)
    p.add_argument("--subgoal-source", default="random", choices=["random", "ik"])
    a = p.parse_args()
    out = main(a.steps, a.segments, a.copies, subgoal_source=a.subgoal_source)
    assert np.all(np.abs(out["action"]) <= 1.0)
