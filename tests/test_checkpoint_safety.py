"""Checkpoints hold data, never code: every loader refuses a crafted pickle, names the file, and the payload never
runs; every file the package writes or ships reads back as plain data (``torch.load(weights_only=True)``)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

import agents
from agents import checkpoints
from agents.algorithms.ppo import SegarmRunner
from agents.cli import main


class Payload:
    """Unpickled, this would create ``marker``: a stand-in for any command."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def crafted(folder: Path, layout: str = "local") -> tuple[Path, Path]:
    """A checkpoint shaped like a real one of ``layout`` (its keys), with the payload among its metadata."""
    marker = folder / "payload_ran"
    real = checkpoints.read(checkpoints.SHIPPED / {"local": "local_ppo_beta.pt", "flat": "flat_ppo.pt",
                                                   "hierarchical": "goal_setter_dagger.pt"}[layout])
    meta = "info" if layout == "hierarchical" else "infos"
    path = folder / f"crafted_{layout}.pt"
    torch.save({**real, meta: {**real[meta], "note": Payload(marker)}}, path)
    return path, marker


@pytest.fixture(params=["local", "flat", "hierarchical"])
def evil(request, tmp_path):
    path, marker = crafted(tmp_path, request.param)
    yield path
    assert not marker.exists(), "the payload ran"


@pytest.mark.parametrize("kind", ["local", "hierarchical", "flat", "marl"])
def test_agents_load_refuses_code(evil, kind):
    with pytest.raises(ValueError, match=rf"checkpoint {evil}: refused.*GLOBAL"):
        agents.load(str(evil), kind=kind, num_segments=4)


@pytest.mark.parametrize("kind", ["local", "flat", "hierarchical", "coordinator", "marl", "flat_dqn"])
def test_every_loader_function_refuses_code(evil, kind):
    for load in (checkpoints.read, checkpoints.checkpoint_kind, checkpoints.local_part,
                 lambda p: checkpoints.load_checkpoint(p, kind),
                 lambda p: checkpoints.policy_from_checkpoint(p, kind=kind)):
        with pytest.raises(checkpoints.RefusedCheckpoint, match=f"checkpoint {evil}: refused"):
            load(evil)


def test_rsl_rl_resume_refuses_code(evil):
    """The runner's own ``load`` (rsl-rl's reads with ``weights_only=False``) goes through the safe reader."""
    runner = SegarmRunner.__new__(SegarmRunner)
    with pytest.raises(ValueError, match=f"checkpoint {evil}: refused"):
        runner.load(str(evil))


@pytest.mark.parametrize("argv", [
    ["evaluate", "{ckpt}", "--task", "reach", "--episodes", "1"],
    ["evaluate", "{ckpt}", "--task", "local", "--episodes", "1"],
    ["evaluate", "default", "--task", "reach", "--local", "{ckpt}", "--episodes", "1"],
    ["render", "{ckpt}", "--out", "{tmp}/x.gif"],
    ["train", "local", "--resume", "{ckpt}", "--iterations", "1", "--num-envs", "2", "--log-dir", "{tmp}/r"],
    ["train", "flat", "--resume", "{ckpt}", "--iterations", "1", "--num-envs", "2", "--log-dir", "{tmp}/r"],
    ["train", "mappo", "--resume", "{ckpt}", "--iterations", "1", "--num-envs", "2", "--log-dir", "{tmp}/r"],
    ["train", "goal-setter", "--start", "{ckpt}", "--iterations", "0", "--log-dir", "{tmp}/r"],
    ["train", "goal-setter", "--local", "{ckpt}", "--iterations", "1", "--num-envs", "2", "--log-dir", "{tmp}/r"],
    ["experiment", "extend", "--local", "{ckpt}", "--out", "{tmp}/x"],
], ids=lambda a: " ".join(a[:2] + [a[a.index("{ckpt}") - 1]]))
def test_cli_refuses_code(evil, tmp_path, capsys, argv):
    code = main([a.format(ckpt=evil, tmp=tmp_path) for a in argv])
    assert code == 2 and f"checkpoint {evil}: refused" in capsys.readouterr().err


def test_damaged_and_missing_files_are_named(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=f"checkpoint {bad}: cannot be read"):
        checkpoints.read(bad)
    with pytest.raises(ValueError, match="no such file"):
        checkpoints.read(tmp_path / "missing.pt")


@pytest.mark.parametrize("path", sorted(checkpoints.SHIPPED.glob("*.pt")), ids=lambda p: p.name)
def test_shipped_files_are_plain_data(path):
    assert isinstance(torch.load(path, map_location="cpu", weights_only=True), dict)


def test_written_checkpoints_are_plain_data(tmp_path):
    data = {"w": torch.ones(2), "meta": {"n": np.int64(3), "x": np.float32(0.5), "a": np.arange(3),
                                         "where": tmp_path, "pair": (1, "b")}}
    path = checkpoints.write(tmp_path / "sub" / "c.pt", data)
    back = torch.load(path, weights_only=True)
    assert back["meta"]["n"] == 3 and type(back["meta"]["n"]) is int and back["meta"]["where"] == str(tmp_path)
    assert torch.equal(back["meta"]["a"], torch.arange(3)) and back["meta"]["pair"] == (1, "b")
    with pytest.raises(TypeError, match=r"checkpoint\['meta'\]\['f'\]: a builtin_function_or_method cannot"):
        checkpoints.write(tmp_path / "d.pt", {"meta": {"f": print}})
