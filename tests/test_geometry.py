"""Capsule clearances (segmented_arm_env.geometry): numpy equals torch, both equal MuJoCo's mj_geomDistance, and
hand-worked cases."""

import math

import mujoco
import numpy as np
import pytest
import torch

from segmented_arm_env.robot.geometry import (
    link_floor_clearance,
    link_link_clearance,
    link_obstacle_clearance,
    link_pairs,
)
from segmented_arm_env.robot.models import build_mjspec
from segmented_arm_env.robot.spec import NUM_JOINTS, ArmSpec

R = 0.03  # the default link radius (SegmentSpec.radius)
DISTMAX = 100.0  # far above any distance here, so mj_geomDistance never caps


# ------------------------------------------------------------------ random cases

def _segment_pairs(rng, n):
    """(n, 4, 3) points p1, q1, p2, q2 (links 0 and 2 are the pair; link 1 joins them): generic pairs, near-parallel
    ones, exactly parallel and collinear ones, perpendicular crossings, shared endpoints, overlapping and touching."""
    p1 = rng.uniform(-0.3, 0.3, (n, 3))
    d1 = rng.normal(size=(n, 3)) * rng.uniform(0.01, 0.4, (n, 1))
    p2 = p1 + rng.normal(size=(n, 3)) * rng.choice([0.02, 0.1, 0.3], (n, 1))
    d2 = rng.normal(size=(n, 3)) * rng.uniform(0.01, 0.4, (n, 1))
    kind = np.arange(n) % 6
    scale = rng.uniform(-1.5, 1.5, (n, 1))
    near = kind == 1  # near-parallel (either direction)
    noise = rng.choice([1e-10, 1e-7, 1e-4], (near.sum(), 1))
    d2[near] = d1[near] * scale[near] + rng.normal(size=(near.sum(), 3)) * noise
    par = kind == 2  # exactly parallel, some collinear
    d2[par] = d1[par] * scale[par]
    col = par & (np.arange(n) % 12 == 2)
    p2[col] = p1[col] + d1[col] * rng.uniform(-1, 2, (col.sum(), 1))
    perp = kind == 3  # perpendicular, crossing at (or near) their middles
    u = d1[perp] / np.linalg.norm(d1[perp], axis=1, keepdims=True)
    w = np.cross(u, rng.normal(size=u.shape))
    w *= rng.uniform(0.05, 0.3, (len(w), 1)) / np.linalg.norm(w, axis=1, keepdims=True)
    gap = np.cross(u, w) / np.linalg.norm(np.cross(u, w), axis=1, keepdims=True) * rng.uniform(0, 0.1, (len(w), 1))
    p2[perp] = p1[perp] + 0.5 * d1[perp] - 0.5 * w + gap
    d2[perp] = w
    shared = kind == 4  # p2 = q1: the two capsules meet at a joint
    p2[shared] = p1[shared] + d1[shared]
    touch = kind == 5  # touching: link 2 ends 2 R from link 0 (off its side or its end), pointing away from it
    v = np.cross(d1[touch], rng.normal(size=(touch.sum(), 3)))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    w = np.cross(v, rng.normal(size=v.shape)) * rng.uniform(0, 1, (len(v), 1))  # w perpendicular to v
    q2 = p1[touch] + rng.uniform(0, 1, (len(v), 1)) * d1[touch] + 2 * R * v
    p2[touch] = q2 + rng.uniform(0.01, 0.4, (len(v), 1)) * (v + w)
    d2[touch] = q2 - p2[touch]
    return np.stack([p1, p1 + d1, p2, p2 + d2], axis=1)


def _links_and_spheres(rng, n):
    """(n, 2, 3) segments and (n, 1, 4) spheres, centres near the segment (on its axis, beyond its ends, touching)."""
    a = rng.uniform(-0.5, 0.5, (n, 3))
    d = rng.normal(size=(n, 3)) * rng.uniform(0.01, 0.4, (n, 1))
    rad = rng.uniform(0.01, 0.2, (n, 1))
    t = rng.uniform(-0.5, 1.5, (n, 1))
    off = rng.normal(size=(n, 3))
    off *= rng.uniform(0, 0.4, (n, 1)) / np.linalg.norm(off, axis=1, keepdims=True)
    off[::7] = 0.0  # centre on the segment's line
    centre = a + t * d + off
    touch = np.arange(n) % 5 == 4  # touching the capsule's side (perpendicular offset R + rad)
    perp = np.cross(d[touch], rng.normal(size=(touch.sum(), 3)))
    perp *= (R + rad[touch]) / np.linalg.norm(perp, axis=1, keepdims=True)
    centre[touch] = a[touch] + rng.uniform(0, 1, (touch.sum(), 1)) * d[touch] + perp
    return np.stack([a, a + d], axis=1), np.concatenate([centre, rad], axis=1)[:, None, :]


# ------------------------------------------------------------------ numpy == torch

def _random_arm(rng, b, n_links, m):
    points = np.cumsum(rng.normal(size=(b, n_links + 1, 3)) * 0.15, axis=1)
    points[:, 3] = points[:, 2]  # a zero-length link
    spheres = np.concatenate([rng.normal(size=(b, m, 3)) * 0.4, rng.uniform(0.05, 0.3, (b, m, 1))], axis=2)
    return points, spheres


@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-9), (torch.float32, 1e-5)])
def test_numpy_and_torch_agree(dtype, tol):
    rng = np.random.default_rng(0)
    points, spheres = _random_arm(rng, 64, 12, 4)
    present = rng.uniform(size=(64, 4)) < 0.7
    pairs = link_pairs(12)
    tp, ts = torch.as_tensor(points, dtype=dtype), torch.as_tensor(spheres, dtype=dtype)
    tpairs = tuple(torch.as_tensor(k) for k in pairs)
    ref = [link_obstacle_clearance(points, R, spheres, present), link_floor_clearance(points, R),
           link_link_clearance(points, R, pairs)]
    got = [link_obstacle_clearance(tp, R, ts, torch.as_tensor(present)), link_floor_clearance(tp, R),
           link_link_clearance(tp, R, tpairs)]
    for want, have, shape in zip(ref, got, [(64, 12, 4), (64, 12), (64, len(pairs[0]))], strict=True):
        assert want.shape == shape and tuple(have.shape) == shape and have.dtype == dtype
        np.testing.assert_allclose(have.numpy(), want, rtol=0, atol=tol)
    # link pairs as a cubic segment pair set too (parallel, degenerate, touching cases)
    seg = _segment_pairs(rng, 600)
    np.testing.assert_allclose(link_link_clearance(torch.as_tensor(seg, dtype=dtype), R, ([0], [2])).numpy(),
                               link_link_clearance(seg, R, ([0], [2])), rtol=0, atol=tol)


def test_absent_obstacles_are_inf_and_spheres_broadcast():
    rng = np.random.default_rng(1)
    points, spheres = _random_arm(rng, 3, 5, 4)
    present = np.array([[True, False, True, False]] * 3)
    out = link_obstacle_clearance(points, R, spheres, present)
    assert np.all(np.isinf(out[..., ~present[0]])) and np.all(np.isfinite(out[..., present[0]]))
    np.testing.assert_array_equal(out[..., present[0]], link_obstacle_clearance(points, R, spheres)[..., present[0]])
    shared = link_obstacle_clearance(points, R, spheres[0])  # one (M, 4) set for the whole batch
    np.testing.assert_array_equal(shared[0], link_obstacle_clearance(points[:1], R, spheres[:1])[0])
    # no batch dimension, and two of them
    pairs = link_pairs(5)
    for f, args in [(link_obstacle_clearance, (spheres,)), (link_floor_clearance, ()), (link_link_clearance, (pairs,))]:
        batched = f(points, R, *args)
        np.testing.assert_array_equal(f(points[1], R, *(a[1] if a is spheres else a for a in args)), batched[1])
        two = f(points[None], R, *(a[None] if a is spheres else a for a in args))
        np.testing.assert_array_equal(two[0], batched)


# ------------------------------------------------------------------ MuJoCo, geom by geom

@pytest.fixture(scope="module")
def scene():
    """A plane at z = 0, a sphere and two capsules in the world body. Per case the test writes the geoms' world
    poses (``d.geom_xpos``, ``d.geom_xmat``) and sizes (``m.geom_size``) directly: mj_geomDistance reads exactly
    those and calls MuJoCo's analytic collider for the pair (mjc_SphereCapsule, mjc_PlaneCapsule,
    mjc_CapsuleCapsule) with distmax as its margin; no kinematics pass or recompilation is needed."""
    spec = mujoco.MjSpec()
    world = spec.worldbody
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0])
    for _ in range(2):
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[R, 0, 0], fromto=[0, 0, 0, 0, 0, 1])
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)  # the plane's pose (identity)
    return m, d


def _place_capsule(m, d, g, a, b):
    """Capsule geom ``g`` around the segment a -> b: centre, half-length and a frame whose z axis is b - a."""
    axis = b - a
    length = np.linalg.norm(axis)
    z = axis / length
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    d.geom_xpos[g] = 0.5 * (a + b)
    d.geom_xmat[g] = np.stack([x, np.cross(z, x), z], axis=1).ravel()
    m.geom_size[g, :2] = R, 0.5 * length


def test_capsule_sphere_and_floor_match_mujoco(scene):
    m, d = scene
    rng = np.random.default_rng(2)
    links, spheres = _links_and_spheres(rng, 2000)
    ours = link_obstacle_clearance(links, R, spheres)[:, 0, 0]
    floor = link_floor_clearance(links, R)[:, 0]
    ref, ref_floor = np.empty_like(ours), np.empty_like(floor)
    for k in range(len(links)):
        _place_capsule(m, d, 2, links[k, 0], links[k, 1])
        d.geom_xpos[1] = spheres[k, 0, :3]
        m.geom_size[1, 0] = spheres[k, 0, 3]
        ref[k] = mujoco.mj_geomDistance(m, d, 2, 1, DISTMAX, None)
        ref_floor[k] = mujoco.mj_geomDistance(m, d, 2, 0, DISTMAX, None)
    assert (ours < 0).mean() > 0.2 and (ours > 0).mean() > 0.2 and (np.abs(ours) < 1e-12).sum() > 300
    assert (floor < 0).mean() > 0.2 and (floor > 0).mean() > 0.2
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(floor, ref_floor, rtol=0, atol=1e-9)


def test_capsule_capsule_matches_mujoco(scene):
    m, d = scene
    rng = np.random.default_rng(3)
    seg = _segment_pairs(rng, 3000)
    ours = link_link_clearance(seg, R, ([0], [2]))[:, 0]
    ref = np.empty_like(ours)
    for k in range(len(seg)):
        _place_capsule(m, d, 2, seg[k, 0], seg[k, 1])
        _place_capsule(m, d, 3, seg[k, 2], seg[k, 3])
        ref[k] = mujoco.mj_geomDistance(m, d, 2, 3, DISTMAX, None)
    assert (ours < 0).mean() > 0.2 and (ours > 0).mean() > 0.2 and (np.abs(ours) < 1e-12).sum() > 200
    # MuJoCo's analytic capsule-capsule collider computes the same closest points, penetrating or not: all by value
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


# ------------------------------------------------------------------ MuJoCo, the arm's own model

@pytest.mark.parametrize("num_segments, poses", [(1, 200), (4, 150)])
def test_arm_matches_mujoco(num_segments, poses):
    """The arm's capsule links (build_mjspec) against its sphere obstacles and each other, for random poses. The
    spheres are moved per pose (``d.geom_xpos``, ``m.geom_size``) to near a random point of the arm, so that about
    a third of the clearances are negative."""
    arm = ArmSpec(num_segments=num_segments, obstacles=((0.5, 0, 0.5, 0.1),) * 3)
    m = build_mjspec(arm).compile()
    d = mujoco.MjData(m)
    links = [m.body(f"segment_{i}_link_{k}").id for i in range(num_segments) for k in range(NUM_JOINTS)]
    link_geoms = [int(m.body_geomadr[b]) for b in links]
    obstacles = [m.geom(f"obstacle_{k}").id for k in range(3)]
    tip = m.site(f"segment_{num_segments - 1}_tip").id
    pairs = link_pairs(len(links))
    rng = np.random.default_rng(4 + num_segments)
    n_links = len(links)
    points = np.empty((poses, n_links + 1, 3))
    spheres = np.empty((poses, 3, 4))
    ref_obs = np.empty((poses, n_links, 3))
    ref_pairs = np.empty((poses, len(pairs[0])))
    for p in range(poses):
        d.qpos[:] = rng.uniform(arm.lower, arm.upper)
        mujoco.mj_kinematics(m, d)
        points[p, :-1] = d.xpos[links]  # each link body sits at its joint, the link's start
        points[p, -1] = d.site_xpos[tip]
        seg = rng.integers(n_links, size=3)
        along = rng.uniform(0, 1, (3, 1))
        spheres[p, :, :3] = points[p, seg] + along * (points[p, seg + 1] - points[p, seg])
        spheres[p, :, :3] += rng.normal(size=(3, 3)) * 0.1
        spheres[p, :, 3] = rng.uniform(0.02, 0.15, 3)
        for k, g in enumerate(obstacles):
            d.geom_xpos[g] = spheres[p, k, :3]
            m.geom_size[g, 0] = spheres[p, k, 3]
            for j, lg in enumerate(link_geoms):
                ref_obs[p, j, k] = mujoco.mj_geomDistance(m, d, lg, g, DISTMAX, None)
        for n, (i, j) in enumerate(zip(*pairs, strict=True)):
            ref_pairs[p, n] = mujoco.mj_geomDistance(m, d, link_geoms[i], link_geoms[j], DISTMAX, None)
    ours = link_obstacle_clearance(points, arm.segment.radius, spheres)
    assert (ours < 0).mean() > 0.02
    np.testing.assert_allclose(ours, ref_obs, rtol=0, atol=1e-9)
    if num_segments > 1:
        ours_pairs = link_link_clearance(points, arm.segment.radius, pairs)
        assert (ours_pairs < 0).any()
        np.testing.assert_allclose(ours_pairs, ref_pairs, rtol=0, atol=1e-9)


# ------------------------------------------------------------------ hand-worked cases

def _one(points):
    return np.asarray(points, dtype=float)[None]


def test_sphere_touching_side_and_end_cap():
    link = _one([[0, 0, 0], [0, 0, 1]])
    spheres = np.array([[[0.13, 0, 0.4, 0.1],  # touching the side
                         [0, 0, 1.13, 0.1],  # touching the end cap
                         [0.1, 0.1, -0.1, 0.05],  # beyond the start: distance to (0, 0, 0)
                         [0, 0, 0.5, 0.01]]])  # centre on the axis: overlapping by R + 0.01
    out = link_obstacle_clearance(link, R, spheres)[0, 0]
    np.testing.assert_allclose(out, [0, 0, math.sqrt(0.03) - R - 0.05, -R - 0.01], rtol=0, atol=1e-15)


def test_capsule_lying_on_the_floor():
    points = _one([[0, 0, R], [1, 0, R], [1, 0, 0.5], [1, 0, -0.2]])
    np.testing.assert_allclose(link_floor_clearance(points, R)[0], [0, 0, -0.2 - R], rtol=0, atol=1e-15)


def test_crossing_perpendicular_capsules():
    # link 0 along x at z = 0, link 2 along y at height h, crossing above x = 0.5
    for h, want in [(0.1, 0.1 - 2 * R), (2 * R, 0.0), (0.0, -2 * R)]:
        points = _one([[0, 0, 0], [1, 0, 0], [0.5, -0.5, h], [0.5, 0.5, h]])
        assert link_link_clearance(points, R, ([0], [2]))[0, 0] == pytest.approx(want, abs=1e-15)
    # past the end of link 2: closest points are its endpoint and link 0's foot point
    points = _one([[0, 0, 0], [1, 0, 0], [0.5, 0.2, 0.1], [0.5, 1.0, 0.1]])
    assert link_link_clearance(points, R, ([0], [2]))[0, 0] == pytest.approx(math.hypot(0.2, 0.1) - 2 * R, abs=1e-15)


def test_parallel_capsules():
    # side by side, overlapping lengthwise, 0.05 apart (the capsules overlap by 0.01); either direction
    for p2, q2 in [([0.3, 0.05, 0], [1.7, 0.05, 0]), ([1.7, 0.05, 0], [0.3, 0.05, 0]),
                   ([0.2, 0.05, 0], [0.4, 0.05, 0])]:
        points = _one([[0, 0, 0], [1, 0, 0], p2, q2])
        assert link_link_clearance(points, R, ([0], [2]))[0, 0] == pytest.approx(0.05 - 2 * R, abs=1e-15)
    # collinear with a gap of 0.5 between their ends
    points = _one([[0, 0, 0], [1, 0, 0], [1.5, 0, 0], [2.5, 0, 0]])
    assert link_link_clearance(points, R, ([0], [2]))[0, 0] == pytest.approx(0.5 - 2 * R, abs=1e-15)
    # parallel, not overlapping lengthwise: end to end
    points = _one([[0, 0, 0], [1, 0, 0], [2, 0.3, 0], [3, 0.3, 0]])
    assert link_link_clearance(points, R, ([0], [2]))[0, 0] == pytest.approx(math.hypot(1, 0.3) - 2 * R, abs=1e-15)


def test_zero_length_segments():
    point_link = _one([[0.2, 0.3, 0.4], [0.2, 0.3, 0.4]])
    spheres = np.array([[[0.2, 0.3, 1.4, 0.1]]])
    assert link_obstacle_clearance(point_link, R, spheres)[0, 0, 0] == pytest.approx(1 - R - 0.1, abs=1e-15)
    assert link_floor_clearance(point_link, R)[0, 0] == pytest.approx(0.4 - R, abs=1e-15)
    # a point against a segment (either order), and a point against a point
    cases = [([[0.5, 1, 0], [0.5, 1, 0], [0, 0, 0], [1, 0, 0]], 1.0),
             ([[0, 0, 0], [1, 0, 0], [1.5, 1, 0], [1.5, 1, 0]], math.hypot(0.5, 1)),
             ([[0, 0, 0], [0, 0, 0], [0, 3, 4], [0, 3, 4]], 5.0)]
    for points, want in cases:
        assert link_link_clearance(_one(points), R, ([0], [2]))[0, 0] == pytest.approx(want - 2 * R, abs=1e-15)
    assert np.isfinite(link_link_clearance(np.zeros((1, 4, 3)), R, ([0], [2]))).all()


def test_link_pairs():
    i, j = link_pairs(5)
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == [(0, 2), (0, 3), (0, 4), (1, 3), (1, 4), (2, 4)]
    assert len(link_pairs(24)[0]) == 24 * 23 // 2 - 23 and len(link_pairs(1)[0]) == 0
