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

    def chain_frames(self, q: np.ndarray) -> np.ndarray:
        """(K, 6N) -> (K, N + 1, 4, 4): the base (identity), then every tip."""
        if q.shape[0] == 1:  # the single env's hot path
            self.arm.update(q[0])
            return self.arm.current_chain_frames()[None]
        out = np.empty((q.shape[0], self.arm.num_segments + 1, 4, 4))
        out[:, 0] = np.eye(4)
        out[:, 1:] = self.arm.batch_tip_frames(q)
        return out

    def frames_and_local(self, q: np.ndarray) -> tuple[np.ndarray, None]:
        """The engine's kinematics: the chain, and no local tips (the engine computes them with the sub-goals)."""
        return self.chain_frames(q), None

    def segment_frames(self, q: np.ndarray) -> np.ndarray:
        """(M, 6) -> (M, 4, 4) tip frames of a lone segment."""
        return self.segment.batch_tip_frames(q)[:, 0]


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
