"""An obstacle-aware classical reference: whole-chain DLS IK that keeps every link clear of the obstacles.

Each IK iteration moves the end effector toward its target by damped least squares and, in the null space of that
task, pushes every link within ``influence`` of an obstacle away from it (the gradient of its clearance through the
link's point Jacobian; by default 0.125 m per segment, since the segments, each tracking its own tip, stray further
from the planned pose on a longer chain). When the straight line from the end effector to the goal passes through
an obstacle grown by ``margin``, the target is a detour point beside that sphere instead of the goal. The plan is a
bounded step (``max_step`` rad of joint travel) along this flow from the current pose, re-planned at every
decision: the arm follows the flow around the obstacles rather than jumping to a far solution through them.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from segmented_arm_env import ArmKinematics, ArmSpec, geometry

from .ik import IKCoordinator, IKPlanner


def detour(ee: np.ndarray, goal: np.ndarray, spheres: np.ndarray, margin: float) -> np.ndarray:
    """The goal, or, when the segment ee -> goal crosses a sphere grown by ``margin``, the point beside the first
    such sphere (on its grown surface, on the side the segment passes closest)."""
    d = goal - ee
    length = float(np.linalg.norm(d))
    if length < 1e-9 or not len(spheres):
        return goal
    u = d / length
    along = np.clip((spheres[:, :3] - ee) @ u, 0.0, length)
    closest = ee + along[:, None] * u
    gap = np.linalg.norm(closest - spheres[:, :3], axis=1) - (spheres[:, 3] + margin)
    blocked = np.flatnonzero(gap < 0.0)
    if not len(blocked):
        return goal
    k = blocked[np.argmin(along[blocked])]
    c, r = spheres[k, :3], spheres[k, 3] + margin
    side = closest[k] - c
    side = side - (side @ u) * u  # perpendicular to the path
    if np.linalg.norm(side) < 1e-6:  # straight through the centre: go round on any perpendicular side
        side = np.cross(u, [0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.cross(u, [1.0, 0.0, 0.0])
    return c + side / np.linalg.norm(side) * r * 1.05


INFLUENCE_PER_SEGMENT = 0.125  # m: the clearance within which links are pushed away, per segment (0.5 m at N = 4)


class ClearancePlanner(IKPlanner):
    """DLS IK with a null-space clearance term (see the module); ``plan_angles`` also takes the obstacles."""

    def __init__(self, arm: ArmSpec, max_step: float = 0.1, influence: float | None = None, margin: float = 0.25,
                 gain: float = 16.0, damping: float = 0.05, iters: int = 60, step: float = 0.05):
        super().__init__(arm, max_step)
        if influence is None:  # (grows with the chain: the segments' tracking strays further from a longer plan)
            influence = INFLUENCE_PER_SEGMENT * arm.num_segments
        self.influence, self.margin, self.gain, self.damping, self.iters, self.step = (
            influence, margin, gain, damping, iters, step)
        self.radius = float(arm.segment.radius)
        self.lo, self.hi = arm.lower, arm.upper

    def plan_angles(self, q: np.ndarray, goal: np.ndarray, max_step: float | None = None,
                    spheres: np.ndarray | None = None) -> np.ndarray:
        kin: ArmKinematics = self.kin
        model, data = kin.model, kin.data
        spheres = np.zeros((0, 4)) if spheres is None else np.asarray(spheres, dtype=float).reshape(-1, 4)
        budget = self.max_step if max_step is None else max_step
        q, travelled = np.asarray(q, dtype=float).copy(), 0.0
        for _ in range(self.iters):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            ee = data.oMf[kin.ee_id].translation.copy()
            target = detour(ee, goal, spheres, self.margin)
            err = target - ee
            if np.linalg.norm(goal - ee) < 1e-3:
                break
            jac = pin.getFrameJacobian(model, data, kin.ee_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            pinv = jac.T @ np.linalg.inv(jac @ jac.T + self.damping**2 * np.eye(3))
            dq = pinv @ err
            dq = dq / max(1.0, float(np.abs(dq).max()) / self.step)
            if len(spheres):
                dq = dq + (np.eye(len(q)) - pinv @ jac) @ self._push(model, data, spheres)
            dq = dq / max(1.0, float(np.abs(dq).max()) / self.step)
            q = np.clip(q + dq, self.lo, self.hi)
            travelled += float(np.abs(dq).max())
            if travelled >= budget:
                break
        return q

    def _push(self, model, data, spheres: np.ndarray) -> np.ndarray:
        """Joint velocities that move every link near an obstacle away from it: sum of ``gain * (influence - c)
        J_p^T n`` over link/obstacle pairs with clearance ``c < influence`` (``p`` the link's point nearest the
        obstacle, ``n`` the unit vector from the obstacle's centre to it)."""
        points = np.array([data.oMi[j].translation for j in range(1, model.njoints)]
                          + [data.oMf[self.kin.ee_id].translation])
        clear = geometry.link_obstacle_clearance(points, self.radius, spheres)  # (L, M)
        z = np.zeros(model.nv)
        for link, k in zip(*np.nonzero(clear < self.influence), strict=True):
            a, b, c = points[link], points[link + 1], spheres[k, :3]
            t = np.clip((c - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0.0, 1.0)
            p = a + t * (b - a)
            n = (p - c) / max(np.linalg.norm(p - c), 1e-9)
            jac = pin.getJointJacobian(model, data, int(link) + 1, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            jp = jac[:3] - pin.skew(p - a) @ jac[3:]  # the velocity of p, a point of link's body
            z += self.gain * (self.influence - clear[link, k]) * (jp.T @ n)
        return z


class ClearanceCoordinator(IKCoordinator):
    """The obstacle-aware oracle coordinator of one ``parallel_env``: it reads the true angles, goal and obstacles."""

    def __init__(self, env):
        super().__init__(env)
        self.planner = ClearancePlanner(env.cfg.arm)

    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = self.env
        q = self.planner.plan_angles(env.joint_angles, env.goal, spheres=env.obstacles)
        world, base = self.planner.targets(q)
        return world.astype(np.float32), base.astype(np.float32)
