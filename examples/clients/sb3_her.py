"""Stable-Baselines3 TD3 and SAC with hindsight experience replay on the Gymnasium GoalEnv.

``gymnasium.make("SegmentedArmReach-v0", num_segments=1, reward_mode="sparse")`` is a GoalEnv (dict observation:
``observation``, ``achieved_goal``, ``desired_goal``) whose step reward equals
``compute_reward(achieved_goal, desired_goal, info)``, so SB3's ``check_env`` passes and ``HerReplayBuffer`` can
relabel goals with no wrapper.

Adaptive exploration (:class:`AdaptiveExplorationCallback`): the exploration noise scale is
``epsilon = 1 / max(1, Q)``, where ``Q`` is the critic's mean estimate ``Q(s, pi(s))`` over a batch of replay
states (the mean over the twin critics too). It is recomputed at the start of every rollout and written into
one :class:`ScaledGaussianNoise` object that the algorithm holds as its ``action_noise`` (SB3 passes that object
to each rollout, so the callback changes its ``scale`` in place rather than replacing it). While the critic
expects returns of at most 1 (always, early on; with the sparse 0/1-style rewards until success is common) the
noise is full scale (``sigma`` per action dimension); as the value estimate grows past 1, the noise shrinks as
``1/Q``: explore while the agent expects little, exploit once it is confident. Before ``learning_starts`` (no
critic worth asking) epsilon stays at 1. It works for TD3 (its exploration is this noise) and for SAC (SB3 adds
``action_noise`` to SAC's sampled actions as well, on top of its entropy-driven exploration).

    python examples/clients/sb3_her.py [--steps 5000] [--segments 2]
    make test-clients      # tests/clients/test_sb3_her.py runs check_env and main() at ~100 steps per algorithm
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC, TD3, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.noise import ActionNoise

import segmented_arm_env  # noqa: F401  (registers SegmentedArmReach-v0)


class ScaledGaussianNoise(ActionNoise):
    """Gaussian action noise ``N(0, (scale * sigma)^2)``; ``scale`` is set by :class:`AdaptiveExplorationCallback`."""

    def __init__(self, action_dim: int, sigma: float = 0.2, seed: int | None = None):
        super().__init__()
        self.sigma = float(sigma)
        self.scale = 1.0
        self.action_dim = action_dim
        self._rng = np.random.default_rng(seed)

    def __call__(self) -> np.ndarray:
        return (self.scale * self.sigma * self._rng.standard_normal(self.action_dim)).astype(np.float32)

    def __repr__(self) -> str:
        return f"ScaledGaussianNoise(sigma={self.sigma}, scale={self.scale})"


class AdaptiveExplorationCallback(BaseCallback):
    """epsilon = 1 / max(1, Q) from the critic's mean Q estimate, at the start of every rollout.

    ``Q`` is ``critic(s, actor(s))`` averaged over ``batch_size`` states sampled from the replay buffer (and over
    the critic ensemble). The noise object's ``scale`` is set to epsilon; ``history`` keeps (timestep, Q, eps).
    """

    def __init__(self, noise: ScaledGaussianNoise, batch_size: int = 128, verbose: int = 0):
        super().__init__(verbose)
        self.noise = noise
        self.batch_size = batch_size
        self.history: list[tuple[int, float, float]] = []

    def mean_q(self) -> float | None:
        m = self.model
        if m.num_timesteps < max(m.learning_starts, 1) or m.replay_buffer is None or m.replay_buffer.size() == 0:
            return None
        batch = m.replay_buffer.sample(self.batch_size, env=m._vec_normalize_env)
        with th.no_grad():
            actions = m.policy._predict(batch.observations, deterministic=True)
            q = th.cat(m.critic(batch.observations, actions), dim=1)
        return float(q.mean())

    def _on_rollout_start(self) -> None:
        q = self.mean_q()
        eps = 1.0 if q is None else 1.0 / max(1.0, q)
        self.noise.scale = eps
        self.history.append((self.num_timesteps, float("nan") if q is None else q, eps))
        self.logger.record("explore/epsilon", eps)
        if q is not None:
            self.logger.record("explore/mean_q", q)

    def _on_step(self) -> bool:
        return True


def make_env(num_segments: int = 1, max_cycles: int = 25):
    return gym.make("SegmentedArmReach-v0", num_segments=num_segments, reward_mode="sparse", max_cycles=max_cycles)


def check(num_segments: int = 1) -> None:
    """SB3's env checker on the GoalEnv (raises on failure; the step reward must equal compute_reward).

    It checks ``env.unwrapped``: SB3 2.9's checker finds a GoalEnv through ``env.unwrapped`` but then calls
    ``env.compute_reward`` on the object it was given, and gymnasium >= 1.0 wrappers (``gym.make``'s
    ``OrderEnforcing``/``PassiveEnvChecker``) no longer forward attributes, so ``check_env(gym.make(...))`` fails
    with ``AttributeError: 'OrderEnforcing' object has no attribute 'compute_reward'`` for any GoalEnv. Training
    is unaffected: SB3's vec envs reach ``compute_reward`` through ``get_wrapper_attr``.
    """
    env = make_env(num_segments)
    check_env(env.unwrapped, warn=True)
    env.close()


def train(algo: str = "td3", steps: int = 200, num_segments: int = 1, seed: int = 0, max_cycles: int = 25) -> dict:
    """One algorithm with HER and the adaptive exploration callback; returns the model and what it measured."""
    env = make_env(num_segments, max_cycles)
    noise = ScaledGaussianNoise(env.action_space.shape[0], sigma=0.2, seed=seed)
    cls = {"td3": TD3, "sac": SAC}[algo]
    model = cls("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
                learning_starts=2 * max_cycles, batch_size=64, train_freq=(1, "episode"), gradient_steps=4,
                action_noise=noise, policy_kwargs=dict(net_arch=[64, 64]), seed=seed, verbose=0, device="cpu")
    cb = AdaptiveExplorationCallback(noise, batch_size=64)
    model.learn(total_timesteps=steps, callback=cb)
    obs, _ = env.reset(seed=seed)
    action, _ = model.predict(obs, deterministic=True)
    env.close()
    out = {"model": model, "action": action, "history": cb.history, "timesteps": model.num_timesteps,
           "critic_loss": model.logger.name_to_value.get("train/critic_loss")}
    last = cb.history[-1]
    print(f"{algo.upper()}+HER: {model.num_timesteps} steps, critic loss {out['critic_loss']}, "
          f"mean Q {last[1]:.3f}, epsilon {last[2]:.3f}")
    return out


def main(steps: int = 200, num_segments: int = 1, algos=("td3", "sac")) -> dict:
    check(num_segments)
    print("check_env passed")
    return {a: train(a, steps, num_segments) for a in algos}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--segments", type=int, default=1)
    p.add_argument("--algos", nargs="+", default=["td3", "sac"])
    a = p.parse_args()
    main(a.steps, a.segments, a.algos)
