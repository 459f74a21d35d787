"""Inverse-kinematics references (no learning): the whole-chain IK oracle and per-segment IK tracking.

The IK oracle solves damped-least-squares IK for the whole chain with Pinocchio and the arm's true model and
hands every segment the tip of that configuration (or of a step toward it) as its sub-goal, re-planned from the
current pose at every decision. Each segment tracks its own sub-goal from its local observation alone: one DLS
step of its 6 joints (:class:`DLSSegmentController`), or the batched IK expert the local policy is cloned from
(:class:`SegmentIKExpert`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from segmented_arm_env import ArmKinematics, ArmSpec
from segmented_arm_env.config import EnvConfig
from segmented_arm_env.engine import oracle
from segmented_arm_env.engine.record import SEGMENT_FIELDS
from segmented_arm_env.robot.kinematics import dls_step
from segmented_arm_env.robot.spec import SegmentSpec
from segmented_arm_env.robot.torch_kinematics import TorchSegmentFK
from segmented_arm_env.views.multiagent import segment_agent


def solve_ik(kin: ArmKinematics, goal: np.ndarray, q0: np.ndarray, **kwargs) -> np.ndarray:
    """Whole-chain DLS IK within the joint limits (:meth:`ArmKinematics.solve_ik`)."""
    return kin.solve_ik(goal, q0, **kwargs)


class IKPlanner:
    """The IK oracle on the batched engine: per deciding arm, Pinocchio DLS IK from its current angles.

    ``max_step`` (rad) limits the plan to a step along the joint-space line toward the IK solution (the
    whole-chain solution can put the far sub-goals out of reach of their segments' current bases).
    """

    def __init__(self, arm: ArmSpec, max_step: float = math.inf):
        self.kin, self.max_step = ArmKinematics(arm), max_step

    def __call__(self, env, steps: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, 3) sub-goals for the deciding arms of the batched view ``env`` (the others keep theirs), in the
        frame its config asks for (``subgoal_frame``); ``steps`` (B,) rad per arm overrides ``max_step``."""
        f = env.fields()
        q = f.q.reshape(f.q.shape[0], -1).double().cpu().numpy()
        goal = f.goal.double().cpu().numpy()
        frame = env.cfg.subgoal_frame
        out = (f.subgoal_local if frame == "base" else f.subgoal_world).clone()
        for i in torch.nonzero(f.deciding)[:, 0].tolist():
            step = self.max_step if steps is None else float(steps[i])
            out[i] = torch.as_tensor(self.plan(q[i], goal[i], step, frame), dtype=out.dtype)
        return out

    def plan(self, q: np.ndarray, goal: np.ndarray, max_step: float, frame: str = "world") -> np.ndarray:
        """(N, 3) tip targets for one arm at angles ``q`` (6N,): those of :meth:`plan_angles`, in ``frame``."""
        world, base = self.targets(self.plan_angles(q, goal, max_step))
        return world if frame == "world" else base

    def plan_angles(self, q: np.ndarray, goal: np.ndarray, max_step: float) -> np.ndarray:
        """(6N,) angles a step of at most ``max_step`` rad from ``q`` toward the DLS-IK solution for ``goal``."""
        if max_step <= 0:
            return np.asarray(q, dtype=float)
        delta = solve_ik(self.kin, goal, q) - q
        return q + delta / max(1.0, float(np.abs(delta).max()) / max_step)

    def joint_actions(self, env) -> torch.Tensor:
        """(B, 6N) actions of the flat view ``env``: every arm's joints a step of ``max_joint_step`` (at most)
        toward the DLS-IK solution for its goal, in action units ([-1, 1]); the recorded demonstrations'."""
        f, step = env.fields(), env.cfg.max_joint_step
        q, goal = f.q.reshape(f.q.shape[0], -1).double().cpu().numpy(), f.goal.double().cpu().numpy()
        plans = np.stack([self.plan_angles(qi, gi, step) for qi, gi in zip(q, goal, strict=True)])
        return torch.as_tensor((plans - q) / step, dtype=torch.float32, device=env.device).clamp(-1.0, 1.0)

    def targets(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) tips of the arm at ``q`` in the world frame, and each in its own segment's base frame of that
        configuration (so that every segment can reach its own independently of the others): the env's oracle's."""
        return oracle.targets(self.kin, q)


class IKGoalSetter:
    """Oracle coordinator of one ``parallel_env``: the tips of a whole-chain IK solution from the current pose.

    It reads the true joint angles and goal from the env it is bound to. ``plan`` (the coordinator interface of
    :class:`~agents.policies.hierarchical.HierarchicalController`) returns the tips in the world frame and each in
    its segment's base frame of the planned configuration.
    """

    def __init__(self, env):
        cfg: EnvConfig = env.cfg
        if cfg.coordinator_action == "discrete":
            raise ValueError("IKGoalSetter drives the continuous coordinator action (world-frame tip targets)")
        self.env, self.planner = env, IKPlanner(cfg.arm)

    def reset(self) -> None:
        pass

    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        world, base = self.planner.targets(self.planner.plan_angles(self.env.joint_angles, self.env.goal, math.inf))
        return world.astype(np.float32), base.astype(np.float32)


class DLSSegmentController:
    """Local tracking from a segment's own observation: one DLS step of its 6 joints toward its sub-goal.

    Needs only the segment's joint angles and its sub-goal error in its base frame, so the same controller runs
    every segment of an arm of any N.
    """

    def __init__(self, cfg: EnvConfig, damping: float = 0.05, gain: float = 1.0):
        self.cfg, self.damping, self.gain = cfg, damping, gain
        self.kin = ArmKinematics(ArmSpec(num_segments=1, segment=cfg.arm.segment))
        self.agents = [segment_agent(i) for i in range(cfg.num_segments)]

    def reset(self) -> None:
        pass

    def act(self, observations: dict) -> dict:
        """Actions for every ``segment_*`` agent (the coordinator's is the caller's)."""
        return {a: self.act_one(observations[a]) for a in self.agents}

    def check(self, observations: dict) -> np.ndarray:
        """(N, D) segment observations from a PettingZoo dict."""
        return np.stack([np.asarray(observations[a], dtype=np.float32) for a in self.agents])

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(N, D) segment observations -> (N, 6) actions."""
        return np.stack([self.act_one(x) for x in obs])

    def act_one(self, obs: np.ndarray) -> np.ndarray:
        q, err = obs[SEGMENT_FIELDS["q"]].astype(float), obs[SEGMENT_FIELDS["error"]].astype(float)
        return self.action(q, self.gain * dls_step(self.kin.jacobian(q), err, self.damping))

    def action(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The segment action (..., 6) that moves the angles ``q`` by ``dq`` (within the limits and the rate limit)
        in the env's ``action_mode``."""
        if self.cfg.action_mode == "absolute":
            lo, hi = self.cfg.arm.segment.lower, self.cfg.arm.segment.upper
            target = np.clip(q + dq, lo, hi)
            return (2 * (target - lo) / (hi - lo) - 1).astype(np.float32)
        return np.clip(dq / self.cfg.max_joint_step, -1.0, 1.0).astype(np.float32)


class SegmentIKExpert:
    """Batched IK expert of one segment on the torch FK: ``act(q (M, 6), target (M, 3)) -> (M, 6)`` actions.

    It solves DLS IK for the sub-goal (warm-started at the current angles; when that stalls at a joint limit,
    from a fixed set of restart configurations, keeping the converged solution nearest to the current angles) and
    moves straight there in joint space at the rate limit, so it reaches its sub-goal and then stands still.
    ``target`` is the sub-goal in the segment's base frame; the action is a ``delta`` command in ``[-1, 1]``
    (``max_joint_step`` per unit).
    """

    def __init__(self, segment: SegmentSpec, max_joint_step: float = 0.1, restarts: int = 15, iters: int = 30,
                 damping: float = 0.05, tol: float = 1e-3, device="cpu", seed: int = 0):
        self.dtype = torch.float64
        self.fk = TorchSegmentFK(segment, device, self.dtype)
        self.lo = torch.as_tensor(segment.lower, dtype=self.dtype, device=device)
        self.hi = torch.as_tensor(segment.upper, dtype=self.dtype, device=device)
        gen = torch.Generator().manual_seed(seed)
        self.seeds = (self.lo.cpu() + torch.rand(restarts, 6, generator=gen, dtype=self.dtype)
                      * (self.hi - self.lo).cpu()).to(device)
        self.max_joint_step, self.iters, self.damping, self.tol = max_joint_step, iters, damping, tol

    def tip(self, q: torch.Tensor) -> torch.Tensor:
        return self.fk.rotation_translation(q)[1]

    def _jacobian(self, q: torch.Tensor, eps: float = 1e-7) -> tuple[torch.Tensor, torch.Tensor]:
        """(M, 3, 6) tip Jacobian by forward differences (one batched FK call), and the tips (M, 3)."""
        m = q.shape[0]
        qs = q[None].repeat(7, 1, 1)
        idx = torch.arange(6, device=q.device)
        qs[idx + 1, :, idx] += eps
        p = self.tip(qs.reshape(7 * m, 6)).reshape(7, m, 3)
        return ((p[1:] - p[:1]) / eps).permute(1, 2, 0), p[0]

    def _dls(self, q: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """DLS IK within the joint limits from ``q``: solutions (M, 6) and their tip errors (M,)."""
        reg = torch.eye(3, dtype=self.dtype, device=q.device) * self.damping**2
        for _ in range(self.iters):
            jac, tip = self._jacobian(q)
            jt = jac.transpose(1, 2)
            dq = (jt @ torch.linalg.solve(jac @ jt + reg, (target - tip)[..., None]))[..., 0]
            dq = dq / (dq.abs().amax(-1, keepdim=True) / 0.3).clamp(min=1.0)
            q = torch.minimum(torch.maximum(q + dq, self.lo), self.hi)
        return q, (target - self.tip(q)).norm(dim=-1)

    def solve(self, q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(M, 6) IK solutions: from ``q`` if that converges, else the converged restart nearest to ``q``."""
        q, target = q.to(self.dtype), target.to(self.dtype)
        sol, err = self._dls(q, target)
        stuck = torch.nonzero(err >= self.tol)[:, 0]
        if stuck.numel():
            m, k = stuck.numel(), self.seeds.shape[0]
            starts = self.seeds[None].expand(m, k, 6).reshape(m * k, 6)
            x, e = self._dls(starts, target[stuck, None].expand(m, k, 3).reshape(m * k, 3))
            x, e = x.reshape(m, k, 6), e.reshape(m, k)
            dist = (x - q[stuck, None]).norm(dim=-1)
            best = torch.where(e < self.tol, dist, 1e3 + e).argmin(-1)
            pick = x[torch.arange(m, device=q.device), best]
            better = e.gather(1, best[:, None])[:, 0] < err[stuck]
            sol[stuck] = torch.where(better[:, None], pick, sol[stuck])
        return sol

    def act(self, q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        delta = self.solve(q, target) - q.to(self.dtype)
        scale = (delta.abs().amax(-1, keepdim=True) / self.max_joint_step).clamp(min=1.0)
        return (delta / scale / self.max_joint_step).to(q.dtype)

    def act_on_observations(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions from segment observations (K, D) (their joint angles and sub-goals: ``task.SEGMENT_FIELDS``)."""
        return self.act(obs[:, SEGMENT_FIELDS["q"]], obs[:, SEGMENT_FIELDS["subgoal"]])
