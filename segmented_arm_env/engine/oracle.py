"""The built-in whole-chain IK oracle: ``subgoal_source="ik"`` and the coordinator of the classical reference.

At a decision it solves damped-least-squares IK for the whole chain (Pinocchio, the arm's true model, within the
joint limits, warm-started at the current angles) and hands every segment the tip of that configuration in the
segment's own base frame of it, so each segment can reach its target whatever the others do.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..maths import to_local
from ..robot.kinematics import ArmKinematics

Array = Any


def targets(kin: ArmKinematics, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) tips of the arm at ``q`` in the world frame, and each in its own segment's base frame of that
    configuration: one FK."""
    kin.update(np.asarray(q, dtype=float))
    chain = kin.current_chain_frames()  # the base, then every tip: segment i's base frame is entry i
    return chain[1:, :3, 3], to_local(chain[:-1], chain[1:, :3, 3])


def plan(kin: ArmKinematics, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The world-frame and base-frame (N, 3) tips of the whole-chain IK solution for ``goal`` from ``q`` (6N,)."""
    return targets(kin, kin.solve_ik(goal, q))


def subgoals(engine, kin: ArmKinematics) -> Array:
    """(B, N, 3) base-frame sub-goals of every arm of ``engine``: new plans for the deciding arms, the current ones
    for the others."""
    numpy = engine.xp is np
    q = engine.q.reshape(engine.b, -1)
    q, goal, deciding = (q, engine.goal, engine.decision) if numpy else (
        q.double().cpu().numpy(), engine.goal.double().cpu().numpy(), engine.decision.cpu().numpy())
    out = engine.subgoal_local.copy() if numpy else engine.subgoal_local.clone()
    for i in np.flatnonzero(deciding):
        out[i] = engine.asarray(plan(kin, q[i], goal[i])[1])
    return out
