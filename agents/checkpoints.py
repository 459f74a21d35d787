"""Checkpoints: rsl-rl's format (``actor_state_dict``, ...) plus our metadata in ``infos``; shipped defaults.

Checkpoints hold data, never code: :func:`read` is the one place a file is unpickled, with
``torch.load(weights_only=True)`` (tensors, containers and plain scalars only), and :func:`write` stores only such
data, so that every file written here reads back that way.
"""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import numpy as np
import torch
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from segmented_arm_env.engine import record

from . import registry
from .registry import SHIPPED  # noqa: F401 (re-exported: the shipped folder)

RSL_RL_KINDS = ("local", "flat", "coordinator_ppo", "marl")  # rsl-rl's checkpoint format


PLAIN = (str, int, float, bool, type(None), torch.Tensor)


class RefusedCheckpoint(ValueError):
    """A checkpoint that would import or call more than tensors and plain containers when unpickled."""


def read(path: str | Path) -> dict:
    """The data of checkpoint ``path``, unpickled without running code: a file that would import or call anything
    beyond tensors and plain containers is refused with a ``ValueError`` naming it, and so is a damaged one."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {path}: no such file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        what = next((line.strip() for line in str(exc).splitlines() if "GLOBAL" in line), None)
        if what is None:  # (not torch's refusal: a damaged file)
            raise ValueError(f"checkpoint {path}: cannot be read (UnpicklingError: {exc})") from exc
        raise RefusedCheckpoint(f"checkpoint {path}: refused, it holds more than tensors and plain data, which could "
                                f"run code when loaded ({what})") from exc
    except Exception as exc:  # torch raises many types for damaged files
        raise ValueError(f"checkpoint {path}: cannot be read ({type(exc).__name__}: {exc})") from exc


def plain(value, where: str = "checkpoint"):
    """``value`` as data :func:`read` accepts: containers of tensors, strings, numbers, booleans and ``None``
    (numpy scalars and arrays, paths and tuples converted); anything else is a ``TypeError`` naming its key."""
    if isinstance(value, PLAIN):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.copy())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        return {k: plain(v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(plain(v, f"{where}[{i}]") for i, v in enumerate(value))
    raise TypeError(f"{where}: a {type(value).__name__} cannot be stored in a checkpoint (tensors and plain data only)")


def write(path: str | Path, data: dict) -> Path:
    """Save checkpoint ``data`` (made :func:`plain`) to ``path``, creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(plain(data), path)
    return path


def resolve(checkpoint: str | Path, kind: str | None = "local", num_segments: int = 4) -> Path:
    """A shipped model's file (a name of :mod:`agents.registry`, or ``"default"``: the default of ``kind``, a per-N
    one first for ``num_segments``; ``kind=None``: a name of any kind); otherwise the path itself."""
    name = str(checkpoint)
    if name == "default" and (isinstance(num_segments, bool) or not isinstance(num_segments, int)
                              or num_segments < 1):
        raise ValueError(f"num_segments: expected an integer >= 1, got {num_segments!r}")
    record = registry.find(name, kind, num_segments) if name == "default" or not Path(name).is_file() else None
    if record is not None:
        return registry.path(record)
    if name == "default":
        raise ValueError(f"checkpoint 'default': no shipped {kind!r} model (agents/shipped/models.json)")
    return Path(checkpoint)


GOAL_SETTER = "goal-setter"  # the kind a goal-setter checkpoint records (files from before the name: "subgoals")


def is_goal_setter(data: dict) -> bool:
    return data.get("kind") in (GOAL_SETTER, "subgoals")


def load_checkpoint(checkpoint: str | Path, kind: str = "local", num_segments: int = 4) -> dict:
    """Load and check a checkpoint; a missing, corrupt or foreign file gives a ``ValueError`` naming it.

    ``kind="local"``/``"flat"``: rsl-rl's format with segarm ``infos``; ``"coordinator"``/``"hierarchical"``:
    a coordinator checkpoint (Q-network plus the local policy it drives).
    """
    path = resolve(checkpoint, kind, num_segments)
    data = read(path)
    if kind in RSL_RL_KINDS:
        if not isinstance(data, dict) or "actor_state_dict" not in data or not isinstance(data.get("infos"), dict):
            raise ValueError(f"checkpoint {path}: not a segarm {kind} checkpoint (expected rsl-rl keys and 'infos')")
        found = data["infos"].get("kind", kind)
        if found != kind:
            raise ValueError(f"checkpoint {path}: a segarm {found} checkpoint, not {kind}")
    elif kind == "hierarchical" and isinstance(data, dict) and is_goal_setter(data):
        if "state_dict" not in data or "local" not in data:
            raise ValueError(f"checkpoint {path}: a damaged goal-setter checkpoint (no weights or local policy)")
    else:
        expected = "flat_dqn" if kind == "flat_dqn" else "coordinator"
        if not isinstance(data, dict) or data.get("kind") != expected or "q_state_dict" not in data:
            raise ValueError(f"checkpoint {path}: not a segarm {expected} checkpoint (expected kind {expected!r})")
    return data


def local_part(checkpoint: str | Path) -> dict:
    """The local policy of a checkpoint in rsl-rl's actor format (``actor_state_dict``, ``infos``): a local
    checkpoint itself, or the one a hierarchical checkpoint embeds (``"default"``: the shipped hierarchy's)."""
    kind = checkpoint_kind(checkpoint)
    if kind not in ("local", "hierarchical"):
        raise ValueError(f"checkpoint {checkpoint}: a {kind} checkpoint has no local policy")
    data = load_checkpoint(checkpoint, kind)
    return data["local"] if kind == "hierarchical" else data


def policy_from_checkpoint(checkpoint: str | Path, device: str = "cpu", kind: str = "local", num_segments: int = 4):
    """The actor of a checkpoint as an rsl-rl ``MLPModel`` in eval mode, and the checkpoint's metadata.

    For a coordinator/hierarchical checkpoint: the local policy embedded in it.
    """
    data = load_checkpoint(checkpoint, kind, num_segments)
    if kind not in RSL_RL_KINDS:
        data = data["local"]
    return actor(data, resolve(checkpoint, kind, num_segments), device)


def actor(data: dict, source: str | Path = "checkpoint", device: str = "cpu"):
    """The rsl-rl actor of checkpoint data (``actor_state_dict``, ``infos``) in eval mode, and its metadata."""
    meta = data["infos"]
    if meta.get("kind") == "local" and meta.get("segment_obs") != record.SEGMENT_LAYOUT:
        raise ValueError(f"checkpoint {source}: a local policy trained on segment "
                         f"observations laid out as {meta.get('segment_obs', 'q,error,tip,subgoal')!r}, not as this "
                         f"version's {record.SEGMENT_LAYOUT!r}: retrain it (segarm train local)")
    cls, cfg = resolve_class(meta["actor_cfg"])
    dim = int(meta["obs_dim"])
    dummy = TensorDict({"policy": torch.zeros(1, dim)}, batch_size=[1])
    model: MLPModel = cls(dummy, {"actor": ["policy"]}, "actor", int(meta.get("num_actions", 6)), **cfg)
    try:
        model.load_state_dict(data["actor_state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {source}: actor weights do not match ({exc})") from exc
    return model.to(device).eval(), meta


def checkpoint_kind(checkpoint: str | Path, default: str = "hierarchical") -> str:
    """What a checkpoint file holds: ``"hierarchical"`` (a coordinator), ``"flat"`` (flat PPO), ``"flat_dqn"``,
    ``"coordinator_ppo"``, ``"marl"`` (MAPPO / IPPO) or ``"local"`` (also for an unreadable file: its loader then
    raises the clear error); ``"default"``: ``default``; a shipped model's name: what its file holds."""
    if str(checkpoint) == "default":
        return default
    try:
        data = read(resolve(checkpoint, None))
    except RefusedCheckpoint:  # (never guessed past: its loader would refuse it too)
        raise
    except ValueError:
        return "local"
    if not isinstance(data, dict):
        return "local"
    # our own formats; the rest is rsl-rl's
    own = {"coordinator": "hierarchical", GOAL_SETTER: "hierarchical", "subgoals": "hierarchical",
           "flat_dqn": "flat_dqn"}
    if data.get("kind") in own:
        return own[data["kind"]]
    infos = data.get("infos")
    found = infos.get("kind") if isinstance(infos, dict) else None
    return found if found in ("flat", "coordinator_ppo", "marl") else "local"


def ship(checkpoint: str | Path, kind: str, command: str = "") -> Path:
    """Copy a checkpoint into the package as the ``"default"`` of its kind: ``shipped_{kind}.pt`` (a coordinator
    trained for one N: ``shipped_hierarchical_n{N}.pt``, the default for that N alone), registered in the manifest
    with ``command``; the model it replaces as the default stays under its own name."""
    data = load_checkpoint(checkpoint, kind)
    per_n = kind == "hierarchical" and not is_goal_setter(data) and not data.get("agnostic")
    n = int(data["num_segments"]) if per_n else None
    name = f"shipped-{kind}" + (f"-n{n}" if per_n else "")
    target = registry.SHIPPED / (name.replace("-", "_") + ".pt")
    shutil.copy(checkpoint, target)
    record = {"name": name, "file": target.name, "kind": kind, "default": True,
              "description": f"Shipped by --ship from {checkpoint}.", "teacher": "see its command",
              "command": command, "seed": None, "arm_steps": None, "wall_time_s": None, "results": {},
              "sha256": registry.sha256(target), **({"num_segments": n} if per_n else {})}
    registry.register(record)
    return target
