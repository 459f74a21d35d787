"""The attributes an :class:`~segmented_arm_env.engine.ArmEngine` holds, declared once: every mixin of the engine
(:mod:`.frames`, :mod:`.episodes`, :mod:`.subgoal_decisions`, :mod:`.stepping`, :mod:`.observations`) derives from
:class:`EngineState`, so what one of them reads and another writes is named here, with its shape and meaning.

Annotations only: nothing here exists at run time until :meth:`ArmEngine.__init__
<segmented_arm_env.engine.ArmEngine>` sets it (arrays of the engine's namespace ``xp``, dtype and device; B arms,
N segments).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..config import EnvConfig
from ..tasks import Task, Term
from .hazard_state import HazardState
from .record import Record

Array = Any


class EngineState:
    """What the engine's mixins share (set by :meth:`ArmEngine.__init__ <segmented_arm_env.engine.ArmEngine>`)."""

    # the configuration, the batch and the injected functions
    cfg: EnvConfig
    b: int  # arms in the batch
    n: int  # segments per arm
    xp: Any  # the array namespace: numpy (single envs) or torch (array_api_compat, the batch)
    dtype: Any
    device: Any
    obs_dtype: Any  # float32: observations and states
    chain_frames_fn: Callable  # (K, 6N) -> the chain (K, N + 1, 4, 4), local tips (K, N, 3) or None[, link points]
    segment_frames_fn: Callable  # (M, 6) -> (M, 4, 4) tips of a lone segment
    uniform: Callable  # shape -> U[0, 1) draws (the env's generator)
    backend: Any  # None (kinematic: the angles follow the commands), or reset(q) / step(q_cmd) -> (q, unstable)
    oracle: Any  # the whole-chain IK (subgoal_source="ik"), else None
    # what the configuration decides once
    subgoals: bool  # sub-goal maths at all (False: the flat view)
    random_subgoals: bool  # subgoal_source="random": the local task's sub-goals
    coordinated: bool  # sub-goals set at decisions (by the coordinator or the oracle)
    local_subgoals: bool  # sub-goals held in each segment's base frame (else in the world frame)
    progress: bool  # reward_mode="progress": the rewards need the distances of the step before
    one_step_ok: bool  # Stepping.step_one serves this engine (one arm on numpy, coordinator sub-goals, ...)
    # the task and its reward terms
    task: Task
    target_terms: tuple[Term, ...]  # on every sub-goal and the goal
    segment_terms: tuple[Term, ...]  # on the segments' rewards only
    _free_terms: tuple[Term, ...]  # target_terms without the collision term (while nothing is checked)
    log_terms: bool
    reward_log: dict  # name -> the last step's scaled term (with log_terms)
    # constants of the arm
    lower: Array  # (6,) joint limits
    upper: Array
    limits: tuple  # the per-step clamp's bounds (Python floats when every joint has the same range)
    q_centre: Array  # (6,) the middle of each joint's range, and its half-width (limit_penalty)
    q_half: Array
    reach: float  # the arm's reach (m)
    segment_reach: float  # one segment's reach
    directions: Array  # (7, 3) the discrete coordinator's directions
    fractions: Array  # (N,) (i + 1) / N: each tip's share of a discrete displacement
    # the record and its views (rebuilt on load: they share its memory)
    layout: Record
    tables: dict  # name -> the record's columns gathered for an observation
    record: Array  # (B, K) every per-arm quantity
    q: Array  # (B, N, 6) joint angles
    tips: Array  # (B, N, 3) every segment tip, world frame
    goal: Array  # (B, 3) the global goal, world frame
    subgoal_world: Array  # (B, N, 3) the sub-goals, world frame
    subgoal_local: Array  # (B, N, 3) ... each in its segment's base frame
    tip_local: Array  # (B, N, 3) every tip in its segment's base frame
    error: Array  # (B, N, 3) sub-goal - tip, base frame
    goal_error: Array  # (B, 3) goal - end effector
    _errors: Array  # (B, N + 1, 3) the errors, then the goal error ((B, 1, 3) without sub-goals)
    _both_local: Array  # (B, 2, N, 3) local tips and sub-goals (adjacent in the record)
    _end_effector: Array  # (B, 3) the last tip
    _numpy_buffers: tuple  # numpy: scratch of the world -> base frame transform
    # frames (Frames._kinematics)
    _chain: Array | None  # (B, N + 1, 4, 4) or its (.., 3, 4) top rows: the base, then every tip
    frames: Array  # (B, N, ...) every segment's tip frame
    bases: Array  # (B, N, ...) every segment's base frame
    _chain_tips: Array
    _base_rt: tuple  # numpy: the base frames' R and t
    _fk_local: bool  # the FK gave the local tips
    points: Array  # (B, 6N + 1, 3) the link points (while collisions are checked)
    # joint commands and per-arm counters
    q_cmd: Array  # (B, N, 6) the commanded angles
    _overdrive: Array  # (B, N) overdrive_penalty: what the joints could not follow
    steps: Array  # (B,) int: steps in the episode
    since_decision: Array  # (B,) int: steps since the coordinator's last decision
    decision: Array  # (B,) bool: the coordinator's next action takes effect
    coord_acc: Array  # (B,) the global reward accumulated over the coordinator's window
    prev_dist: Array  # (B, N + 1) the distances of the step before (progress rewards)
    subgoal_age: Array  # (B, N) int: steps since each random sub-goal was drawn
    subgoal_hits: Array  # (B, N) int: random sub-goals reached (cumulative)
    subgoal_misses: Array  # (B, N) int: ... timed out unreached
    subgoal_streak: Array  # (B, N) int: consecutive steps within tolerance
    subgoal_met: Array  # (B, N) bool: the current sub-goal was reached at least once
    _false: Array  # (B,) bool, never written: "no arm"
    _clip: Callable  # the namespace's clamp
    _window_columns: tuple  # the record columns of the coordinator's acting flag and window, 1 / subgoal_period
    _both_one: tuple  # arm 0's observation gather (numpy, one arm)
    # obstacles, failures and collisions (written by :mod:`.hazards` only)
    hazards: HazardState
