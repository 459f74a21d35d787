"""One engine step: joint commands, the backend, FK, the task's reward terms, then one bookkeeping helper (episode and
decision counters, the coordinator's window credit) shared by the batched :meth:`Stepping.step` and the single arm's
:meth:`Stepping.step_one` (a mixin of :class:`~segmented_arm_env.engine.ArmEngine`), and their outcomes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .. import maths
from ..tasks import base as terms
from ..tasks import local as random_subgoals
from . import hazards
from .state import EngineState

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

    def first(self, engine) -> OneStep:
        """Arm 0's outcome in Python values (what the single envs report)."""
        sub_d, sub_r, s_reward = ([], [], []) if self.subgoal_distance is None else (
            self.subgoal_distance[0].tolist(), self.subgoal_reached[0].tolist(), self.segment_reward[0].tolist())
        return OneStep(s_reward, float(self.coordinator_reward[0]), float(self.global_reward[0]),
                       float(self.distance[0]), bool(self.success[0]), sub_d, sub_r, bool(self.terminated[0]),
                       bool(self.truncated[0]), bool(self.unstable[0]), bool(self.decided[0]),
                       engine.coordinated and bool(engine.decision[0]), bool(self.collision[0]),
                       float(self.min_clearance[0]), engine.hazards.failed_joints)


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



class Stepping(EngineState):
    """The step of an :class:`~segmented_arm_env.engine.ArmEngine`."""

    def _advance(self, segment_actions: Array) -> tuple[Array, Array, Array, Array, Array]:
        """The step's physics and task maths once the sub-goals are set: joint commands (relative to the measured
        angles: on MuJoCo the pose lags the command, no wind-up; kinematic: q = q_cmd), the backend, FK, frames, then
        one distance and reward for every segment's sub-goal and, in the last column, the global goal. Returns the
        clipped actions, the (B,) unstable flags, and the (B, N + 1) distances, reached flags and rewards."""
        cfg, hz = self.cfg, self.hazards
        action = self._clip(segment_actions, -1.0, 1.0)
        if hz.failures_pending:
            hazards.activate(self)
        self.q_cmd = maths.joint_targets(self.xp, self.q, action, *self.limits, cfg.max_joint_step, cfg.action_mode)
        if cfg.overdrive_penalty:  # (what the joints cannot follow: the command beyond [-1, 1] or into a limit)
            moved = (self.q_cmd - self.q) / cfg.max_joint_step if cfg.action_mode == "delta" else action
            self._overdrive = ((segment_actions - moved) ** 2).mean(-1)
        if hz.any_failed:
            self.q_cmd = hazards.hold_failed(self, self.q_cmd)
        q, unstable = (self.q_cmd, self._false) if self.backend is None else self.backend.step(self.q_cmd)
        self.q[...] = q
        self._kinematics(q)
        self._frame_subgoals()
        if hz.checks:
            hazards.check(self, self.points)
        dists = maths.norm(self._errors)  # (target_distances)
        reached = dists < cfg.goal_tolerance
        rewards = self._rewards(dists, reached, action)
        if self.progress:
            self.prev_dist = dists
        return action, unstable, dists, reached, rewards

    def _rewards(self, dists: Array, reached: Array, action: Array) -> Array:
        """(B, N + 1) rewards: the task's target terms for every sub-goal and the goal, then its segment terms added
        to the segments' columns."""
        log, hz = self.reward_log if self.log_terms else None, self.hazards
        if hz.checks:  # (per segment its own links, for the goal any link)
            collision = hz.collision_row[:, -dists.shape[1]:]  # (every segment's, then the arm's for the goal)
            x = _tuple_new(terms.Inputs, (dists, reached, self.prev_dist, self.cfg.goal_tolerance, None, collision))
            rewards = terms.total(self.target_terms, x, None, log)
        else:  # (tuple.__new__: the hot path skips the named tuple's Python-level constructor)
            x = _tuple_new(terms.Inputs, (dists, reached, self.prev_dist, self.cfg.goal_tolerance, None, None))
            rewards = terms.total(self._free_terms, x, None, log)
        if self.segment_terms:
            n = self.n
            joints = (self.q - self.q_centre) / self.q_half if self.cfg.limit_penalty else None
            overdrive = self._overdrive if self.cfg.overdrive_penalty else None
            x = terms.Inputs(dists[:, :n], reached[:, :n], None, self.cfg.goal_tolerance, (action * action).mean(-1),
                             None, joints, overdrive)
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
        hz = self.hazards
        collision = hz.collision if hz.checks else self._false
        clean = ~hz.collided if hz.checks else True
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
                          unstable, decided, collision, hz.min_clearance)

    def step_one(self, segment_actions: Array, coordinator_action: Array | None = None) -> OneStep:
        """:meth:`step` of one arm on numpy (the single env's hot path, where small array operations on (1,) counters
        are a large part of a step): the same task maths and bookkeeping, the per-arm counters in Python scalars,
        written back in place. Only where :attr:`one_step_ok` (one arm on numpy, coordinator sub-goals, no segment
        reward terms); the tests hold it equal to :meth:`step`."""
        n = self.n
        since, decided = self.since_decision.item(0), False  # (item: a Python scalar in one call)
        if (coordinator_action is not None or self.oracle is not None) and self.decision.item(0):
            decided, since = True, 0
            self._apply_subgoals(self._decided_subgoals(coordinator_action))
        _, unstable, dists, reached, rewards = self._advance(segment_actions)
        (d,), (r,), (hit,) = dists.tolist(), rewards.tolist(), reached.tolist()
        hz = self.hazards
        collision, clearance = (bool(hz.collision[0]), float(hz.min_clearance[0])) if hz.checks else (False, _INF)
        success = self.task.success(hit[n], not (hz.checks and hz.collided[0]))
        unstable = bool(unstable.item(0))
        steps, since, decision, acc, c_reward, terminated, truncated = self._bookkeeping(
            self.steps.item(0), since, self.coord_acc.item(0), True, success, all(hit[:n]), r[n], unstable, collision)
        self.steps[0], self.since_decision[0], self.decision[0], self.coord_acc[0] = steps, since, decision, acc
        return _tuple_new(OneStep, (r[:n], c_reward, r[n], d[n], success, d[:n], hit[:n], terminated, truncated,
                                    unstable, decided, decision, collision, clearance, hz.failed_joints))
