"""SB3 TD3/SAC + HerReplayBuffer on the GoalEnv, check_env, and the adaptive exploration callback."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from clientlib import load_example

ex = load_example("sb3_her")


@pytest.mark.parametrize("num_segments", [1, 2])
def test_check_env(num_segments):
    ex.check(num_segments)


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_her_training(algo):
    out = ex.train(algo, steps=120, num_segments=1, max_cycles=20)
    assert out["timesteps"] >= 120
    assert out["action"].shape == (6,) and np.all(np.abs(out["action"]) <= 1.0)
    assert out["critic_loss"] is not None and math.isfinite(out["critic_loss"])
    # one epsilon per rollout; after learning_starts it comes from a finite mean Q
    assert len(out["history"]) >= 5
    late = [(q, e) for _, q, e in out["history"] if not math.isnan(q)]
    assert late, "the callback never asked the critic"
    for q, e in late:
        assert math.isfinite(q) and e == pytest.approx(1.0 / max(1.0, q))
    assert out["model"].action_noise.scale == out["history"][-1][2]


def test_epsilon_rule():
    """epsilon = 1/max(1, Q) is what the noise object gets at each rollout start."""
    noise = ex.ScaledGaussianNoise(6, sigma=0.5, seed=0)
    cb = ex.AdaptiveExplorationCallback(noise)

    class _Logger:
        def record(self, *a, **k):
            pass

    cb.model = SimpleNamespace(num_timesteps=0, logger=_Logger())  # what the callback reads besides mean_q
    for q, eps in [(None, 1.0), (-3.0, 1.0), (0.5, 1.0), (4.0, 0.25), (10.0, 0.1)]:
        cb.mean_q = lambda q=q: q
        cb._on_rollout_start()
        assert noise.scale == pytest.approx(eps)
        assert np.std([noise() for _ in range(2000)]) == pytest.approx(0.5 * eps, rel=0.1)
