"""Input checks shared by the views: clear errors, raised before any state changes."""

from __future__ import annotations

import numpy as np


def as_action(value, shape: tuple[int, ...], who: str, bounds: str = "[-1, 1]") -> np.ndarray:
    """A finite float array of exactly ``shape``, or a ``TypeError``/``ValueError`` naming ``who``."""
    try:
        if np.asarray(value).dtype.kind not in "biuf":  # (complex, text, objects: not a real number each)
            raise TypeError(f"dtype {np.asarray(value).dtype}")
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        kind = type(value).__name__ + (f" of dtype {value.dtype}" if hasattr(value, "dtype") else "")
        raise TypeError(f"{who}: expected a real-valued action of shape {shape} in {bounds}, got {kind}") from exc
    if arr.shape != shape:
        raise ValueError(f"{who}: expected an action of shape {shape} in {bounds}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{who}: action must be finite (shape {shape}, in {bounds}), got {value!r}")
    return arr


def as_discrete(value, n: int, who: str) -> int:
    """An integer in ``[0, n)``, or an error naming ``who``."""
    arr = np.asarray(value)
    if arr.shape not in ((), (1,)) or not (np.issubdtype(arr.dtype, np.integer) or
                                          (np.issubdtype(arr.dtype, np.floating) and np.isfinite(arr).all()
                                           and float(arr.reshape(-1)[0]).is_integer())):
        raise ValueError(f"{who}: expected one integer action in [0, {n}), got {value!r}")
    k = int(arr.reshape(-1)[0])
    if not 0 <= k < n:
        raise ValueError(f"{who}: expected an integer action in [0, {n}), got {k}")
    return k


def as_point(value, who: str, reach: float) -> np.ndarray:
    """A finite 3-vector within ``reach`` of the arm base (the workspace), or a ``ValueError``."""
    arr = as_action(value, (3,), who, bounds=f"the workspace (|x| <= {reach:g})")
    if np.linalg.norm(arr) > reach + 1e-9:
        raise ValueError(f"{who}: {arr.tolist()} is outside the workspace (distance {np.linalg.norm(arr):.3f} "
                         f"> reach {reach:g})")
    return arr
