"""B arms stepped together: numpy for the single envs, torch for the batch.

The PettingZoo, Gymnasium and rsl-rl views all drive an :class:`ArmEngine`; it owns the episode state (joint
angles, goals, sub-goals, counters) in one record (:mod:`.record`), the FK and frames, resets and gathers; the
task (:mod:`.tasks`) supplies the reward terms, success, termination and goal sampling, a backend the physics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from . import hazards, maths, oracle
from .config import EnvConfig
from .kinematics import ArmKinematics
from .record import Shape, record_layout
from .tasks import base as terms
from .tasks import local as random_subgoals
from .tasks import task_class

Array = Any
_INF = float("inf")
_tuple_new = tuple.__new__


@dataclass
class StepResult:
    """Per-arm (B,) and per-segment (B, N) outcome of one engine step."""

    global_reward: Array
    segment_reward: Array
    coordinator_reward: Array
    distance: Array
    success: Array
    subgoal_distance: Array
    subgoal_reached: Array
    terminated: Array
    truncated: Array
    unstable: Array
    decided: Array  # the coordinator's action was applied this step
    collision: Array  # (B,) a link touched an obstacle, the floor or (self_collision) another link this step
    min_clearance: Array  # (B,) smallest link surface to obstacle surface distance (inf: no obstacle)

    def first(self, engine: ArmEngine) -> OneStep:
        """Arm 0's outcome in Python values (what the single envs report)."""
        sub_d, sub_r, s_reward = ([], [], []) if self.subgoal_distance is None else (
            self.subgoal_distance[0].tolist(), self.subgoal_reached[0].tolist(), self.segment_reward[0].tolist())
        return OneStep(s_reward, float(self.coordinator_reward[0]), float(self.global_reward[0]),
                       float(self.distance[0]), bool(self.success[0]), sub_d, sub_r, bool(self.terminated[0]),
                       bool(self.truncated[0]), bool(self.unstable[0]), bool(self.decided[0]),
                       engine.coordinated and bool(engine.decision[0]), bool(self.collision[0]),
                       float(self.min_clearance[0]), engine.failed_joints)


class OneStep(NamedTuple):
    """One arm's step in Python values: per-segment lists, per-arm floats and flags."""

    segment_reward: list
    coordinator_reward: float
    global_reward: float
    distance: float
    success: bool
    subgoal_distance: list
    subgoal_reached: list
    terminated: bool
    truncated: bool
    unstable: bool
    decided: bool  # the coordinator's action was applied this step
    acting: bool  # ... and its next one will be
    collision: bool
    min_clearance: float
    failed_joints: tuple


class ArmEngine:
    """B arms of one :class:`EnvConfig`, stepped together.

    ``chain_frames(q)`` maps (K, 6N) joint angles to the chain (K, N + 1, 4, 4): the arm base (identity), then
    every segment tip, so segment i's base frame is entry i and its tip entry i + 1 (only the top rows ``[R | t]``
    are read: a (K, N + 1, 3, 4) view will do, even one the next call overwrites); and every tip in its own
    segment's base frame (K, N, 3), or None (numpy only) when the engine is to compute them;
    ``segment_frames(q)`` maps (M, 6) to (M, 4, 4) tips of a lone segment; ``uniform(shape)`` draws U[0, 1);
    ``backend`` (None: kinematic, the angles follow the commands) has ``reset(q)`` and ``step(q_cmd) -> (q,
    unstable)``. ``subgoals=False`` skips the sub-goal maths (the flat view). With ``log_terms`` set, every step
    leaves each scaled reward term in :attr:`reward_log` (name -> array).
    """

    def __init__(self, config: EnvConfig, batch_size: int, xp, like: Array, chain_frames: Callable,
                 segment_frames: Callable, uniform: Callable, backend: Any = None,
                 subgoals: bool = True):
        self.cfg, self.b, self.n, self.xp = config, batch_size, config.num_segments, xp
        self.chain_frames_fn, self.segment_frames_fn, self.uniform, self.backend = (
            chain_frames, segment_frames, uniform, backend)
        self.subgoals = subgoals
        self.random_subgoals = config.subgoal_source == "random"
        # "ik": the built-in oracle sets the sub-goals at the coordinator's decisions (no coordinator agent)
        self.oracle = ArmKinematics(config.arm) if subgoals and config.subgoal_source == "ik" else None
        self.coordinated = subgoals and not self.random_subgoals
        # sub-goals held in each segment's base frame (random ones, or the coordinator's with subgoal_frame="base")
        self.local_subgoals = (self.random_subgoals or self.oracle is not None
                               or (self.coordinated and config.subgoal_frame == "base"))
        self.progress = config.reward_mode == "progress"  # rewards need the distances of the step before
        self.obs_dtype = xp.float32
        self.task = task_class(config.task)(config)
        self.target_terms = self.task.target_terms()
        # (the terms without collisions while nothing is checked: the free-space step skips that term entirely)
        self._free_terms = tuple(t for t in self.target_terms if t.fn is not terms.collided)
        self.segment_terms = self.task.segment_terms() if subgoals else ()
        self.log_terms, self.reward_log = False, {}
        arm = config.arm
        self.dtype, self.device = like.dtype, maths.device_of(like)
        self.lower = self.asarray(arm.segment.lower)
        self.upper = self.asarray(arm.segment.upper)
        # the bounds of the per-step clamp: Python floats when every joint has the same range (torch clamps to
        # scalars much faster than to broadcast bound tensors)
        lo, hi = arm.segment.lower, arm.segment.upper
        uniform = bool(np.all(lo == lo[0]) and np.all(hi == hi[0]))
        self.limits = (float(lo[0]), float(hi[0])) if uniform else (self.lower, self.upper)
        self.layout = record_layout(*Shape.of(config))
        # every observation as a gather from the record ("world": tips and world sub-goals, for one transform)
        self.tables = {name: self.asarray(table, dtype=xp.int64) for name, table in (
            ("segment", self.layout.segment.reshape(-1)), ("coordinator", self.layout.coordinator),
            ("both", np.concatenate([self.layout.segment.reshape(-1), self.layout.coordinator])),
            ("world", np.r_[self.layout.slices["tips"], self.layout.slices["subgoal_world"]]))}
        self.directions = self.asarray(maths.DIRECTIONS)
        self.fractions = self.asarray([(i + 1) / self.n for i in range(self.n)])
        self.reach = float(arm.reach)
        self.segment_reach = float(arm.segment.reach)
        b, n = batch_size, self.n

        def zeros(*shape, dtype=None):
            return xp.zeros(shape, dtype=dtype or self.dtype, device=self.device)

        self.q_cmd = zeros(b, n, 6)
        # q, tips, goal, sub-goals (both frames) and errors are views of one record (:class:`.record.Record`), updated
        # in place: the state is a slice of it and every observation one gather from it
        self.record = self.layout.empty(xp, b, self.dtype, self.device)
        self._views()
        self.subgoal_age = zeros(b, n, dtype=xp.int64)
        # random sub-goals: how many were reached / timed out, per segment (cumulative, for evaluation)
        self.subgoal_hits = zeros(b, n, dtype=xp.int64)
        self.subgoal_misses = zeros(b, n, dtype=xp.int64)
        self.subgoal_streak = zeros(b, n, dtype=xp.int64)  # consecutive steps within tolerance
        self.subgoal_met = zeros(b, n, dtype=xp.bool)  # the current sub-goal was reached at least once
        self.steps = zeros(b, dtype=xp.int64)
        self.since_decision = zeros(b, dtype=xp.int64)
        self.decision = xp.ones((b,), dtype=xp.bool, device=self.device)
        self.coord_acc = zeros(b)
        self.prev_dist = zeros(b, n + 1)
        self._false = zeros(b, dtype=xp.bool)  # shared, never written: "no arm"
        self._chain = None
        hazards.init(self)
        self.refresh()

    def _views(self) -> None:
        view, rec, n = self.layout.view, self.record, self.n
        self.q = view(rec, "q", n, 6)
        self.tips, self.goal = view(rec, "tips", n, 3), view(rec, "goal", 3)
        self.subgoal_world, self.subgoal_local = view(rec, "subgoal_world", n, 3), view(rec, "subgoal_local", n, 3)
        self.tip_local, self.error = view(rec, "tip_local", n, 3), view(rec, "error", n, 3)
        self.goal_error = view(rec, "goal_error", 3)
        sl = self.layout.slices
        self._both_local = rec[:, sl["tip_local"].start : sl["subgoal_local"].stop].reshape(self.b, 2, n, 3)
        self._errors = rec[:, self.layout.distances].reshape(self.b, n + 1, 3) if self.subgoals \
            else self.goal_error[:, None]
        hazards.views(self, bind=True)
        if self.xp is np:  # scratch for the world -> base frame transform (rows: (B, 2, N, 1, 3) views)
            rel = np.empty((self.b, 2, n, 3))
            world = np.empty((self.b, 6 * n))  # (and its (B, 2, N, 3) view: no reshape per step)
            self._numpy_buffers = (world, world.reshape(rel.shape), rel, rel[..., None, :],
                                   self._both_local[..., None, :])
        self._end_effector = self.tips[:, -1]

    def asarray(self, x, dtype=None) -> Array:
        return self.xp.asarray(x, dtype=dtype or self.dtype, device=self.device)

    def __getstate__(self):  # the views are rebuilt on load, so they keep sharing the record's memory
        return {k: v for k, v in self.__dict__.items() if k not in ("xp", *self._view_names, *hazards.views(self))}

    _view_names = ("q", "tips", "goal", "subgoal_world", "subgoal_local", "tip_local", "error", "goal_error",
                   "_errors", "_both_local", "frames", "bases", "_chain", "_chain_tips", "_base_rt",
                   "_numpy_buffers", "_end_effector")

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.xp = maths.namespace(self.record)
        self._chain = None
        self._views()
        self._kinematics(self.q)

    # ------------------------------------------------------------------ state
    def _kinematics(self, q: Array, ids: Array | None = None, goal_q: Array | None = None) -> None:
        """FK of the angles ``q`` (B, N, 6), just written into the record: every segment's frames and tip; with
        ``ids``, of those arms only (a reset of some arms: the others did not move), and with ``goal_q`` (k, 6N)
        their new goals too, the end effectors of those angles (in the same FK call)."""
        if ids is not None:
            k, q = ids.shape[0], q[ids].reshape(ids.shape[0], 6 * self.n)
            chain, local = self.chain_frames_fn(q if goal_q is None else self.xp.concat([q, goal_q]))
            if goal_q is not None:
                self.goal[ids] = chain[k:, -1, :3, 3]
                chain, local = chain[:k], None if local is None else local[:k]
            self._chain[ids] = chain
            self.tips[ids] = chain[:, 1:, :3, 3]
            self.tip_local[ids] = maths.to_local(self.bases[ids], self.tips[ids]) if local is None else local
            return
        if self.checks:
            chain, local, self.points = self.chain_frames_fn(q.reshape(self.b, 6 * self.n), joints=True)
        else:
            chain, local = self.chain_frames_fn(q.reshape(self.b, 6 * self.n))
        if chain is not self._chain:  # (the single env's FK returns the same live view every time)
            self._chain, self.frames, self.bases = chain, chain[:, 1:], chain[:, :-1]
            self._chain_tips = chain[:, 1:, :3, 3]
            if local is None:  # (Pinocchio: the base frames' R and t for the world -> base transform below)
                self._base_rt = self.bases[:, None, :, :3, :3], self.bases[:, None, :, :3, 3]
        self.tips[...] = self._chain_tips
        self._fk_local = local is not None
        if self._fk_local:
            self.tip_local[...] = local
        elif self.local_subgoals:  # (world-frame sub-goals: transformed with them, in _frame_subgoals)
            maths.to_local(self.bases, self.tips, out=self.tip_local)

    def refresh(self) -> None:
        """Recompute everything derived from the angles and sub-goals after editing them in place."""
        self._kinematics(self.q)
        self._frame_subgoals()
        if self.checks:
            hazards.check(self, self.points, count=False)

    def _frame_subgoals(self, ids: Array | None = None) -> None:
        """Tips and sub-goals into the frames they are not held in; the errors (sub-goal - tip, goal - end effector);
        with ``ids``, of those arms only (their local tips already known).

        World-frame sub-goals go to the segments' base frames with the tips, in one transform (the two are
        adjacent in the record)."""
        if ids is not None:
            if self.subgoals:
                if self.local_subgoals:
                    self.subgoal_world[ids] = maths.to_world(self.bases[ids], self.subgoal_local[ids])
                else:
                    self.subgoal_local[ids] = maths.to_local(self.bases[ids], self.subgoal_world[ids])
                self.error[ids] = self.subgoal_local[ids] - self.tip_local[ids]
            self.goal_error[ids] = self.goal[ids] - self.tips[ids, -1]
            return
        subtract = np.subtract if self.xp is np else maths.subtract  # (numpy's ufunc itself on the hot path)
        if self.subgoals:
            if self.local_subgoals:
                self.subgoal_world[...] = maths.to_world(self.bases, self.subgoal_local)
            elif self._fk_local:
                maths.to_local(self.bases, self.subgoal_world, out=self.subgoal_local)
            else:  # no local tips from the FK (Pinocchio, numpy): R^T (p - t) of tips and sub-goals, in place
                (world, world_rows, rel, rel_rows, local_rows), (rot, trans) = self._numpy_buffers, self._base_rt
                self.record.take(self.tables["world"], axis=1, out=world)
                np.subtract(world_rows, trans, out=rel)
                np.matmul(rel_rows, rot, out=local_rows)
            subtract(self.subgoal_local, self.tip_local, out=self.error)
        subtract(self.goal, self._end_effector, out=self.goal_error)

    def sample_q(self, k: int, dof: int) -> Array:
        """(k, dof) joint angles uniform in the joint range (dof a multiple of 6)."""
        lo, hi = self.xp.tile(self.lower, (dof // 6,)), self.xp.tile(self.upper, (dof // 6,))
        return lo + self.uniform((k, dof)) * (hi - lo)

    def start_angles(self, k: int) -> Array:
        """(k, N, 6) initial joint angles: uniform within ``init_noise`` of straight, clipped to the range."""
        noise = self.cfg.init_noise
        return maths.clip(self.xp, (self.uniform((k, self.n, 6)) * 2.0 - 1.0) * noise, *self.limits)

    def end_effectors(self, q: Array) -> Array:
        """(k, 3) end-effector positions of the configurations ``q`` (k, 6N)."""
        return self.chain_frames_fn(q)[0][:, -1, :3, 3]

    def reset(self, ids: Array | None = None, goal: Array | None = None, q: Array | None = None,
              spheres: Array | None = None, failed: Array | None = None) -> None:
        """Start new episodes in rows ``ids`` (all rows when None); optional fixed goal (k, 3), angles (k, N, 6),
        obstacles (k, M, 4) in place of the random ones, failed joints (k, 6N) mask in place of the random ones."""
        xp, n = self.xp, self.n
        if ids is None:
            ids = xp.arange(self.b, device=self.device)
        k = ids.shape[0]
        if k == 0:
            return
        if q is None:
            q = self.start_angles(k)
        self.q_cmd[ids] = q
        self.q[ids] = q
        if self.backend is not None:
            self.backend.reset(q)
        goal_q = self.task.goal_angles(self, k) if goal is None else None
        rows = ids if k < self.b else None  # (some arms: the FK and frames of those only, their goals in one call)
        if goal is not None:
            self.goal[ids] = goal
        elif rows is None:
            self.goal[ids] = self.end_effectors(goal_q)
        self.steps[ids] = 0
        self.since_decision[ids] = 0
        self.decision[ids] = True
        self.coord_acc[ids] = 0.0
        self.subgoal_age[ids] = 0
        self.subgoal_streak[ids] = 0
        self.subgoal_met[ids] = False
        if self.random_subgoals:
            random_subgoals.reset(self, ids)
        self._kinematics(self.q, rows, None if rows is None else goal_q)
        if not self.random_subgoals:  # hold the pose until the coordinator speaks
            if self.local_subgoals:
                self.subgoal_local[ids] = maths.to_local(self.bases[ids], self.tips[ids])
            else:
                self.subgoal_world[ids] = self.tips[ids]
        self._frame_subgoals(rows)
        cfg = self.cfg
        if (spheres is not None or cfg.num_obstacles or self.obstacles_any or cfg.joint_failures or failed is not None
                or self.any_failed):  # (free space with no failures: nothing to do)
            points = goal_points = None  # (the start pose's link points: to place obstacles clear of them, and to
            if spheres is None and cfg.num_obstacles:  # check it; those of the goal's pose, first: live views)
                if goal_q is not None:
                    goal_points = self.xp.asarray(self.chain_frames_fn(goal_q, joints=True)[2], copy=True)
                points = self.chain_frames_fn(self.q[ids].reshape(k, 6 * n), joints=True)[2]
            if failed is None and not cfg.joint_failures:
                hazards.clear_failures(self, ids)
            hazards.reset(self, ids, points, spheres, failed, goal_points)
            if self.checks:  # (the new episodes' clearances and obstacle slots)
                if points is None:
                    points = self.chain_frames_fn(self.q[ids].reshape(k, 6 * n), joints=True)[2]
                hazards.check(self, points, count=False, rows=rows)
        if self.progress:
            self._measure_targets(rows)

    # ------------------------------------------------------------------ step
    def coordinator_subgoals(self, action: Array) -> Array:
        """Sub-goals (B, N, 3) from a continuous (B, N, 3) or discrete (B,) coordinator action: world-frame, or
        in every segment's base frame with ``subgoal_frame="base"`` (the continuous action is then given so)."""
        base = self.cfg.subgoal_frame == "base"
        if self.cfg.coordinator_action == "discrete":
            action = maths.discrete_subgoals(self.tips, self.directions[action], self.fractions, self.cfg.subgoal_step)
            if base:
                action = maths.to_local(self.bases, action)
        reach = self.segment_reach if base else self.reach
        return maths.clip(self.xp, action, -reach, reach)  # targets stay inside the reach box

    def _decided_subgoals(self, coordinator_action: Array | None) -> Array:
        """The sub-goals of a decision: the coordinator's action's, or the IK oracle's (``subgoal_source="ik"``)."""
        if self.oracle is not None:
            return oracle.subgoals(self, self.oracle)
        return self.coordinator_subgoals(coordinator_action)

    def _apply_subgoals(self, new: Array, arms: Array | None = None) -> None:
        """Hold the coordinator's new sub-goals (in the arms where the mask ``arms`` is set; all when None)."""
        held = self.subgoal_local if self.local_subgoals else self.subgoal_world
        held[...] = new if arms is None else self.xp.where(arms[:, None, None], new, held)
        if self.progress:
            self._frame_subgoals()
            self._measure_targets()

    def _advance(self, segment_actions: Array) -> tuple[Array, Array, Array, Array, Array]:
        """The step's physics and task maths once the sub-goals are set: joint commands (relative to the measured
        angles: on MuJoCo the pose lags the command, no wind-up; kinematic: q = q_cmd), the backend, FK, frames, then
        one distance and reward for every segment's sub-goal and, in the last column, the global goal. Returns the
        clipped actions, the (B,) unstable flags, and the (B, N + 1) distances, reached flags and rewards."""
        cfg = self.cfg
        action = maths.clip(self.xp, segment_actions, -1.0, 1.0)
        if self.failures_pending:
            hazards.activate(self)
        self.q_cmd = maths.joint_targets(self.xp, self.q, action, *self.limits, cfg.max_joint_step, cfg.action_mode)
        if self.any_failed:
            self.q_cmd = hazards.hold_failed(self, self.q_cmd)
        q, unstable = (self.q_cmd, self._false) if self.backend is None else self.backend.step(self.q_cmd)
        self.q[...] = q
        self._kinematics(q)
        self._frame_subgoals()
        if self.checks:
            hazards.check(self, self.points)
        dists = self.target_distances()
        reached = dists < cfg.goal_tolerance
        rewards = self._rewards(dists, reached, action)
        if self.progress:
            self.prev_dist = dists
        return action, unstable, dists, reached, rewards

    def _rewards(self, dists: Array, reached: Array, action: Array) -> Array:
        """(B, N + 1) rewards: the task's target terms for every sub-goal and the goal, then its segment terms added
        to the segments' columns."""
        log = self.reward_log if self.log_terms else None
        if self.checks:  # (per segment its own links, for the goal any link)
            collision = self.collision_row[:, -dists.shape[1]:]  # (every segment's, then the arm's for the goal)
            x = _tuple_new(terms.Inputs, (dists, reached, self.prev_dist, self.cfg.goal_tolerance, None, collision))
            rewards = terms.total(self.target_terms, x, None, log)
        else:  # (tuple.__new__: the hot path skips the named tuple's Python-level constructor)
            x = _tuple_new(terms.Inputs, (dists, reached, self.prev_dist, self.cfg.goal_tolerance, None, None))
            rewards = terms.total(self._free_terms, x, None, log)
        if self.segment_terms:
            n = self.n
            x = terms.Inputs(dists[:, :n], reached[:, :n], None, self.cfg.goal_tolerance, (action * action).mean(-1))
            segments = terms.total(self.segment_terms, x, rewards[:, :n], log)
            rewards = self.xp.concat([segments, rewards[:, n:]], axis=1)
        return rewards

    def _bookkeeping(self, steps, since, acc, decision, success, all_reached, g_reward, unstable, collision):
        """One step of an arm's episode and decision counters, for arrays (:meth:`step`) and Python values
        (:meth:`step_one`) alike: returns steps, steps since the decision, whether the coordinator decides next, its
        accumulated and paid reward (the global reward summed over its window, paid when the window closes), and
        the termination and truncation flags."""
        cfg = self.cfg
        steps = steps + 1
        terminated = self.task.terminated(success, collision)
        truncated = (steps >= cfg.max_cycles) | unstable
        if self.coordinated:
            since = since + 1
            decision = (since >= cfg.subgoal_period) | all_reached
        acc = acc + g_reward
        paid = acc * (decision | terminated | truncated)
        return steps, since, decision, acc - paid, paid, terminated, truncated

    def step(self, segment_actions: Array, coordinator_action: Array | None = None) -> StepResult:
        """Advance every arm one step. Actions are already validated; values are clipped to [-1, 1]."""
        xp, n = self.xp, self.n
        decided = self._false
        # (on numpy, skip the sub-goal update between decisions; a device array is never synchronised for that)
        if self.coordinated and (coordinator_action is not None or self.oracle is not None) and (
                xp is not np or self.decision.any()):
            decided = self.decision
            self._apply_subgoals(self._decided_subgoals(coordinator_action), decided)
            self.since_decision = self.since_decision * ~decided
        action, unstable, dists, reached, rewards = self._advance(segment_actions)
        collision = self.collision if self.checks else self._false
        clean = ~self.collided if self.checks else True
        dist, success, g_reward = dists[:, -1], self.task.success(reached[:, -1], clean), rewards[:, -1]
        sub_dist = sub_reached = s_reward = None
        if self.subgoals:
            sub_dist, sub_reached, s_reward = dists[:, :n], reached[:, :n], rewards[:, :n]
            if self.random_subgoals:
                random_subgoals.after_step(self, sub_reached)
        all_reached = sub_reached.all(-1) if self.coordinated else None
        (self.steps, self.since_decision, self.decision, self.coord_acc, c_reward, terminated,
         truncated) = self._bookkeeping(self.steps, self.since_decision, self.coord_acc, self.decision, success,
                                        all_reached, g_reward, unstable, collision)
        return StepResult(g_reward, s_reward, c_reward, dist, success, sub_dist, sub_reached, terminated, truncated,
                          unstable, decided, collision, self.min_clearance)

    @property
    def one_step_ok(self) -> bool:
        """Whether :meth:`step_one` serves this engine: one arm on numpy, coordinator sub-goals, no action costs."""
        return (self.xp is np and self.b == 1 and self.coordinated and not self.cfg.action_penalty
                and not self.cfg.hold_penalty)

    def step_one(self, segment_actions: Array, coordinator_action: Array | None = None) -> OneStep:
        """:meth:`step` of one arm on numpy (the single env's hot path, where small array operations on (1,) counters
        are a large part of a step): the same task maths and bookkeeping, the per-arm counters in Python scalars,
        written back in place. Only where :attr:`one_step_ok`; the tests hold it equal to :meth:`step`."""
        n = self.n
        since, decided = self.since_decision.item(0), False  # (item: a Python scalar in one call)
        if (coordinator_action is not None or self.oracle is not None) and self.decision.item(0):
            decided, since = True, 0
            self._apply_subgoals(self._decided_subgoals(coordinator_action))
        unstable, dists, reached, rewards = self._advance(segment_actions)[1:]
        (d,), (r,), (hit,) = dists.tolist(), rewards.tolist(), reached.tolist()
        collision, clearance = (bool(self.collision[0]), float(self.min_clearance[0])) if self.checks else (False, _INF)
        success = self.task.success(hit[n], not (self.checks and self.collided[0]))
        unstable = bool(unstable.item(0))
        steps, since, decision, acc, c_reward, terminated, truncated = self._bookkeeping(
            self.steps.item(0), since, self.coord_acc.item(0), True, success, all(hit[:n]), r[n], unstable, collision)
        self.steps[0], self.since_decision[0], self.decision[0], self.coord_acc[0] = steps, since, decision, acc
        return OneStep(r[:n], c_reward, r[n], d[n], success, d[:n], hit[:n], terminated, truncated, unstable, decided,
                       decision, collision, clearance, self.failed_joints)

    def target_distances(self) -> Array:
        """(B, N + 1): every tip to its sub-goal, then the end effector to the goal ((B, 1) without sub-goals)."""
        return maths.norm(self._errors)

    def _measure_targets(self, ids: Array | None = None) -> None:
        """The baseline of the next progress reward: distances to the targets as they are now (of arms ``ids``)."""
        if ids is None:
            self.prev_dist = self.target_distances()
        else:  # (a copy: prev_dist may be the distances the last step returned)
            self.prev_dist = self.xp.asarray(self.prev_dist, copy=True)
            self.prev_dist[ids] = maths.norm(self._errors[ids])

    # ------------------------------------------------------------------ views
    def _take(self, table: str) -> Array:
        """Columns ``table`` of the record (numpy's method: its function wrapper costs as much as the gather)."""
        if self.xp is np:
            return self.record.take(self.tables[table], axis=1)
        return self.xp.take(self.record, self.tables[table], axis=1)

    def _gather(self, table: str) -> Array:
        out = self._take(table)
        if out.dtype != self.obs_dtype:
            out = out.astype(self.obs_dtype) if self.xp is np else self.xp.astype(out, self.obs_dtype)
        return out

    def _coordinator_fields(self) -> None:
        rec, sl = self.record, self.layout.slices
        if self.xp is np and self.b == 1:  # (one arm: two item writes)
            rec[0, sl["acting"].start] = self.coordinated and self.decision.item(0)
            rec[0, sl["window"].start] = self.since_decision.item(0) * (1.0 / self.cfg.subgoal_period)
            return
        rec[:, sl["acting"].start] = self.decision if self.coordinated else self._false
        rec[:, sl["window"].start] = self.since_decision * (1.0 / self.cfg.subgoal_period)

    def segment_observations(self) -> Array:
        """(B, N, D) every segment's observation (layout: :class:`~segmented_arm_env.record.Record`)."""
        return self._gather("segment").reshape(self.b, self.n, -1)

    def coordinator_observations(self) -> Array:
        """(B, 6N + 8) the coordinator's observation."""
        self._coordinator_fields()
        return self._gather("coordinator")

    def observations(self) -> tuple[Array, Array]:
        """Both of the above from one gather (the single env's step)."""
        self._coordinator_fields()
        both = self._gather("both")
        cut = self.n * self.layout.segment.shape[1]
        return both[:, :cut].reshape(self.b, self.n, -1), both[:, cut:]

    def observations_one(self) -> tuple[np.ndarray, np.ndarray]:
        """Arm 0's (N, D) segment and (6N + 8,) coordinator observations, fresh float32 arrays (numpy: the single env's
        step, one gather from the record's row)."""
        self._coordinator_fields()
        both = self.record[0].take(self.tables["both"]).astype(self.obs_dtype)
        cut = self.n * self.layout.segment.shape[1]
        return both[:cut].reshape(self.n, -1), both[cut:]

    def states(self) -> Array:
        """(B, 12N + 4) the centralised state: a view of the record (copy it to keep it)."""
        self.record[:, self.layout.slices["progress"].start] = self.steps * (1.0 / self.cfg.max_cycles)
        return self.record[:, : self.layout.state_size]
