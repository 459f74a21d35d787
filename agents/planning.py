"""Sub-goal planners for the batched engine: the geometric one (FABRIK) and the IK oracle.

A coordinator turns one end-effector goal into N tip targets the segments can reach. FABRIK (forward-and-
backward reaching IK, Aristidou & Lasenby 2011) does it on points alone: pull the tip chain to the target, then
back to the base, keeping every segment's base-to-tip distance inside the range a segment can span; it knows
nothing of joint limits or tip orientation. The IK oracle solves damped-least-squares IK on the whole chain
with Pinocchio and hands out the tips of that configuration (or of a step toward it). Both re-plan from the
current state at every decision.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from segmented_arm_env.spec import ArmSpec


def span_range(arm: ArmSpec, samples: int = 4096, seed: int = 0) -> tuple[float, float]:
    """(low, high) base-to-tip distances a segment spans: the 5th and 99th percentile over random angles."""
    from segmented_arm_env.torch_kinematics import TorchArmFK

    fk = TorchArmFK(arm.with_segments(1), "cpu", torch.float64)
    gen = torch.Generator().manual_seed(seed)
    lo, hi = (torch.tensor(x, dtype=torch.float64) for x in (arm.segment.lower, arm.segment.upper))
    q = lo + torch.rand(samples, 6, generator=gen, dtype=torch.float64) * (hi - lo)
    r = fk.segment_frames(q)[:, :3, 3].norm(dim=-1)
    return float(r.quantile(0.05)), float(r.quantile(0.99))


def _place(anchor: torch.Tensor, toward: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
    """A point on the segment from ``anchor`` toward ``toward`` at its distance clamped to [lo, hi]."""
    diff = toward - anchor
    norm = diff.norm(dim=-1, keepdim=True)
    unit = diff / norm.clamp(min=1e-9)
    return anchor + unit * norm.clamp(lo, hi)


def fabrik(tips: torch.Tensor, target: torch.Tensor, lo: float, hi: float, iters: int = 4) -> torch.Tensor:
    """(B, N, 3) tip targets from the current tips (B, N, 3) for an end-effector target (B, 3); base at 0."""
    b, n, _ = tips.shape
    base = torch.zeros(b, 3, dtype=tips.dtype, device=tips.device)
    points = [tips[:, i] for i in range(n)]
    for _ in range(iters):
        points[-1] = target  # backward: hang the chain from the target
        for i in range(n - 2, -1, -1):
            points[i] = _place(points[i + 1], points[i], lo, hi)
        anchor = base  # forward: re-attach it to the base
        for i in range(n):
            points[i] = _place(anchor, points[i], lo, hi)
            anchor = points[i]
    return torch.stack(points, dim=1)


def waypoint(ee: torch.Tensor, goal: torch.Tensor, step: float) -> torch.Tensor:
    """The end-effector target of one decision: toward the goal, at most ``step`` away (inf: the goal)."""
    if math.isinf(step):
        return goal
    diff = goal - ee
    norm = diff.norm(dim=-1, keepdim=True)
    return ee + diff * (step / norm.clamp(min=step))


class GeometricCoordinator:
    """Scripted, N-agnostic coordinator: FABRIK sub-goals toward the goal (or a waypoint ``step`` along the way)."""

    def __init__(self, arm: ArmSpec, step: float = math.inf, iters: int = 4):
        self.lo, self.hi = span_range(arm)
        self.step, self.iters = step, iters

    def plan(self, tips: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return fabrik(tips, waypoint(tips[:, -1], goal, self.step), self.lo, self.hi, self.iters)

    def __call__(self, engine) -> torch.Tensor:
        """Sub-goals for every arm of a batched engine (those of non-deciding arms are ignored)."""
        return self.plan(engine.tips, engine.goal)


class IKPlanner:
    """The IK oracle on the batched engine: per deciding arm, Pinocchio DLS IK from its current angles.

    ``max_step`` (rad) limits the plan to a step along the joint-space line toward the IK solution: measured,
    0.3 rad beats the full solution at 8 segments (91% vs 84% reach with the shipped local policy,
    benchmarks/RESULTS.md), since the whole-chain solution puts the far sub-goals out of reach of their
    segments' current bases.
    """

    def __init__(self, arm: ArmSpec, max_step: float = math.inf):
        from segmented_arm_env import ArmKinematics

        self.kin, self.max_step = ArmKinematics(arm), max_step

    def __call__(self, engine, steps: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, 3) sub-goals for the deciding arms of ``engine`` (the others keep theirs), in the frame its
        config asks for (``subgoal_frame``); ``steps`` (B,) rad per arm overrides ``max_step``."""
        q = engine.q.reshape(engine.b, -1).double().cpu().numpy()
        goal = engine.goal.double().cpu().numpy()
        frame = engine.cfg.subgoal_frame
        out = (engine.subgoal_local if frame == "base" else engine.subgoal_world).clone()
        for i in torch.nonzero(engine.decision)[:, 0].tolist():
            step = self.max_step if steps is None else float(steps[i])
            out[i] = torch.as_tensor(self.plan(q[i], goal[i], step, frame), dtype=out.dtype)
        return out

    def plan(self, q: np.ndarray, goal: np.ndarray, max_step: float, frame: str = "world") -> np.ndarray:
        """(N, 3) tip targets for one arm at angles ``q`` (6N,): those of :meth:`plan_angles`, in ``frame``."""
        world, base = self.targets(self.plan_angles(q, goal, max_step))
        return world if frame == "world" else base

    def plan_angles(self, q: np.ndarray, goal: np.ndarray, max_step: float) -> np.ndarray:
        """(6N,) angles a step of at most ``max_step`` rad from ``q`` toward the DLS-IK solution for ``goal``."""
        from .controllers import solve_ik

        if max_step <= 0:
            return np.asarray(q, dtype=float)
        delta = solve_ik(self.kin, goal, q) - q
        return q + delta / max(1.0, float(np.abs(delta).max()) / max_step)

    def targets(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) tips of the arm at ``q`` in the world frame, and each in its own segment's base frame of that
        configuration (so that every segment can reach its own independently of the others): one FK."""
        from segmented_arm_env.task import to_local

        self.kin.update(np.asarray(q, dtype=float))
        chain = self.kin.current_chain_frames()  # the base, then every tip: segment i's base frame is entry i
        return chain[1:, :3, 3], to_local(chain[:-1], chain[1:, :3, 3])
