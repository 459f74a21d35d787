"""TorchRL PettingZooWrapper (coordinator and segment groups) and GymEnv on the GoalEnv, check_env_specs."""

import math

import pytest
from clientlib import load_example

ex = load_example("torchrl_envs")


@pytest.mark.parametrize("num_segments", [1, 3])
def test_specs_and_rollouts(num_segments):
    n, steps = num_segments, 8
    out = ex.main(segments=(n,), steps=steps)
    for mode, coord_shape in [("continuous", (steps, 1, n, 3)), ("discrete", (steps, 1))]:
        r = out[("pettingzoo", n, mode)]
        assert r["segments_obs"] == (steps, n, 35)
        assert r["segments_action"] == (steps, n, 6)
        assert r["coordinator_action"] == coord_shape
        assert r["state"] == (steps, 12 * n + 4)
        assert math.isfinite(r["segments_return"])
    g = out[("gym", n)]
    assert g["observation"] == (steps, 9 * n) and g["action"] == (steps, 6 * n) and g["desired_goal"] == (steps, 3)
    assert math.isfinite(g["return"])
