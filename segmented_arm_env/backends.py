"""Numpy adaptors for the single envs: Pinocchio FK for the engine, and the MuJoCo physics backend."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .kinematics import ArmKinematics
from .models import build_mujoco
from .spec import ArmSpec


class PinocchioFK:
    """The engine's FK callables on numpy arrays, through Pinocchio (whole arm and one lone segment)."""

    def __init__(self, spec: ArmSpec):
        self.arm = ArmKinematics(spec)
        self.segment = ArmKinematics(spec.with_segments(1))
        self._live = _live_chain(self.arm)

    def __getstate__(self):
        return {"spec": self.arm.spec}

    def __setstate__(self, state):
        self.__init__(state["spec"])

    def chain_frames(self, q: np.ndarray) -> np.ndarray:
        """(K, 6N) -> (K, N + 1, 4, 4): the base (identity), then every tip."""
        out = np.empty((q.shape[0], self.arm.num_segments + 1, 4, 4))
        out[:, 0] = np.eye(4)
        out[:, 1:] = self.arm.batch_tip_frames(q)
        return out

    def frames_and_local(self, q: np.ndarray) -> tuple[np.ndarray, None]:
        """The engine's kinematics: the chain, and no local tips (the engine computes them with the sub-goals).

        One arm (the single env's hot path): the chain's top rows ``[R | t]`` (1, N + 1, 3, 4), a read-only view of
        Pinocchio's own frame placements, valid until the next call (nothing is copied)."""
        if q.shape[0] == 1 and self._live is not None:
            self.arm.update(q[0])
            return self._live, None
        return self.chain_frames(q), None

    def segment_frames(self, q: np.ndarray) -> np.ndarray:
        """(M, 6) -> (M, 4, 4) tip frames of a lone segment."""
        return self.segment.batch_tip_frames(q)[:, 0]


def _live_chain(kin: ArmKinematics) -> np.ndarray | None:
    """(1, N + 1, 3, 4) ``[R | t]`` of the base and every tip as a strided view of Pinocchio's ``data.oMf``, or None.

    Pinocchio stores each placement as its rotation (column-major) followed by its translation, which is exactly
    the column-major 3 x 4 matrix ``[R | t]``; the frames sit in one vector. The view is used only where the
    layout is verified here (evenly spaced frames, this offset and these strides, the same values as Pinocchio's
    own accessors)."""
    frames = [kin.data.oMf[i] for i in (0, *kin.tip_ids)]
    rot, first = frames[0].rotation, frames[0].rotation.__array_interface__["data"][0]
    addresses = [f.rotation.__array_interface__["data"][0] - first for f in frames]
    step = addresses[1]  # (N >= 1: the base and at least one tip)
    if (rot.dtype != np.float64 or rot.strides != (8, 24) or addresses != [step * i for i in range(len(frames))]
            or any(f.translation.__array_interface__["data"][0] - a - first != 72
                   for f, a in zip(frames, addresses, strict=True))):
        return None
    live = np.lib.stride_tricks.as_strided(rot, (1, len(frames), 3, 4), (0, step, 8, 24), writeable=False)
    kin.update(np.linspace(-1.0, 1.0, kin.model.nq))
    expected = np.array([f.homogeneous[:3] for f in frames])[None]
    return live if np.array_equal(live, expected) and np.array_equal(live[0, 0], np.eye(4)[:3]) else None


class MujocoBackend:
    """Position actuators track the commanded angles under gravity for ``frame_skip`` substeps per env step.

    A step that produces NaN or a MuJoCo bad position/velocity/acceleration warning (MuJoCo then resets the state
    itself) is undone (the arm is put back, at rest, at the last finite pose) and reported as unstable, so no NaN
    and no silent reset ever reaches an observation.
    """

    def __init__(self, spec: ArmSpec, frame_skip: int):
        self.spec, self.frame_skip = spec, frame_skip
        self.model = build_mujoco(spec)
        self.data = mujoco.MjData(self.model)
        self._last = self.data.qpos.copy()
        self._n = spec.num_segments
        # MuJoCo resets the state itself on a NaN/huge position, velocity or acceleration, and counts a warning
        self._warnings = [self.data.warning[w] for w in (mujoco.mjtWarning.mjWARN_BADQPOS,
                                                          mujoco.mjtWarning.mjWARN_BADQVEL,
                                                          mujoco.mjtWarning.mjWARN_BADQACC)]

    def __getstate__(self):
        size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        state = np.empty(size)
        mujoco.mj_getState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        return {"spec": self.spec, "frame_skip": self.frame_skip, "state": state, "last": self._last}

    def __setstate__(self, state):
        self.__init__(state["spec"], state["frame_skip"])
        mujoco.mj_setState(self.model, self.data, state["state"], mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self._last = state["last"]

    def reset(self, q: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q.reshape(-1)
        self.data.ctrl[:] = q.reshape(-1)
        mujoco.mj_forward(self.model, self.data)
        self._last = self.data.qpos.copy()

    def step(self, q_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        d.ctrl[:] = q_cmd.reshape(-1)
        warnings = sum(w.number for w in self._warnings)
        mujoco.mj_step(self.model, d, self.frame_skip)
        # (one sum for both finiteness checks: a NaN, an inf or an overflow of huge values all count as unstable)
        unstable = sum(w.number for w in self._warnings) != warnings or not math.isfinite(d.qpos.sum() + d.qvel.sum())
        if unstable:
            mujoco.mj_resetData(self.model, d)
            d.qpos[:] = self._last
            d.ctrl[:] = self._last
            mujoco.mj_forward(self.model, d)
        else:
            self._last = d.qpos.copy()
        return self._last.reshape(1, self._n, 6), np.array([unstable])
