"""Checkpoints: rsl-rl's format (``actor_state_dict``, ...) plus our metadata in ``infos``; shipped defaults."""

from __future__ import annotations

from pathlib import Path

import torch

SHIPPED = Path(__file__).parent / "shipped"


def resolve(checkpoint: str | Path, kind: str = "local") -> Path:
    """``"default"`` -> the checkpoint of that kind shipped in the package; otherwise the path itself."""
    if str(checkpoint) == "default":
        path = SHIPPED / f"{kind}_default.pt"
        if not path.is_file():
            raise ValueError(f"checkpoint 'default': no shipped {kind!r} checkpoint (looked for {path})")
        return path
    return Path(checkpoint)


def load_checkpoint(checkpoint: str | Path, kind: str = "local") -> dict:
    """Load and check a checkpoint; a missing, corrupt or foreign file gives a ``ValueError`` naming it."""
    path = resolve(checkpoint, kind)
    if not path.is_file():
        raise ValueError(f"checkpoint {path}: no such file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for damaged files
        raise ValueError(f"checkpoint {path}: cannot be read ({type(exc).__name__}: {exc})") from exc
    if not isinstance(data, dict) or "actor_state_dict" not in data or not isinstance(data.get("infos"), dict):
        raise ValueError(f"checkpoint {path}: not a segarm checkpoint (expected rsl-rl keys and segarm 'infos')")
    return data


def policy_from_checkpoint(checkpoint: str | Path, device: str = "cpu", kind: str = "local"):
    """The actor of a checkpoint as an rsl-rl ``MLPModel`` in eval mode, and the checkpoint's metadata."""
    from rsl_rl.models import MLPModel
    from rsl_rl.utils import resolve_class
    from tensordict import TensorDict

    data = load_checkpoint(checkpoint, kind)
    meta = data["infos"]
    cls, cfg = resolve_class(meta["actor_cfg"])
    dim = int(meta["obs_dim"])
    dummy = TensorDict({"policy": torch.zeros(1, dim)}, batch_size=[1])
    model: MLPModel = cls(dummy, {"actor": ["policy"]}, "actor", int(meta.get("num_actions", 6)), **cfg)
    try:
        model.load_state_dict(data["actor_state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {resolve(checkpoint, kind)}: actor weights do not match ({exc})") from exc
    return model.to(device).eval(), meta
