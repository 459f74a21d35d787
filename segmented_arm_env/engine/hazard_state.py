"""The obstacle, failure and collision state of the engine's B arms, one object (:class:`HazardState`, the engine's
:attr:`~segmented_arm_env.engine.ArmEngine.hazards`); :mod:`.hazards` fills it in at resets and steps."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..robot import geometry

Array = Any


@dataclass(eq=False)
class HazardState:
    """The obstacle, failure and collision state of B arms: what :attr:`ArmEngine.hazards
    <segmented_arm_env.engine.ArmEngine>` holds, written by :mod:`.hazards` only (arrays of B rows, the engine's
    namespace and dtype).

    ``spheres``, ``sphere_present`` and ``seg_obstacles`` are views of the engine's record when it has obstacle
    slots, ``health`` when its state has health flags (:meth:`bind`); the others are arrays of their own.
    """

    # obstacles
    fixed_obstacles: Array  # (F, 4) ArmSpec.obstacles: x, y, z, r, in every episode
    spheres: Array | None  # (B, M, 4) the episode's obstacles, fixed first (zeros when absent)
    sphere_present: Array | None  # (B, M) 1 where a slot holds an obstacle
    geom_spheres: Array  # (B, M, 4) the spheres the checks see: absent ones have radius -inf (clearance +inf)
    seg_obstacles: Array | None  # (B, N, obstacle_slots, 6) every segment's nearest obstacles (record view; None:
    # no slots)
    obstacles_any: bool  # an obstacle in some arm (fixed ones, or the last resets')
    # joint failures
    health: Array | None  # (B, 6N) 1 healthy, 0 failed
    frozen: Array  # (B, 6N) the angle each failed joint holds
    fail_pending: Array  # (B, 6N) bool: joints that fail at fail_at
    fail_at: Array  # (B,) int: the step the pending joints fail at (0: at reset)
    failures_pending: bool  # fail_pending anywhere
    any_failed: bool  # a failed joint anywhere
    failed_joints: tuple  # arm 0's failed joint indices (the single envs' info; () for a batch)
    # collision checks
    link_radius: float  # the links' capsule radius
    pairs: tuple[Array, Array] | None  # self_collision: the non-adjacent link pairs checked
    pair_links: Array | None  # (P, 6N) which links each pair involves
    slot_index: tuple  # (B, 1, 1) and (1, N, 1) aranges for the obstacle slots' gathers
    static_checks: bool  # checks needed whatever the obstacles: the floor or self_collision
    checks: bool  # whether the steps check collisions at all (static_checks or obstacles_any)
    collided: Array  # (B,) bool: a collision so far in the episode
    collision_row: Array  # (B, N + 1) bool, this step: every segment's collision, then the arm's
    segment_collision: Array  # (B, N) view of collision_row
    collision: Array  # (B,) view of collision_row
    min_clearance: Array  # (B,) smallest link surface to obstacle surface distance this step (inf: none)
    fused: str | None = None  # which compiled kernel runs the checks (decided at the first one: _choose_kernel)
    fused_floor: bool = False
    fused_slots: int = 0
    record_views: tuple[str, ...] = ()  # the fields bound to the record (left out of pickles, bound again on load)

    @classmethod
    def create(cls, engine) -> HazardState:
        """The initial state for ``engine`` (before :meth:`bind`): no obstacle, no failure, no collision."""
        xp, b, cfg, arm = engine.xp, engine.b, engine.cfg, engine.cfg.arm
        m, dof, shape = cfg.max_obstacles, arm.dof, engine.layout.shape

        def zeros(*size, dtype=None):
            return xp.zeros(size, dtype=dtype or engine.dtype, device=engine.device)

        pairs = pair_links = None
        if cfg.self_collision:
            pi, pj = (np.asarray(p, dtype=np.int64) for p in geometry.link_pairs(dof))
            pairs = (engine.asarray(pi, dtype=xp.int64), engine.asarray(pj, dtype=xp.int64))
            incidence = np.zeros((len(pi), dof))  # which links a pair involves: colliding pairs -> colliding links
            incidence[np.arange(len(pi)), pi] = incidence[np.arange(len(pj)), pj] = 1.0
            pair_links = engine.asarray(incidence)
        geom_spheres = zeros(b, m, 4)
        geom_spheres[..., 3] = -float("inf")
        static_checks = bool(arm.floor or cfg.self_collision)
        obstacles_any = len(arm.obstacles) > 0
        collision_row = zeros(b, engine.n + 1, dtype=xp.bool)
        return cls(
            fixed_obstacles=engine.asarray(np.asarray(arm.obstacles, dtype=float).reshape(-1, 4)),
            # (no slots in the record: obstacles given at reset live here)
            spheres=None if shape.max_obstacles else zeros(b, m, 4),
            sphere_present=None if shape.max_obstacles else zeros(b, m),
            geom_spheres=geom_spheres, seg_obstacles=None, obstacles_any=obstacles_any,
            health=None if shape.health else xp.ones((b, dof), dtype=engine.dtype, device=engine.device),
            frozen=zeros(b, dof), fail_pending=zeros(b, dof, dtype=xp.bool), fail_at=zeros(b, dtype=xp.int64),
            failures_pending=False, any_failed=False, failed_joints=(),
            link_radius=float(arm.segment.radius), pairs=pairs, pair_links=pair_links,
            slot_index=(xp.arange(b, device=engine.device)[:, None, None],
                        xp.arange(engine.n, device=engine.device)[None, :, None]),
            static_checks=static_checks, checks=static_checks or obstacles_any,
            collided=zeros(b, dtype=xp.bool), collision_row=collision_row,
            segment_collision=collision_row[:, :-1], collision=collision_row[:, -1],
            min_clearance=xp.full((b,), float("inf"), dtype=engine.dtype, device=engine.device))

    def bind(self, engine) -> None:
        """Bind the fields the record has slots for to views of ``engine``'s record (after a load, too)."""
        shape, view, rec = engine.layout.shape, engine.layout.view, engine.record
        names = ()
        if shape.max_obstacles:
            names += ("spheres", "sphere_present", "seg_obstacles")
            self.spheres = view(rec, "obstacles", shape.max_obstacles, 4)
            self.sphere_present = view(rec, "obstacle_present", shape.max_obstacles)
            self.seg_obstacles = view(rec, "seg_obstacles", engine.n, shape.obstacle_slots, 6)
        if shape.health:
            names += ("health",)
            self.health = view(rec, "health", 6 * engine.n)
        self.record_views = names

    def __getstate__(self):  # (the record views are bound again on load: they keep sharing the record's memory)
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in self.record_views}

    def __setstate__(self, state):
        for f in fields(self):
            setattr(self, f.name, state.get(f.name))
