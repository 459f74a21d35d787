"""Observation and state layouts, declared once as named fields; the engine's record, gathers and spaces derive
from them.

The engine keeps every per-arm quantity in one flat record (:class:`Record`, (B, K)): the centralised state is a
slice of it and every observation one gather of its columns, which on numpy costs one call instead of a dozen
small ones. Each observation is a tuple of :class:`Field` (name, size, bounds, source column), so the spaces,
the agents' decoding (:func:`field_slices`) and the README's tables all read the same declaration.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

Array = Any


class Field(NamedTuple):
    """One named field of an observation: ``size`` values (times N when ``per_segment``) within ``bound`` (a key of
    :func:`bounds`), gathered from the record column ``source`` (default: the field's own name)."""

    name: str
    size: int
    bound: str
    doc: str
    source: str | None = None
    per_segment: bool = False


SEGMENT = (
    Field("q", 6, "joint", "joint angles", "q"),
    Field("tip", 3, "local_point", "tip position, in the segment's base frame", "tip_local"),
    Field("subgoal", 3, "local_subgoal", "sub-goal, in the segment's base frame", "subgoal_local"),
    Field("error", 3, "local_error", "sub-goal - tip, in the segment's base frame", "error"),
)
"""A segment's own fields; ``2 * neighbor_depth`` neighbour slots (:data:`SLOT`) follow."""
SLOT = (
    Field("present", 1, "unit", "1 if the neighbour exists, else the slot is all zeros", "one"),
    Field("q", 6, "joint", "the neighbour's joint angles", "q"),
    Field("error", 3, "local_error", "the neighbour's sub-goal - tip, in its own base frame", "error"),
)
"""A neighbour slot, in kinematic order i-depth .. i-1, i+1 .. i+depth (the neighbour's frame relative to this one
is a function of the angles in the observation, so nothing is lost by leaving its error in its own frame)."""
COORDINATOR = (
    Field("tips", 3, "reach", "every segment tip, world frame", "tips", True),
    Field("end_effector", 3, "reach", "the last tip, world frame", "tips"),
    Field("goal", 3, "reach", "the global goal, world frame"),
    Field("subgoals", 3, "subgoal_world", "the current sub-goals, world frame", "subgoal_world", True),
    Field("acting", 1, "unit", "1 when this step's coordinator action takes effect"),
    Field("window", 1, "unit", "steps since the last decision / subgoal_period"),
)
STATE = (
    Field("q", 6, "joint", "joint angles, segment-major", per_segment=True),
    Field("tips", 3, "reach", "every segment tip, world frame", per_segment=True),
    Field("goal", 3, "reach", "the global goal, world frame"),
    Field("subgoals", 3, "subgoal_world", "the current sub-goals, world frame", "subgoal_world", True),
    Field("progress", 1, "unit", "steps / max_cycles"),
)
"""``state()``: a prefix of the record (q, tips and goal first, as centralised critics expect)."""
OBSTACLE_SLOT = (
    Field("present", 1, "unit", "1 if the slot holds an obstacle", "seg_obstacles"),
    Field("centre", 3, "free", "the obstacle's centre, in the segment's base frame", "seg_obstacles"),
    Field("radius", 1, "positive", "its radius (m)", "seg_obstacles"),
    Field("clearance", 1, "free", "its surface to the segment's nearest link surface (m)", "seg_obstacles"),
)
"""An obstacle slot of a segment (``obstacle_slots`` of them, nearest first, zeros when absent), after its
neighbour slots."""
HEALTH = (Field("health", 6, "unit", "its joints' health flags: 1 healthy, 0 failed", "health"),)
"""With ``observe_failures``, the last field of a segment's observation."""
COORDINATOR_OBSTACLE = (
    Field("present", 1, "unit", "1 if the slot holds an obstacle", "obstacle_present"),
    Field("centre", 3, "free", "the obstacle's centre, world frame", "obstacles"),
    Field("radius", 1, "positive", "its radius (m)", "obstacles"),
)
"""An obstacle slot of the coordinator (``max_obstacles`` of them when the env has obstacle slots)."""
STATE_OBSTACLE = (Field("obstacle", 4, "free", "x, y, z, r (world frame; zeros when absent)", "obstacles"),)
STATE_HEALTH = (Field("health", 6, "unit", "every joint's health flag (1 healthy, 0 failed)", "health", True),)
"""``state()`` appends ``max_obstacles`` :data:`STATE_OBSTACLE` slots when the env has obstacle slots, then
:data:`STATE_HEALTH` when ``joint_failures > 0`` or ``observe_failures``."""
FLAT = (
    Field("q", 6, "joint", "joint angles, segment-major", per_segment=True),
    Field("tips", 3, "reach", "every segment tip, world frame", per_segment=True),
)
"""The Gymnasium env's ``observation`` (its ``achieved_goal`` is the end effector, ``desired_goal`` the goal)."""
FLAT_VEC = (*FLAT, Field("goal", 3, "reach", "the global goal, world frame"),
            Field("goal_error", 3, "free", "goal - end effector, world frame"))
"""``FlatArmVecEnv``'s observation."""

SEGMENT_FIELDS = {}
_start = 0
for _f in SEGMENT:
    SEGMENT_FIELDS[_f.name] = slice(_start, _start + _f.size)
    _start += _f.size
SEGMENT_CORE = _start  # the segment's own fields; the neighbour slots follow
SLOT_SIZE = sum(f.size for f in SLOT)
SEGMENT_LAYOUT = ",".join(SEGMENT_FIELDS)  # recorded in local-policy checkpoints: what their inputs mean


def size(fields: tuple[Field, ...], num_segments: int) -> int:
    return sum(f.size * (num_segments if f.per_segment else 1) for f in fields)


def field_slices(fields: tuple[Field, ...], num_segments: int) -> dict[str, slice]:
    """Where each field sits in a flat observation of N segments (how agents decode observations by name)."""
    out, start = {}, 0
    for f in fields:
        k = f.size * (num_segments if f.per_segment else 1)
        out[f.name] = slice(start, start + k)
        start += k
    return out


class Shape(NamedTuple):
    """What sizes an env's observations: N, the neighbour depth, each segment's obstacle slots, the coordinator's
    and the state's obstacle slots, whether the state carries health flags, and whether the segments do."""

    num_segments: int
    depth: int = 1
    obstacle_slots: int = 0
    max_obstacles: int = 0
    health: bool = False
    observe_health: bool = False

    @classmethod
    def of(cls, cfg) -> Shape:
        """The shape of an :class:`~segmented_arm_env.config.EnvConfig` (observed health implies health in the
        state)."""
        slots = cfg.obstacle_slots_exist
        return cls(cfg.num_segments, cfg.neighbor_depth, cfg.obstacle_slots if slots else 0,
                   cfg.max_obstacles if slots else 0, cfg.health_in_state, cfg.observe_failures)

    def segment(self) -> tuple[tuple[tuple[Field, ...], int], ...]:
        """A segment's observation as (fields, repeats) groups."""
        return ((SEGMENT, 1), (SLOT, 2 * self.depth), (OBSTACLE_SLOT, self.obstacle_slots),
                (HEALTH, int(self.observe_health)))

    def coordinator(self) -> tuple[tuple[tuple[Field, ...], int], ...]:
        return (COORDINATOR, 1), (COORDINATOR_OBSTACLE, self.max_obstacles)

    def state(self) -> tuple[tuple[tuple[Field, ...], int], ...]:
        return (STATE, 1), (STATE_OBSTACLE, self.max_obstacles), (STATE_HEALTH, int(self.health))

    def flat(self, vec: bool = False) -> tuple[tuple[tuple[Field, ...], int], ...]:
        """The Gymnasium env's ``observation`` (``vec``: ``FlatArmVecEnv``'s): its fields, then the obstacle slots and
        health flags the state has."""
        return (FLAT_VEC if vec else FLAT, 1), (COORDINATOR_OBSTACLE, self.max_obstacles), \
            (STATE_HEALTH, int(self.health))


def _groups_size(groups, num_segments: int) -> int:
    return sum(size(fields, num_segments) * k for fields, k in groups)


def segment_obs_size(neighbor_depth: int, obstacle_slots: int = 0, observe_health: bool = False) -> int:
    return _groups_size(Shape(1, neighbor_depth, obstacle_slots, 0, False, observe_health).segment(), 1)


def coordinator_obs_size(num_segments: int, max_obstacles: int = 0) -> int:
    return _groups_size(Shape(num_segments, max_obstacles=max_obstacles).coordinator(), num_segments)


def state_size(num_segments: int, max_obstacles: int = 0, health: bool = False) -> int:
    return _groups_size(Shape(num_segments, max_obstacles=max_obstacles, health=health).state(), num_segments)


def bounds(arm, subgoal_frame: str = "world", local_subgoals: bool = False) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(low, high) per bound name: joint angles (the range, 0.5 rad of slack), world points within the reach,
    world sub-goals (with ``subgoal_frame="base"`` held in the base frames: a box of one segment's reach around each
    base, so within N - 1 segment reaches + sqrt 3 of one), a segment's tip in its base frame (within one segment's
    reach), its sub-goal and error there, unit flags, positive and unbounded values.

    A segment's sub-goal and error: where the sub-goals are held in the base frames (``local_subgoals``: random, IK
    or base-frame ones) one segment's reach (twice for the error), the same for every N; a world-frame sub-goal seen
    from a moving base is within sqrt 3 world reaches (its box) + N - 1 segment reaches (the base) of it, a bound that
    grows with N (the spaces' shapes do not)."""
    seg, r = arm.segment, float(arm.reach)
    s = float(seg.reach) * (1.0 + 1e-6)  # (float32 rounding of a tip at full stretch stays inside)
    g = r + (np.sqrt(3.0) - 1.0) * seg.reach if subgoal_frame == "base" else r
    w = s if local_subgoals else (np.sqrt(3.0) * r + (arm.num_segments - 1) * seg.reach) * (1.0 + 1e-6)
    inf = (np.array([-np.inf]), np.array([np.inf]))
    return {"joint": (seg.lower - 0.5, seg.upper + 0.5), "reach": (np.array([-r]), np.array([r])),
            "subgoal_world": (np.array([-g]), np.array([g])), "unit": (np.zeros(1), np.ones(1)),
            "local_point": (np.array([-s]), np.array([s])), "local_subgoal": (np.array([-w]), np.array([w])),
            "local_error": (np.array([-(w + s)]), np.array([w + s])),
            "positive": (np.zeros(1), np.array([np.inf])), "free": inf}


def box(fields: tuple[Field, ...], num_segments: int, limits: dict, repeat: int = 1) -> spaces.Box:
    """The float32 ``Box`` of ``fields`` (the whole tuple ``repeat`` times), bounds from :func:`bounds`."""
    lo, hi = [], []
    for f in fields:
        k = f.size * (num_segments if f.per_segment else 1)
        a, b = limits[f.bound]
        lo.append(np.resize(a, k))
        hi.append(np.resize(b, k))
    lo, hi = np.tile(np.concatenate(lo), repeat), np.tile(np.concatenate(hi), repeat)
    return spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)


def space(groups, num_segments: int, limits: dict) -> spaces.Box:
    """The float32 ``Box`` of an observation's (fields, repeats) groups (a :class:`Shape`'s)."""
    boxes = [box(fields, num_segments, limits, k) for fields, k in groups if k]
    return spaces.Box(np.concatenate([b.low for b in boxes]), np.concatenate([b.high for b in boxes]),
                      dtype=np.float32)


def neighbour_tables(num_segments: int, depth: int) -> tuple[list[int], list[float]]:
    """Per slot (N * 2 * depth, kinematic order: i-depth .. i-1, i+1 .. i+depth): neighbour index, presence."""
    index, present = [], []
    for i in range(num_segments):
        for off in [*range(-depth, 0), *range(1, depth + 1)]:
            j = i + off
            ok = 0 <= j < num_segments
            index.append(j if ok else i)
            present.append(1.0 if ok else 0.0)
    return index, present


class Record:
    """Where every per-arm quantity sits in the engine's flat record (B, K), and the observations as index tables.

    The record starts with the centralised state (:data:`STATE`), so ``state()`` is a slice of it; then every
    segment's tip, sub-goal and error = sub-goal - tip in its own base frame (3N each), the end effector's error to
    the goal (3, right after the segments' errors: one norm gives every distance), the coordinator's acting flag
    and window progress, and the constants 0 and 1. A segment's observation (:attr:`segment`, (N, D): :data:`SEGMENT`
    then the :data:`SLOT` s, zeros when absent) and the coordinator's (:attr:`coordinator`: :data:`COORDINATOR`) are
    each one gather from the record.
    """

    def __init__(self, shape: Shape):
        self.shape = shape
        n, depth, slots, m = shape[:4]
        self.n = n
        sizes = {"q": 6 * n, "tips": 3 * n, "goal": 3, "subgoal_world": 3 * n, "progress": 1,
                 "obstacles": 4 * m, "health": 6 * n * shape.health, "tip_local": 3 * n, "subgoal_local": 3 * n,
                 "error": 3 * n, "goal_error": 3, "acting": 1, "window": 1, "obstacle_present": m,
                 "seg_obstacles": n * slots * 6, "zero": 1, "one": 1}
        self.slices, start = {}, 0
        for name, k in sizes.items():
            self.slices[name] = slice(start, start + k)
            start += k
        self.size, self.state_size = start, self.slices["health"].stop
        assert self.state_size == _groups_size(shape.state(), n)
        self.distances = slice(self.slices["error"].start, self.slices["goal_error"].stop)  # (N + 1) x 3
        zero = start - 2
        index, present = neighbour_tables(n, depth)
        s = 2 * depth
        rows = []
        for i in range(n):
            row = [c for f in SEGMENT for c in self._at(self.source(f), f.size * i, f.size)]
            for j, ok in zip(index[i * s : (i + 1) * s], present[i * s : (i + 1) * s], strict=True):
                row += [c for f in SLOT for c in self._at(self.source(f), f.size * j, f.size)] if ok \
                    else [zero] * SLOT_SIZE
            row += self._at("seg_obstacles", 6 * slots * i, 6 * slots)
            if shape.observe_health:
                row += self._at("health", 6 * i, 6)
            rows.append(row)
        self.segment = np.array(rows, dtype=np.int64).reshape(n, _groups_size(shape.segment(), 1))
        obstacles = [c for k in range(m) for c in (*self._at("obstacle_present", k, 1),
                                                    *self._at("obstacles", 4 * k, 4))]
        health = list(self._at("health", 0, 6 * n * shape.health))
        self.coordinator = np.array([c for f in COORDINATOR for c in self._columns(f)] + obstacles, dtype=np.int64)
        self.flat_obs = np.array([c for f in FLAT for c in self._columns(f)] + obstacles + health, dtype=np.int64)
        self.flat = np.array([c for f in FLAT_VEC for c in self._columns(f)] + obstacles + health, dtype=np.int64)
        assert self.coordinator.shape[0] == _groups_size(shape.coordinator(), n)
        assert self.flat.shape[0] == _groups_size(shape.flat(True), n)

    @staticmethod
    def source(f: Field) -> str:
        return f.source or f.name

    def _columns(self, f: Field) -> range:
        """The record columns of a field that is not per segment-row: whole (per_segment) or the last item."""
        whole = self.slices[self.source(f)]
        k = f.size * (self.n if f.per_segment else 1)
        return range(whole.stop - k, whole.stop)

    def _at(self, name: str, offset: int, k: int) -> range:
        if name == "one":  # (the constant: a presence flag)
            return range(self.size - 1, self.size)
        start = self.slices[name].start + offset
        return range(start, start + k)

    def empty(self, xp, batch: int, dtype, device) -> Array:
        """A zeroed record for ``batch`` arms, its constants set."""
        out = xp.zeros((batch, self.size), dtype=dtype, device=device)
        out[:, -1] = 1.0
        return out

    def view(self, record: Array, name: str, *shape: int) -> Array:
        """The field ``name`` of ``record`` as a (B, *shape) view sharing its memory."""
        return record[:, self.slices[name]].reshape(record.shape[0], *shape)


@functools.cache
def record_layout(num_segments: int, depth: int = 1, *shape) -> Record:
    """The (shared, read-only) :class:`Record` of a :class:`Shape` (N segments, a neighbour depth, ...)."""
    return Record(Shape(num_segments, depth, *shape))


def segment_observations(q: Array, tip_local: Array, sub_local: Array, depth: int) -> Array:
    """(N, D) float32 observations of one arm's segments from their joint angles (N, 6), tips and sub-goals (N, 3)
    in their own base frames (the layout of :class:`Record` with no obstacle or health fields; for code that
    rewrites observations outside an env)."""
    n = q.shape[0]
    rec = record_layout(n, depth)
    row = rec.empty(np, 1, np.float64, "cpu")
    for name, value in (("q", q), ("tip_local", tip_local), ("subgoal_local", sub_local),
                        ("error", sub_local - tip_local)):
        rec.view(row, name, n, value.shape[-1])[0] = value
    return row[0].take(rec.segment).astype(np.float32)
