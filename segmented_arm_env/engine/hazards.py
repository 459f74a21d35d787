"""Obstacles and joint failures on the engine (any task, every view), written into its state (the engine's
:attr:`~segmented_arm_env.engine.ArmEngine.hazards`, a :class:`~.hazard_state.HazardState`): placement at reset,
collision checks and the segments' obstacle slots each step, failures activated and held. The functions take the
engine (its record, frames and generator) and write its ``hazards`` only.

Obstacles are spheres ``(x, y, z, r)``: first the fixed ones of ``ArmSpec.obstacles``, then ``num_obstacles``
random ones per episode (or those given to ``reset``), in ``max_obstacles`` slots with presence flags. Links are
capsules between consecutive joint origins (the last ending at the end effector) with the model's link radius. A
collision is a link within 0 of an obstacle, of the floor (``ArmSpec.floor``; the base link excepted: it stands on
it) or, with ``self_collision``, of a non-adjacent link. Failed joints keep their angle (``"stuck"``) or go limp
(``"limp"``, MuJoCo: the backend removes their actuation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import maths
from ..robot import geometry, kernels

Array = Any
MARGIN = 0.05  # a placed obstacle keeps this far (surface to surface) from the start pose, the base and the goal
CANDIDATES = 32  # placements tried per obstacle and placement (vectorised); the first valid one is kept


# ---------------------------------------------------------------------------------------------------------- reset
def reset(engine, ids: Array, start_points: Array | None, spheres: Array | None = None,
          failed: Array | None = None, goal_points: Array | None = None) -> None:
    """New obstacles (fixed, then random or the ``spheres`` (k, M', 4) given) and failures (random or the ``failed``
    (k, 6N) mask given) for the arms ``ids``, whose start pose's link points are ``start_points`` (k, 6N + 1, 3)
    and, for random goals, those of the pose whose end effector is the goal ``goal_points`` (k, 6N + 1, 3)."""
    hz = engine.hazards
    xp, cfg = engine.xp, engine.cfg
    k, f, m = ids.shape[0], hz.fixed_obstacles.shape[0], cfg.max_obstacles
    if m and (spheres is not None or cfg.num_obstacles or hz.obstacles_any):
        new = xp.zeros((k, m, 4), dtype=engine.dtype, device=engine.device)
        present = xp.zeros((k, m), dtype=engine.dtype, device=engine.device)
        if f:
            new[:, :f] = hz.fixed_obstacles
            present[:, :f] = 1.0
        if spheres is not None:
            given = spheres.shape[1]
            new[:, f : f + given] = spheres
            present[:, f : f + given] = 1.0
        elif cfg.num_obstacles:
            r = cfg.num_obstacles
            placed, ok = place(engine, start_points, engine.goal[ids], r, goal_points)
            new[:, f : f + r] = placed
            present[:, f : f + r] = ok * 1.0
        hz.spheres[ids] = new
        hz.sphere_present[ids] = present
        new[..., 3] = xp.where(present > 0, new[..., 3], -float("inf"))
        hz.geom_spheres[ids] = new
        hz.obstacles_any = bool((hz.sphere_present > 0).any())
        hz.checks = hz.static_checks or hz.obstacles_any
        if engine.backend is not None:  # (MuJoCo: the episode's obstacles in the model's slots)
            engine.backend.set_obstacles(np.asarray(new[0, f:]), np.asarray(present[0, f:]))
    hz.collided[ids] = False
    if cfg.joint_failures or failed is not None:
        _draw_failures(engine, ids, failed)


def place(engine, start_points: Array, goal: Array, count: int,
          goal_points: Array | None = None) -> tuple[Array, Array]:
    """``count`` random spheres (k, count, 4) for k arms and whether each was placed (k, count): centres near the
    straight line from the start end effector to the goal (``obstacle_placement="path"``) or anywhere within reach
    (``"workspace"``), radii uniform in ``obstacle_radius``; each keeps ``MARGIN`` from the start pose's links, the
    base and the goal (and from the floor, when there is one), and with ``goal_points`` (k, 6N + 1, 3) from the links
    of the goal's pose too: a collision-free pose at the goal then exists by construction. Of ``CANDIDATES`` draws
    the first valid is kept (a path with no valid draw, as when the goal lies along the start pose, takes a valid
    workspace draw); none valid leaves the obstacle out (its flag 0)."""
    hz = engine.hazards
    xp, cfg = engine.xp, engine.cfg
    k, c = start_points.shape[0], CANDIDATES
    lo, hi = cfg.obstacle_radius
    radius = lo + engine.uniform((k, count, 2 * c)) * (hi - lo)
    direction = engine.uniform((k, count, c, 3)) * 2.0 - 1.0
    direction = direction / xp.clip(maths.norm(direction)[..., None], 1e-9, None)
    centre = direction * (engine.uniform((k, count, c)) ** (1.0 / 3.0) * engine.reach)[..., None]
    if cfg.obstacle_placement == "path":
        start = start_points[:, -1]
        along = 0.25 + 0.5 * engine.uniform((k, count, c))
        jitter = (engine.uniform((k, count, c, 3)) * 2.0 - 1.0) * 0.1
        path = start[:, None, None] + along[..., None] * (goal - start)[:, None, None] + jitter
        centre = xp.concat([path, centre], axis=2)  # (the path draws first, the workspace ones as a fallback)
    else:
        radius = radius[..., :c]
    n_cand = centre.shape[2]
    cand = xp.concat([centre, radius[..., None]], axis=-1).reshape(k, count * n_cand, 4)
    clear = geometry.link_obstacle_clearance(start_points, hz.link_radius, cand)  # (k, L, count * n_cand)
    ok = (xp.min(clear, axis=1) > MARGIN) & (maths.norm(cand[..., :3]) - cand[..., 3] > MARGIN)
    if goal_points is not None:
        ok = ok & (xp.min(geometry.link_obstacle_clearance(goal_points, hz.link_radius, cand), axis=1) > MARGIN)
    ok = ok & (maths.norm(cand[..., :3] - goal[:, None]) - cand[..., 3] > MARGIN + hz.link_radius)
    if cfg.arm.floor:
        ok = ok & (cand[..., 2] - cand[..., 3] > MARGIN)
    ok = ok.reshape(k, count, n_cand)
    first = xp.argmax(ok * 1, axis=-1)  # (the first valid draw; 0 when none is)
    index = xp.broadcast_to(first[..., None, None], (k, count, 1, 4))
    chosen = xp.take_along_axis(cand.reshape(k, count, n_cand, 4), index, axis=2)[:, :, 0]
    return chosen, xp.any(ok, axis=-1)


def _draw_failures(engine, ids: Array, failed: Array | None) -> None:
    hz = engine.hazards
    xp, cfg, dof = engine.xp, engine.cfg, engine.cfg.arm.dof
    k = ids.shape[0]
    if failed is None:  # k random joints per arm: the k smallest of uniform draws
        draws = engine.uniform((k, dof))
        ranks = xp.argsort(xp.argsort(draws, axis=-1), axis=-1)
        failed = ranks < cfg.joint_failures
    at = (xp.zeros((k,), dtype=xp.int64, device=engine.device) if cfg.failure_step == 0 else
          xp.clip(xp.astype(engine.uniform((k,)) * cfg.failure_step, xp.int64) + 1, 1, cfg.failure_step))
    hz.health[ids] = 1.0
    hz.fail_pending[ids] = failed
    hz.fail_at[ids] = at
    hz.failures_pending = bool(xp.any(hz.fail_pending))
    hz.any_failed = bool(xp.any(hz.health < 0.5))
    if engine.b == 1:
        hz.failed_joints = ()
    _to_backend(engine)
    activate(engine, at=0)


def activate(engine, at: int | None = None) -> None:
    """Fail the pending joints whose step has come (``at``: that step; default the step about to run): they keep
    the angle they have now (or go limp on MuJoCo)."""
    hz = engine.hazards
    xp = engine.xp
    step = engine.steps + 1 if at is None else at
    due = hz.fail_pending & (hz.fail_at == step)[:, None]
    if not bool(xp.any(due)):
        return
    q = engine.q.reshape(engine.b, -1)
    hz.frozen = xp.where(due, q, hz.frozen)
    hz.health[...] = hz.health * ~due
    hz.fail_pending = hz.fail_pending & ~due
    hz.failures_pending = bool(xp.any(hz.fail_pending))
    hz.any_failed = True
    failed = hz.health < 0.5
    if engine.b == 1:
        hz.failed_joints = tuple(int(j) for j in xp.nonzero(failed[0])[0].tolist())
    _to_backend(engine)


def clear_failures(engine, ids: Array) -> None:
    """No failure in the arms ``ids`` (a reset without failures)."""
    hz = engine.hazards
    if hz.any_failed or hz.failures_pending:
        hz.health[ids] = 1.0
        hz.fail_pending[ids] = False
        hz.any_failed = bool(engine.xp.any(hz.health < 0.5))
        hz.failures_pending = bool(engine.xp.any(hz.fail_pending))
        hz.failed_joints = ()
        _to_backend(engine)


def _to_backend(engine) -> None:
    """Tell the physics backend (MuJoCo: the single env's) which joints have failed: limp ones get no actuation,
    stuck ones are braked at the angle they failed at."""
    hz = engine.hazards
    if engine.backend is None:
        return
    failed = np.asarray(hz.health[0] < 0.5)
    if engine.cfg.failure_mode == "limp":
        engine.backend.set_limp(failed)
    else:
        engine.backend.set_stuck(failed, np.asarray(hz.frozen[0]))


def hold_failed(engine, q_cmd: Array) -> Array:
    """Commands with every failed joint held at the angle it failed at."""
    hz = engine.hazards
    failed = hz.health < 0.5
    return engine.xp.where(failed, hz.frozen, q_cmd.reshape(engine.b, -1)).reshape(q_cmd.shape)


# ---------------------------------------------------------------------------------------------------------- step
def check(engine, points: Array, count: bool = True, rows: Array | None = None) -> None:
    """Collisions and clearances of the pose whose link points are ``points`` (B, 6N + 1, 3) (with ``rows``: of
    those arms only, ``points`` (k, 6N + 1, 3)): this step's ``collision`` (B,) and per segment (B, N),
    ``min_clearance`` (B,) to the obstacles (inf: none), the episode's ``collided`` (unless not ``count``: the pose
    of a reset), and every segment's nearest obstacles in its obstacle slots of the record."""
    hz = engine.hazards
    fused = hz.fused
    if fused is None:
        fused = _choose_kernel(engine)
    if fused == "arms" and rows is None:  # (the single env's hot path: one compiled call, the episode's flag too)
        k, n = points.shape[0], engine.n
        hit, clearance = np.empty((k, n + 1), dtype=bool), np.empty(k)
        kernels.KERNELS.check_arms(points, hz.geom_spheres, hz.link_radius, n, hz.fused_floor,
                                   engine.bases, hz.fused_slots, hit, clearance,
                                   hz.seg_obstacles if hz.fused_slots else _NO_BLOCK, hz.collided, count)
        hz.collision_row, hz.min_clearance = hit, clearance
        hz.segment_collision, hz.collision = hit[:, :-1], hit[:, -1]
        return
    xp, n = engine.xp, engine.n
    r = hz.link_radius
    spheres = hz.geom_spheres if rows is None else hz.geom_spheres[rows]
    b = points.shape[0]
    if hz.fused:
        _store(engine, rows, count, *_fused_check(engine, points, spheres, rows))
        return
    clear = geometry.link_obstacle_clearance(points, r, spheres)  # (B, L, M): absent spheres are at +inf
    seg_clear = clear.reshape(b, n, 6, -1).min(2) if xp is np else xp.min(clear.reshape(b, n, 6, -1), axis=2)
    nearest = seg_clear.min(-1) if xp is np else xp.min(seg_clear, axis=-1)  # (B, N)
    segment_hit = nearest < 0.0
    if engine.cfg.arm.floor or hz.pairs is not None:
        hit = xp.min(clear, axis=-1) < 0.0  # (B, L)
        if engine.cfg.arm.floor:  # (the base link stands on the floor: not a collision)
            floor = geometry.link_floor_clearance(points, r) < 0.0
            floor[:, 0] = False
            hit = hit | floor
        if hz.pairs is not None:
            pairs = geometry.link_link_clearance(points, r, hz.pairs) < 0.0  # (B, P)
            hit = hit | (xp.astype(pairs, engine.dtype) @ hz.pair_links > 0.0)
        segment_hit = xp.any(hit.reshape(b, n, 6), axis=-1)
    collision = xp.any(segment_hit, axis=-1)
    clearance = nearest.min(-1) if xp is np else xp.min(nearest, axis=-1)
    _store(engine, rows, count, xp.concat([segment_hit, collision[:, None]], axis=1), clearance)
    if engine.layout.shape.obstacle_slots and engine.subgoals:
        _slots(engine, seg_clear, spheres, rows)


def _store(engine, rows: Array | None, count: bool, hit: Array, clearance: Array) -> None:
    """The check's results: ``hit`` (k, N + 1) every segment's collision then the arm's, ``clearance`` (k,)."""
    hz = engine.hazards
    if rows is None:
        hz.collision_row, hz.min_clearance = hit, clearance
    else:  # (a reset's rows, written into copies: the step's outcome keeps the values of the arms reset after it)
        xp = engine.xp
        hz.collision_row = xp.asarray(hz.collision_row, copy=True)
        hz.min_clearance = xp.asarray(hz.min_clearance, copy=True)
        hz.collision_row[rows], hz.min_clearance[rows] = hit, clearance
    hz.segment_collision, hz.collision = hz.collision_row[:, :-1], hz.collision_row[:, -1]
    if count:
        hz.collided = hz.collided | hz.collision


def _choose_kernel(engine) -> str:
    """Which compiled kernel serves the checks of ``engine`` (:mod:`segmented_arm_env.robot.kernels`), in
    ``engine.hazards.fused``: ``"arms"`` (numpy), ``"planes"`` (torch on the CPU), or ``""`` (the array code: no numba,
    another device or dtype, or self-collision, whose link pairs the kernels do not check); with the floor flag and
    how many obstacle slots each segment's check fills."""
    hz = engine.hazards
    hz.fused_floor = bool(engine.cfg.arm.floor)
    slots = engine.layout.shape.obstacle_slots if engine.subgoals else 0
    hz.fused_slots = min(slots, hz.geom_spheres.shape[1])
    kind = ""
    if hz.pairs is None and kernels.available():
        if engine.xp is np:
            kind = "arms" if engine.dtype == np.float64 else ""
        else:
            import torch

            kind = ("planes" if getattr(engine.device, "type", str(engine.device)) == "cpu"
                    and engine.dtype in (torch.float32, torch.float64) else "")
    hz.fused = kind
    return kind


def _fused_check(engine, points: Array, spheres: Array, rows: Array | None) -> tuple:
    """:func:`check`'s collisions, clearances and obstacle slots by one compiled kernel: returns the collision flags
    (k, N + 1) (the segments', then the arms') and the arms' clearances (k,); the slots are written to the record."""
    hz = engine.hazards
    k, n, m, count = points.shape[0], engine.n, spheres.shape[1], hz.fused_slots
    kern, r, floor = kernels.compiled(), hz.link_radius, hz.fused_floor
    whole = rows is None
    bases = engine.bases if whole else engine.bases[rows]
    if hz.fused == "arms":
        hit, clearance = np.empty((k, n + 1), dtype=bool), np.empty(k)
        block = (hz.seg_obstacles if whole else np.zeros((k, n, count, 6))) if count else _NO_BLOCK
        kern.check_arms(points, spheres, r, n, floor, bases, count, hit, clearance, block, _NO_FLAGS, False)
    else:
        import torch

        dtype = points.dtype
        pts = points.permute(2, 1, 0)  # (3, L + 1, B): the torch FK's own layout (its points are this view)
        frames = bases.permute(1, 2, 3, 0)  # (N, 3, 4, B): likewise
        pts, frames = (x if x.is_contiguous() else x.contiguous() for x in (pts, frames))
        sph = spheres.permute(2, 1, 0).contiguous()
        scratch = torch.empty((n, m, k), dtype=dtype)
        hit, clearance = torch.empty((k, n + 1), dtype=torch.bool), torch.empty(k, dtype=dtype)
        planes = torch.empty((n, count, 6, k), dtype=dtype) if count else None
        block = (hz.seg_obstacles if whole else torch.zeros((k, n, count, 6), dtype=dtype)) if count else None
        none = _no_block(dtype)
        kern.check_planes(pts.numpy(), sph.numpy(), r, n, floor, frames.numpy(), count, scratch.numpy(), hit.numpy(),
                          clearance.numpy(), none if planes is None else planes.numpy(),
                          none if block is None else block.numpy())
    if count and not whole:
        hz.seg_obstacles[rows, :, :count] = block
    return hit, clearance


def _no_block(dtype) -> np.ndarray:
    """The kernels' slot block when no slot is written (a torch ``dtype``: that of the other arrays, so that one
    compiled kernel serves)."""
    return np.zeros((1, 1, 1, 6), dtype=np.float32 if str(dtype) == "torch.float32" else np.float64)


_NO_BLOCK = _no_block(None)
_NO_FLAGS = np.zeros(1, dtype=bool)


def _slots(engine, seg_clear: Array, spheres: Array, rows: Array | None) -> None:
    """Each segment's ``obstacle_slots`` nearest obstacles: [present, centre (its base frame), radius, clearance]."""
    hz = engine.hazards
    xp = engine.xp
    k = min(engine.layout.shape.obstacle_slots, seg_clear.shape[-1])
    arms, segs = hz.slot_index
    if rows is not None:
        arms = xp.arange(rows.shape[0], device=engine.device)[:, None, None]
    if xp is np:
        order = seg_clear.argsort(axis=-1)[..., :k]  # (B, N, k), nearest first
        dist = seg_clear[arms, segs, order]
    else:  # (torch: the k smallest, sorted, in one call)
        dist, order = seg_clear.topk(k, dim=-1, largest=False, sorted=True)
    nearest = spheres[arms, order]  # (B, N, k, 4)
    bases = engine.bases if rows is None else engine.bases[rows]
    if xp is np:
        centre = maths.to_local(bases[:, :, None], nearest[..., :3])
    else:  # (R^T (c - t) on contiguous copies of the frames: the FK's are strided, which broadcasting pays for)
        rot, rel = bases[..., :3, :3].contiguous(), nearest[..., :3] - bases[:, :, None, :3, 3]
        centre = (rel[..., 0:1] * rot[:, :, None, 0] + rel[..., 1:2] * rot[:, :, None, 1]
                  + rel[..., 2:3] * rot[:, :, None, 2])
    here = dist < float("inf")
    block = xp.concat([xp.astype(here[..., None], engine.dtype), centre, nearest[..., 3:], dist[..., None]], axis=-1)
    block = xp.where(here[..., None], block, 0.0)
    if rows is None:
        hz.seg_obstacles[:, :, :k] = block
    else:
        hz.seg_obstacles[rows, :, :k] = block
