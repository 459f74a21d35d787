"""SuperSuit vectorisation of the segments-only env into SB3 PPO with one shared segment policy."""

import numpy as np
import pytest
from clientlib import load_example

ex = load_example("supersuit_sb3_ppo")


@pytest.mark.parametrize("subgoal_source", ["random", "ik"])
def test_ppo_shared_segment_policy(subgoal_source):
    out = ex.main(steps=256, num_segments=2, copies=2, subgoal_source=subgoal_source)
    assert out["num_envs"] == 4  # 2 arms x 2 segments, one row each
    assert out["obs_shape"] == (4, 35)
    assert out["timesteps"] >= 256
    assert out["action"].shape == (6,)
    assert out["batch_actions"].shape == (4, 6)
    assert np.all(np.isfinite(out["action"])) and np.all(np.abs(out["action"]) <= 1.0)
    assert out["loss"] is not None and np.isfinite(out["loss"])
