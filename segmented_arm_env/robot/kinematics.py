"""Forward kinematics and Jacobians of the chained arm, through Pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .models import build_pinocchio
from .spec import ArmSpec

_EYE = np.eye(4)


def dls_step(jac: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares: ``J^T (J J^T + damping^2 I)^-1 err``."""
    jjt = jac @ jac.T
    return jac.T @ np.linalg.solve(jjt + damping**2 * np.eye(len(jjt)), err)


class ArmKinematics:
    """Pinocchio FK of an :class:`ArmSpec`. Picklable (rebuilds its model from the spec)."""

    def __init__(self, spec: ArmSpec):
        self.spec = spec
        self.model, self.tip_ids = build_pinocchio(spec)
        self.data = self.model.createData()
        self.ee_id = self.tip_ids[-1]
        self._frames = [self.data.oMf[i] for i in self.tip_ids]  # views into data, refreshed in place

    def __getstate__(self):
        return {"spec": self.spec}

    def __setstate__(self, state):
        self.__init__(state["spec"])

    @property
    def num_segments(self) -> int:
        return self.spec.num_segments

    def _q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ValueError(f"q: expected shape ({self.model.nq},), got {q.shape}")
        if not np.isfinite(q).all():
            bad = np.flatnonzero(~np.isfinite(q)).tolist()
            raise ValueError(f"q: joint angles must be finite, got NaN or inf at indices {bad}")
        return q

    def update(self, q: np.ndarray) -> None:
        """Run FK and frame placements for q (no checks: the hot path; one call for both)."""
        pin.framesForwardKinematics(self.model, self.data, q)

    def current_chain_frames(self) -> np.ndarray:
        """(N + 1, 4, 4): the base (identity), then the tip frames of the last :meth:`update`."""
        return np.array([_EYE, *[f.homogeneous for f in self._frames]])

    def current_joint_points(self) -> np.ndarray:
        """(6N + 1, 3) every joint origin, then the end effector, of the last :meth:`update`: the ends of the link
        capsules (link j runs from point j to point j + 1)."""
        return np.array([*(self.data.oMi[i].translation for i in range(1, self.model.njoints)),
                         self._frames[-1].translation])

    def joint_points(self, q) -> np.ndarray:
        """(6N + 1, 3) every joint origin, then the end effector, world frame."""
        self.update(self._q(q))
        return self.current_joint_points()

    def current_tip_frames(self) -> np.ndarray:
        """(N, 4, 4) tip frames of the last :meth:`update`."""
        return np.array([f.homogeneous for f in self._frames])

    def tip_frames(self, q) -> np.ndarray:
        """(N, 4, 4) world frames of every segment tip."""
        self.update(self._q(q))
        return self.current_tip_frames()

    def tip_positions(self, q) -> np.ndarray:
        """(N, 3) world positions of every segment tip."""
        self.update(self._q(q))
        return np.array([f.translation for f in self._frames])

    def jacobian(self, q) -> np.ndarray:
        """(3, 6N) end-effector position Jacobian in the world frame."""
        q = self._q(q)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        jac = pin.getFrameJacobian(self.model, self.data, self.ee_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return jac[:3].copy()

    def solve_ik(self, goal: np.ndarray, q0: np.ndarray, iters: int = 100, damping: float = 0.05, tol: float = 1e-3,
                 max_step: float = 0.3) -> np.ndarray:
        """Whole-chain DLS IK for the end effector, within the joint limits, warm-started at ``q0``."""
        lo, hi = self.spec.lower, self.spec.upper
        q = np.clip(np.asarray(q0, dtype=float).copy(), lo, hi)
        for _ in range(iters):
            err = goal - self.tip_positions(q)[-1]
            if np.linalg.norm(err) < tol:
                break
            dq = dls_step(self.jacobian(q), err, damping)
            q = np.clip(q + dq / max(1.0, np.abs(dq).max() / max_step), lo, hi)
        return q

    def reach_distance(self, goal: np.ndarray, tolerance: float, starts: int = 16, seed: int = 0) -> float:
        """How close the end effector gets to ``goal`` within the joint limits: the best of DLS IK from the straight
        pose and ``starts - 1`` random poses (its own seeded generator), stopping at the first within ``tolerance``."""
        rng = np.random.default_rng(seed)
        best = np.inf
        for k in range(starts):
            q0 = np.zeros(self.model.nq) if k == 0 else rng.uniform(self.spec.lower, self.spec.upper)
            q = self.solve_ik(goal, q0, tol=0.5 * tolerance)
            best = min(best, float(np.linalg.norm(goal - self.tip_positions(q)[-1])))
            if best < tolerance:
                break
        return best

    def batch_tip_frames(self, qs: np.ndarray) -> np.ndarray:
        """(B, N, 4, 4) tip frames for a batch of configurations (B, 6N)."""
        qs = np.asarray(qs, dtype=float).reshape(-1, self.model.nq)
        if len(qs) == 1:  # the single env's hot path
            self.update(qs[0])
            return self.current_tip_frames()[None]
        out = np.empty((len(qs), self.num_segments, 4, 4))
        for b, q in enumerate(qs):
            self.update(q)
            out[b] = self.current_tip_frames()
        return out
