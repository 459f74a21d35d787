"""The model registry: agents/shipped/models.json describes every shipped file, with its true checksum; names and
``"default"`` resolve through it."""

import json

import pytest

import agents
from agents import registry
from agents.checkpoints import SHIPPED, read, resolve
from agents.cli import main

RECORDS = registry.records()


def test_every_shipped_file_has_one_record_with_its_checksum():
    assert registry.problems() == []
    assert len({r["name"] for r in RECORDS}) == len(RECORDS)


def test_the_check_fails_on_a_missing_record_a_missing_file_or_a_wrong_checksum(tmp_path, monkeypatch):
    import shutil

    shutil.copytree(SHIPPED, tmp_path / "shipped")
    monkeypatch.setattr(registry, "SHIPPED", tmp_path / "shipped")
    (tmp_path / "shipped" / "extra.pt").write_bytes(b"x")
    (tmp_path / "shipped" / RECORDS[0]["file"]).write_bytes(b"changed")
    (tmp_path / "shipped" / RECORDS[1]["file"]).unlink()
    assert registry.problems() == ["extra.pt: shipped, not in models.json", f"{RECORDS[1]['name']}: no file "
                                   f"{RECORDS[1]['file']}", f"{RECORDS[0]['name']}: sha256 is not "
                                   f"{RECORDS[0]['file']}'s (update models.json)"]


@pytest.mark.parametrize("record", RECORDS, ids=lambda r: r["name"])
def test_record_is_complete_and_its_checksum_true(record):
    assert set(registry.FIELDS) <= set(record)
    assert record["kind"] in ("local", "hierarchical", "flat", "marl")
    assert record["teacher"] and "segarm train " in record["command"]
    assert (record["kind"] == "hierarchical") == ("local_teacher" in record)  # a hierarchy names both teachers
    assert isinstance(record["arm_steps"], int) and record["arm_steps"] > 0 and record["results"]
    kind = read(SHIPPED / record["file"]).get("kind") or read(SHIPPED / record["file"])["infos"]["kind"]
    assert {"goal-setter": "hierarchical", "coordinator": "hierarchical"}.get(kind, kind) == record["kind"]


def test_one_default_per_kind():
    for kind in ("local", "hierarchical", "flat"):
        assert sum(r["default"] for r in RECORDS if r["kind"] == kind) == 1
        assert resolve("default", kind) == SHIPPED / registry.find("default", kind)["file"]


@pytest.mark.parametrize("name", [r["name"] for r in RECORDS])
def test_every_name_loads(name):
    record = registry.find(name)
    controller = agents.load(name, kind=record["kind"], num_segments=record.get("num_segments", 4))  # (flat: its N)
    assert hasattr(controller, "act") and hasattr(controller, "reset")


def test_a_name_of_another_kind_is_named():
    with pytest.raises(ValueError, match="'flat-ppo': a shipped flat model, not hierarchical"):
        agents.load("flat-ppo", kind="hierarchical")


def test_segarm_models_prints_the_manifest(capsys):
    assert main(["models", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in printed] == [r["name"] for r in RECORDS]
    for r in printed:
        assert {"name", "file", "kind", "sha256", "teacher", "command"} <= set(r)
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert all(f"`{r['name']}`" in out for r in RECORDS) and "teacher" in out


@pytest.mark.parametrize("name", [r["name"] for r in RECORDS if r["kind"] != "flat"])
def test_segarm_evaluate_takes_every_name(name, capsys):
    """``segarm evaluate NAME`` (a shipped model by its registry name) runs as with its file."""
    assert main(["evaluate", name, "--task", "reach", "--num-segments", "2", "--episodes", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 1


def test_reward_only_is_the_best_teacher_free_hierarchy():
    """``"reward-only"`` names the best hierarchy with no teacher anywhere (today the continuous one, learned by
    analytic policy gradients: 98.0 / 100.0 / 99.5 / 79.5% at N = 2 / 4 / 8 / 16 against the DQN's 99.5 / 98.0 /
    75.0 / 16.5%); the seed's DQN keeps its own name."""
    record = registry.find("reward-only", "hierarchical")
    assert record["teacher"] == "none" and record["local_teacher"] == "none" and record["name"] == "reward-only-apg"
    assert resolve("reward-only", "hierarchical") == SHIPPED / record["file"]
    dqn = registry.find("reward-only-dqn", "hierarchical")
    assert dqn["teacher"] == "none" and dqn["local_teacher"] == "none" and "reward-only" not in dqn.get("aliases", [])
