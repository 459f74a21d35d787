"""The reward-only recipes learn from rewards alone: their first iterations run with every planner, IK solver,
expert and oracle of the package patched to raise, and what they write records no teacher."""

import json

from agents.checkpoints import load_checkpoint
from agents.cli import main
from agents.train.local import TEACHING


def test_local_ppo_alone_runs_with_no_planner_or_expert(tmp_path, forbid_planners, capsys):
    """Phase 1 by PPO alone (the recipe of ``local-ppo-beta``): rsl-rl's Beta actor on random sub-goals and holding,
    no demonstrations, no demonstration loss."""
    forbid_planners()
    assert main(["train", "local", "--num-envs", "4", "--num-segments", "2", "--iterations", "2", "--seed", "0",
                 "--hold-subgoals", "0.5", "--distribution", "beta", "--threads", "1",
                 "--log-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    result = json.loads(out[out.index("{\n"):])
    infos = load_checkpoint(result["checkpoint"])["infos"]
    assert infos["iterations_done"] == 2 and not set(TEACHING) & set(infos)  # (nothing taught on record)
    assert infos["actor_cfg"]["distribution_cfg"]["class_name"] == "BetaDistribution"


def test_the_patch_catches_a_taught_recipe(tmp_path, forbid_planners):
    """The same recipe with one round of DAgger of the IK expert stops at the expert: the patch bites."""
    forbid_planners()
    try:
        main(["train", "local", "--num-envs", "4", "--num-segments", "2", "--iterations", "0", "--demonstrations", "1",
              "--threads", "1", "--log-dir", str(tmp_path)])
    except AssertionError as exc:
        assert "expert ran" in str(exc)
    else:
        raise AssertionError("DAgger of the IK expert ran with the expert patched out")
