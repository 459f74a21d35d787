"""B arms stepped together: numpy for the single envs, torch for the batch.

The PettingZoo, Gymnasium and rsl-rl views all drive an :class:`ArmEngine`; it owns the episode state (joint
angles, goals, sub-goals, counters) in one record (:mod:`.record`). Its jobs live in one module each, as mixins:
FK and frames (:mod:`.frames`), resets (:mod:`.episodes`), sub-goals at decisions (:mod:`.subgoal_decisions`), the
step and its bookkeeping (:mod:`.stepping`), observation gathers and named fields (:mod:`.observations`); the task
(:mod:`..tasks`) supplies the reward terms, success, termination and goal sampling, a backend the physics.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .. import maths
from ..config import EnvConfig
from ..robot.kinematics import ArmKinematics
from ..tasks import base as terms
from ..tasks import task_class
from .episodes import Episodes
from .frames import Frames
from .hazard_state import HazardState
from .observations import ArmFields, Gathers
from .record import Shape, record_layout
from .stepping import OneStep, Stepping, StepResult
from .subgoal_decisions import SubgoalDecisions

Array = Any


def _hazard(name: str) -> property:
    """The engine's attribute ``name``: the field of :attr:`ArmEngine.hazards` of that name, read and written there."""
    def get(self):
        return getattr(self.hazards, name)

    def put(self, value) -> None:
        setattr(self.hazards, name, value)

    return property(get, put, doc=f"``hazards.{name}`` (:class:`~segmented_arm_env.engine.hazard_state.HazardState`)")


class ArmEngine(Frames, Episodes, SubgoalDecisions, Stepping, Gathers):
    """B arms of one :class:`EnvConfig`, stepped together.

    ``chain_frames(q)`` maps (K, 6N) joint angles to the chain (K, N + 1, 4, 4): the arm base (identity), then
    every segment tip, so segment i's base frame is entry i and its tip entry i + 1 (only the top rows ``[R | t]``
    are read: a (K, N + 1, 3, 4) view will do, even one the next call overwrites); and every tip in its own
    segment's base frame (K, N, 3), or None (numpy only) when the engine is to compute them;
    ``segment_frames(q)`` maps (M, 6) to (M, 4, 4) tips of a lone segment; ``uniform(shape)`` draws U[0, 1);
    ``backend`` (None: kinematic, the angles follow the commands) has ``reset(q)`` and ``step(q_cmd) -> (q,
    unstable)``. ``subgoals=False`` skips the sub-goal maths (the flat view). With ``log_terms`` set, every step
    leaves each scaled reward term in :attr:`reward_log` (name -> array).

    Its attributes are declared in :class:`~segmented_arm_env.engine.state.EngineState`; the obstacle, failure and
    collision state is one :class:`~segmented_arm_env.engine.hazard_state.HazardState`, :attr:`hazards`, of which the
    fields scripts and tests read most (the episode's obstacles, this step's collisions and clearances, whether
    anything is checked) are also attributes of the engine.
    """

    spheres, sphere_present, geom_spheres = _hazard("spheres"), _hazard("sphere_present"), _hazard("geom_spheres")
    collision, collision_row, min_clearance = _hazard("collision"), _hazard("collision_row"), _hazard("min_clearance")
    collided, checks, fused, fail_at = _hazard("collided"), _hazard("checks"), _hazard("fused"), _hazard("fail_at")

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
        self.q_centre, self.q_half = (self.upper + self.lower) / 2, (self.upper - self.lower) / 2  # (limit_penalty)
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
        self.hazards = HazardState.create(self)  # obstacles, failures, collisions (bound to the record next)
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
        # (the hot path's constants: the clamp, the coordinator's record columns, arm 0's observation gather)
        self._clip = maths.clip_of(xp)
        sl = self.layout.slices
        self._window_columns = (sl["acting"].start, sl["window"].start, 1.0 / config.subgoal_period)
        self._both_one = (self.tables["both"], n * self.layout.segment.shape[1], (n, self.layout.segment.shape[1]))
        # whether step_one serves this engine: one arm on numpy, coordinator sub-goals, no segment reward terms
        self.one_step_ok = xp is np and b == 1 and self.coordinated and not self.segment_terms
        self._chain = None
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
        self.hazards.bind(self)
        if self.xp is np:  # scratch for the world -> base frame transform (rows: (B, 2, N, 1, 3) views)
            rel = np.empty((self.b, 2, n, 3))
            world = np.empty((self.b, 6 * n))  # (and its (B, 2, N, 3) view: no reshape per step)
            self._numpy_buffers = (world, world.reshape(rel.shape), rel, rel[..., None, :],
                                   self._both_local[..., None, :])
        self._end_effector = self.tips[:, -1]

    def asarray(self, x, dtype=None) -> Array:
        return self.xp.asarray(x, dtype=dtype or self.dtype, device=self.device)

    def __getstate__(self):  # the views are rebuilt on load, so they keep sharing the record's memory
        return {k: v for k, v in self.__dict__.items() if k not in ("xp", *self._view_names)}

    _view_names = ("q", "tips", "goal", "subgoal_world", "subgoal_local", "tip_local", "error", "goal_error",
                   "_errors", "_both_local", "frames", "bases", "_chain", "_chain_tips", "_base_rt",
                   "_numpy_buffers", "_end_effector")

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.xp = maths.namespace(self.record)
        self._chain = None
        self._views()
        self._kinematics(self.q)


__all__ = ["ArmEngine", "ArmFields", "OneStep", "StepResult"]
