"""The geometric coordinator: FABRIK sub-goals on the batched engine.

FABRIK (forward-and-backward reaching IK, Aristidou & Lasenby 2011) turns one end-effector goal into N tip targets
on points alone: pull the tip chain to the target, then back to the base, keeping every segment's base-to-tip
distance inside the range a segment can span; it knows nothing of joint limits or tip orientation. It re-plans
from the current state at every decision.
"""

from __future__ import annotations

import math

import torch

from segmented_arm_env.robot.spec import ArmSpec
from segmented_arm_env.robot.torch_kinematics import TorchArmFK


def span_range(arm: ArmSpec, samples: int = 4096, seed: int = 0) -> tuple[float, float]:
    """(low, high) base-to-tip distances a segment spans: the 5th and 99th percentile over random angles."""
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


class GeometricGoalSetter:
    """Scripted, N-agnostic coordinator: FABRIK sub-goals toward the goal (or a waypoint ``step`` along the way)."""

    def __init__(self, arm: ArmSpec, step: float = math.inf, iters: int = 4):
        self.lo, self.hi = span_range(arm)
        self.step, self.iters = step, iters

    def plan(self, tips: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return fabrik(tips, waypoint(tips[:, -1], goal, self.step), self.lo, self.hi, self.iters)

    def __call__(self, env) -> torch.Tensor:
        """Sub-goals for every arm of a batched view (those of non-deciding arms are ignored)."""
        f = env.fields()
        return self.plan(f.tips, f.goal)
