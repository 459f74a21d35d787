"""An obstacle-aware classical reference: whole-chain DLS IK that keeps every link clear of the obstacles.

Each IK iteration moves the end effector toward its target by damped least squares and, in the null space of that
task, pushes every link within ``influence`` of an obstacle away from it (the gradient of its clearance through the
link's point Jacobian, by default 0.125 m per segment, at most ``PUSH_CAP`` task steps). When the straight line from
the end effector to the goal passes through an obstacle grown by ``margin``, the target is a detour point beside
that sphere instead of the goal. An iteration that would bring a link within ``SAFETY`` of an obstacle is shortened
or replaced by the push alone. The plan is a bounded step (``max_step`` rad of joint travel) along this flow from
the current pose, re-planned at every decision: the arm follows the flow around the obstacles rather than jumping
to a far solution through them. In the reference controller every segment tracks its share of the planned angles
(:class:`PlanTracker`), and the coordinator relaxes the push when it stalls the task (:class:`ClearanceGoalSetter`)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from segmented_arm_env import ArmKinematics, ArmSpec
from segmented_arm_env.config import EnvConfig
from segmented_arm_env.engine import oracle
from segmented_arm_env.engine.record import SEGMENT_FIELDS
from segmented_arm_env.robot import geometry

from .ik import DLSSegmentController, IKGoalSetter, IKPlanner


def detour(ee: np.ndarray, goal: np.ndarray, spheres: np.ndarray, margin: float, goal_aware: bool = True
           ) -> np.ndarray:
    """The goal, or, when the segment ee -> goal crosses a sphere grown by ``margin``, the point beside the first
    such sphere (on its grown surface, on the side the segment passes closest). With ``goal_aware``, a sphere grows
    by less where the goal itself is nearer to it than ``margin`` (else the goal would stay behind its own detour)."""
    d = goal - ee
    length = float(np.linalg.norm(d))
    if length < 1e-9 or not len(spheres):
        return goal
    u = d / length
    grown = spheres[:, 3] + (np.clip(0.9 * (np.linalg.norm(goal - spheres[:, :3], axis=1) - spheres[:, 3]), 0.0,
                                     margin) if goal_aware else margin)
    along = np.clip((spheres[:, :3] - ee) @ u, 0.0, length)
    closest = ee + along[:, None] * u
    gap = np.linalg.norm(closest - spheres[:, :3], axis=1) - grown
    blocked = np.flatnonzero(gap < 0.0)
    if not len(blocked):
        return goal
    k = blocked[np.argmin(along[blocked])]
    c, r = spheres[k, :3], grown[k]
    side = closest[k] - c
    side = side - (side @ u) * u  # perpendicular to the path
    if np.linalg.norm(side) < 1e-6:  # straight through the centre: go round on any perpendicular side
        side = np.cross(u, [0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.cross(u, [1.0, 0.0, 0.0])
    return c + side / np.linalg.norm(side) * r * 1.05


INFLUENCE_PER_SEGMENT = 0.125  # m: the clearance within which links are pushed away, per segment (0.5 m at N = 4)
PUSH_CAP = 2.0  # the null-space push moves the joints at most this many task steps
SAFETY = 0.03  # m: no plan step brings a link nearer than this to an obstacle (unless it is already)
# the goal-setter's teacher: uncapped push, no floor, the full detour margin. Those three keep the reference's own arm,
# which follows the plan's angles, clear; a student imitating through the tip-tracking local policy learnt worse
# from them (docs/history.md): the stronger push gives its imitation errors more room
TEACHER = {"push_cap": None, "safety": None, "goal_aware": False}
TEACHER_STEP = 0.25  # (rad) the teacher's joint travel per decision


class ClearancePlanner(IKPlanner):
    """DLS IK with a null-space clearance term (see the module); ``plan_angles`` also takes the obstacles.
    ``push_cap`` (task steps; None: uncapped), ``safety`` (m; None: no floor) and ``goal_aware`` (the detour's margin
    near the goal) are the reference's defaults; the goal-setter's teacher turns them off (:data:`TEACHER`)."""

    def __init__(self, arm: ArmSpec, max_step: float = 0.1, influence: float | None = None, margin: float = 0.25,
                 gain: float = 16.0, damping: float = 0.05, iters: int = 60, step: float = 0.05,
                 push_cap: float | None = PUSH_CAP, safety: float | None = SAFETY, goal_aware: bool = True):
        super().__init__(arm, max_step)
        self.push_cap, self.safety, self.goal_aware = (
            float("inf") if push_cap is None else push_cap, safety, goal_aware)
        if influence is None:  # (grows with the chain: the segments' tracking strays further from a longer plan)
            influence = INFLUENCE_PER_SEGMENT * arm.num_segments
        self.influence, self.margin, self.gain, self.damping, self.iters, self.step = (
            influence, margin, gain, damping, iters, step)
        self.radius = float(arm.segment.radius)
        self.lo, self.hi = arm.lower, arm.upper
        self._probe = self.kin.model.createData()  # (for trial steps: the planner's own data stays as it was)

    def plan_angles(self, q: np.ndarray, goal: np.ndarray, max_step: float | None = None,
                    spheres: np.ndarray | None = None, influence: float | None = None) -> np.ndarray:
        """Angles a bounded step from ``q`` along the flow (see the module); ``influence`` overrides the planner's.
        A step that would bring a link nearer than ``safety`` to an obstacle (and nearer than it was) is shortened,
        or replaced by a step of the push alone, unprojected (:meth:`_safe`)."""
        kin: ArmKinematics = self.kin
        model, data = kin.model, kin.data
        spheres = np.zeros((0, 4)) if spheres is None else np.asarray(spheres, dtype=float).reshape(-1, 4)
        budget = self.max_step if max_step is None else max_step
        influence = self.influence if influence is None else influence
        q, travelled = np.asarray(q, dtype=float).copy(), 0.0
        for _ in range(self.iters):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            ee = data.oMf[kin.ee_id].translation.copy()
            if np.linalg.norm(goal - ee) < 1e-3:
                break
            jac = pin.getFrameJacobian(model, data, kin.ee_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            pinv = jac.T @ np.linalg.inv(jac @ jac.T + self.damping**2 * np.eye(3))
            dq = pinv @ (detour(ee, goal, spheres, self.margin, self.goal_aware) - ee)
            dq = dq / max(1.0, float(np.abs(dq).max()) / self.step)
            if len(spheres):  # (at most push_cap task steps: a link that cannot get clearer must not swamp the task)
                clear, push = self._push(model, data, spheres, influence)
                null = (np.eye(len(q)) - pinv @ jac) @ push
                dq = dq + null / max(1.0, float(np.abs(null).max()) / (self.push_cap * self.step))
                dq = dq / max(1.0, float(np.abs(dq).max()) / self.step)
                if self.safety is not None:
                    dq = self._safe(q, dq, push, spheres, min(self.safety, clear))  # (within a step already)
            q = np.clip(q + dq, self.lo, self.hi)
            travelled += float(np.abs(dq).max())
            if travelled >= budget:
                break
        return q

    def _safe(self, q: np.ndarray, dq: np.ndarray, push: np.ndarray, spheres: np.ndarray, floor: float) -> np.ndarray:
        """``dq``, or its largest halving (down to 1/8) that keeps every link's clearance at least ``floor``; failing
        that, a step of the push alone (zero if nothing is near)."""
        for scale in (1.0, 0.5, 0.25, 0.125):
            if self._clearance(np.clip(q + scale * dq, self.lo, self.hi), spheres) >= floor:
                return scale * dq
        return push / max(float(np.abs(push).max()) / self.step, 1e-12)

    def _points(self, model, data) -> np.ndarray:
        return np.array([data.oMi[j].translation for j in range(1, model.njoints)]
                        + [data.oMf[self.kin.ee_id].translation])

    def _clearance(self, q: np.ndarray, spheres: np.ndarray) -> float:
        """The least link-obstacle clearance at ``q`` (its own FK: the caller's data stays as it was)."""
        model, data = self.kin.model, self._probe
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, self.kin.ee_id)
        return float(geometry.link_obstacle_clearance(self._points(model, data), self.radius, spheres).min())

    def _push(self, model, data, spheres: np.ndarray, influence: float) -> tuple[float, np.ndarray]:
        """The least clearance now, and joint velocities that move every link near an obstacle away from it: sum of
        ``gain * (influence - c) J_p^T n`` over link/obstacle pairs with clearance ``c < influence`` (``p`` the
        link's point nearest the obstacle, ``n`` the unit vector from the obstacle's centre to it)."""
        points = self._points(model, data)
        clear = geometry.link_obstacle_clearance(points, self.radius, spheres)  # (L, M)
        z = np.zeros(model.nv)
        for link, k in zip(*np.nonzero(clear < influence), strict=True):
            a, b, c = points[link], points[link + 1], spheres[k, :3]
            t = np.clip((c - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0.0, 1.0)
            p = a + t * (b - a)
            n = (p - c) / max(np.linalg.norm(p - c), 1e-9)
            jac = pin.getJointJacobian(model, data, int(link) + 1, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            jp = jac[:3] - pin.skew(p - a) @ jac[3:]  # the velocity of p, a point of link's body
            z += self.gain * (influence - clear[link, k]) * (jp.T @ n)
        return float(clear.min()), z


class ClearanceGoalSetter(IKGoalSetter):
    """The obstacle-aware oracle coordinator of one ``parallel_env``: it reads the true angles, goal and obstacles.
    When ``patience`` plans in a row bring the end effector no nearer to the goal (the push holding it in a local
    minimum), it halves the clearance influence for the rest of the episode (the safety floor stays). ``angles``:
    the configuration of its last plan (None before the first)."""

    def __init__(self, env, influence: float | None = None, patience: int = 5):
        super().__init__(env)
        self.planner = ClearancePlanner(env.cfg.arm, influence=influence)
        self.patience = patience
        self.reset()

    def reset(self) -> None:
        self.angles: np.ndarray | None = None
        self.influence, self.best, self.stalled = self.planner.influence, np.inf, 0

    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = self.env
        distance = float(np.linalg.norm(env.goal - env.tip_positions[-1]))
        self.stalled = 0 if distance < self.best - 1e-3 else self.stalled + 1
        self.best = min(self.best, distance)
        if self.stalled >= self.patience:
            self.influence, self.stalled = 0.5 * self.influence, 0
        self.angles = self.planner.plan_angles(env.joint_angles, env.goal, spheres=env.obstacles,
                                               influence=self.influence)
        world, base = self.planner.targets(self.angles)
        return world.astype(np.float32), base.astype(np.float32)


class PlanTracker(DLSSegmentController):
    """Segment control of the obstacle-aware reference: every segment moves its joints straight toward its share of
    the coordinator's planned configuration (at the rate limit), so that the whole chain, not just each tip, follows
    the clearance-keeping plan. Before the first plan (or with no plan) it tracks its sub-goal by DLS."""

    def __init__(self, cfg: EnvConfig, coordinator: ClearanceGoalSetter):
        super().__init__(cfg)
        self.coordinator = coordinator

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        plan = self.coordinator.angles
        if plan is None:
            return super().act_batch(obs)
        q = obs[:, SEGMENT_FIELDS["q"]].astype(float)
        return self.action(q, plan.reshape(q.shape) - q)


class TeacherGoalSetter(IKGoalSetter):
    """The learned goal-setter's DAgger teacher as the coordinator of one ``parallel_env``, to measure the student
    against the teacher it imitates, over the same local policy: a bounded step (:data:`TEACHER_STEP`) of the
    clearance planner with the :data:`TEACHER` settings (``blind``: obstacles ignored, plain DLS steps), every
    planned tip in its base frame at most ``box`` per axis from that tip now, as the teacher labels a decision
    (:meth:`agents.train.goal_setter_dagger.GoalSetterEnv.teach`)."""

    def __init__(self, env, box: float, blind: bool = False):
        super().__init__(env)
        self.planner = ClearancePlanner(env.cfg.arm, max_step=TEACHER_STEP, **TEACHER)
        self.box, self.blind = box, blind

    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env, kin = self.env, self.planner.kin
        q = np.asarray(env.joint_angles, dtype=float)
        planned = oracle.targets(kin, self.planner.plan_angles(q, env.goal, spheres=None if self.blind else
                                                               env.obstacles))[1]
        now = oracle.targets(kin, q)[1]  # (leaves the kinematics at q: its base frames below)
        frames = kin.current_chain_frames()[:-1]
        base = now + np.clip(planned - now, -self.box, self.box)
        world = np.einsum("nij,nj->ni", frames[:, :3, :3], base) + frames[:, :3, 3]
        return world.astype(np.float32), base.astype(np.float32)
