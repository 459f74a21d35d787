"""BenchMARL MAPPO, IPPO and MASAC on the segmented-arm task (examples/clients/benchmarl_task.py), a few frames."""

import math

import pytest
from clientlib import load_example

ex = load_example("benchmarl_task")


@pytest.mark.parametrize("algo", ["mappo", "ippo", "masac"])
def test_segments_task(algo):
    out = ex.run(algo, frames=200, task_name="segments")
    assert out["frames"] == 200 and out["iterations"] == 2
    assert out["groups"] == ["segments"]
    assert out["losses"]["segments"] and all(math.isfinite(v) for v in out["losses"]["segments"].values())
    assert math.isfinite(out["batch_reward"]["segments"])


def test_hierarchy_task_mappo():
    """coordinator_action='continuous_flat': a coordinator group (Box(3N,)) next to the segment group."""
    out = ex.run("mappo", frames=100, task_name="hierarchy")
    assert out["groups"] == ["coordinator", "segments"]
    for group in out["groups"]:
        assert all(math.isfinite(v) for v in out["losses"][group].values())
