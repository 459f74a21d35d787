"""RLlib multi-agent PPO (shared segment policy + coordinator policy) through RLlib's ParallelPettingZooEnv.

One training iteration on a Ray head node started by the example (loopback, two remote env runners), and one on
an in-process ray.init with the discrete coordinator.
"""

import math

import pytest
from clientlib import load_example

ex = load_example("rllib_multiagent")


@pytest.mark.parametrize("cluster, coordinator_action", [(True, "continuous_flat"), (False, "discrete")])
def test_one_iteration(cluster, coordinator_action):
    out = ex.main(iterations=1, cluster=cluster, num_segments=2, coordinator_action=coordinator_action, batch=200)
    assert out["iterations"] == 1
    assert out["env_steps"] >= 200
    assert out["num_remote_env_runners"] == 2
    assert out["nodes"] == ["127.0.0.1"]  # one node, on loopback
    assert out["address"].startswith("127.0.0.1:") if cluster else out["address"] == "local"
    assert {"coordinator_0", "segment_0", "segment_1"} <= set(out["agent_steps"])
    assert out["segment_obs_space"] == (35,) and out["segment_action_space"] == (6,)
    for losses in (out["policy_loss"], out["vf_loss"]):
        assert set(losses) == {"coordinator", "segment"} and all(math.isfinite(v) for v in losses.values())
