"""One arm of the engine on numpy (B = 1), with Pinocchio FK and the configured backend: what the single envs (the
PettingZoo and Gymnasium views) share."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ..config import EnvConfig
from ..engine import ArmEngine
from ..engine.backends import MujocoBackend, PinocchioFK
from ..robot import geometry
from ..robot.kinematics import ArmKinematics
from .validation import as_action, as_point


class ResetOptions(NamedTuple):
    """The checked options of a reset, each None when not given."""

    goal: np.ndarray | None = None  # (1, 3)
    q: np.ndarray | None = None  # (1, N, 6)
    obstacles: np.ndarray | None = None  # (1, M, 4)
    failed: np.ndarray | None = None  # (1, 6N) bool


class NumpyArm:
    """One arm (B = 1) of the engine on numpy, with Pinocchio FK and the configured backend; shared by the views."""

    def __init__(self, cfg: EnvConfig, subgoals: bool = True):
        self.cfg = cfg
        self.fk = PinocchioFK(cfg.arm)
        self.np_random = np.random.default_rng()
        slots = cfg.max_obstacles - len(cfg.arm.obstacles)
        backend = MujocoBackend(cfg.arm, cfg.frame_skip, slots) if cfg.backend == "mujoco" else None
        self.engine = ArmEngine(cfg, 1, np, np.zeros(1), self.fk.frames_and_local, self.fk.segment_frames,
                                self.uniform, backend, subgoals=subgoals)
        self.renderer = None
        self.rig = None  # (the pixels observation's cameras, views/pixels.py)
        self._framed = True  # (whether the camera is aimed at this episode: at its first frame)
        self._probe: ArmKinematics | None = None  # IK for the reachability of a goal given to reset

    def uniform(self, shape) -> np.ndarray:
        return self.np_random.random(shape)

    def reset(self, seed: int | None, options: dict | None) -> None:
        """Reset; ``options`` may fix ``goal`` (3,), the initial joint angles ``q`` (6N,), the episode's ``obstacles``
        (M, 4) in place of the random ones, and ``failed_joints`` (indices 0..6N-1); other keys are ignored
        (PettingZoo's API test passes its own), options other than a dict are a ``TypeError``."""
        opts = self.parse_options(options)
        old = self.np_random
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        try:
            self.start(opts)
        except ValueError:
            self.np_random = old
            raise

    def start(self, opts: ResetOptions) -> None:
        """Reset the engine with checked options. Obstacles given are checked against the start pose and the goal
        first, drawn as the reset would draw them; a ``ValueError`` leaves the env and its generator as they were."""
        goal, q = opts.goal, opts.q
        if opts.obstacles is not None:
            e, state = self.engine, self.np_random.bit_generator.state
            try:
                if q is None:
                    q = e.start_angles(1)
                if goal is None:
                    goal = e.end_effectors(e.task.goal_angles(e, 1)).copy()
                points = e.chain_frames_fn(q.reshape(1, -1), joints=True)[2].copy()
                self._check_obstacles(opts.obstacles, points, goal)
            except ValueError:
                self.np_random.bit_generator.state = state
                raise
        self.engine.reset(goal=goal, q=q, spheres=opts.obstacles, failed=opts.failed)
        self._framed = False  # (the camera is aimed at each episode's scene when it is first drawn)

    def _check_obstacles(self, spheres: np.ndarray, points: np.ndarray, goal: np.ndarray) -> None:
        r = self.cfg.arm.segment.radius
        who = "reset options['obstacles']"
        clear = geometry.link_obstacle_clearance(points, r, spheres)[0].min(axis=0)  # (M,)
        for k, (sphere, c) in enumerate(zip(spheres[0], clear, strict=True)):
            if c <= 0.0:
                raise ValueError(f"{who}[{k}]: {sphere.tolist()} intersects the arm's start pose (clearance {c:.3f})")
            if np.linalg.norm(sphere[:3]) - sphere[3] <= r:
                raise ValueError(f"{who}[{k}]: {sphere.tolist()} intersects the arm's base (the origin)")
            if np.linalg.norm(sphere[:3] - goal[0]) - sphere[3] <= r:
                raise ValueError(f"{who}[{k}]: {sphere.tolist()} intersects the goal {goal[0].tolist()}")

    def parse_options(self, options: dict | None) -> ResetOptions:
        """The reset options, checked (a ``ValueError`` naming the field): see :meth:`reset`."""
        if options is None:
            options = {}
        if not isinstance(options, Mapping):
            raise TypeError(f"reset options: expected a dict or None, got {type(options).__name__}")
        goal = q = obstacles = failed = None
        if options.get("goal") is not None:
            goal = as_point(options["goal"], "reset options['goal']", self.cfg.arm.reach)
            tol = self.cfg.goal_tolerance
            if self._probe is None:  # (its own Pinocchio data: the env's holds the frames of the current pose)
                self._probe = ArmKinematics(self.cfg.arm)
            closest = self._probe.reach_distance(goal, tol)
            if closest >= tol:
                raise ValueError(f"reset options['goal']: {goal.tolist()} is outside the workspace: no pose within the "
                                 f"joint limits reaches it (closest end effector found by IK from 16 poses: "
                                 f"{closest:.3f} away; goal_tolerance {tol:g})")
            goal = goal[None]
        if options.get("q") is not None:
            n = self.cfg.num_segments
            q = as_action(options["q"], (6 * n,), "reset options['q']", bounds="the joint range").reshape(1, n, 6)
            lo, hi = self.cfg.arm.segment.lower, self.cfg.arm.segment.upper
            if (q < lo).any() or (q > hi).any():
                raise ValueError("reset options['q']: joint angles outside the joint range")
        if options.get("obstacles") is not None:
            obstacles = self._parse_obstacles(options["obstacles"])
        if options.get("failed_joints") is not None:
            failed = self._parse_failed(options["failed_joints"])
        return ResetOptions(goal, q, obstacles, failed)

    def _parse_obstacles(self, value) -> np.ndarray:
        who, room = "reset options['obstacles']", self.cfg.max_obstacles - len(self.cfg.arm.obstacles)
        arr = np.asarray(value, dtype=object if isinstance(value, str) else None)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"{who}: expected real spheres (x, y, z, r) of shape (M, 4), got {type(value).__name__}")
        arr = arr.astype(np.float64).reshape(-1, 4) if arr.size == 0 else arr.astype(np.float64)
        if arr.ndim != 2 or arr.shape[1] != 4:
            raise ValueError(f"{who}: expected spheres (x, y, z, r) of shape (M, 4), got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{who}: must be finite, got {arr.tolist()}")
        if (arr[:, 3] <= 0).any():
            raise ValueError(f"{who}: every radius must be > 0, got {arr[:, 3].tolist()}")
        if len(arr) > room:
            raise ValueError(f"{who}: {len(arr)} obstacles, but max_obstacles={self.cfg.max_obstacles} leaves room "
                             f"for {room} beside the {len(self.cfg.arm.obstacles)} fixed ones")
        return arr[None]

    def _parse_failed(self, value) -> np.ndarray:
        who, dof = "reset options['failed_joints']", self.cfg.arm.dof
        arr = np.asarray(value)
        if arr.ndim > 1 or arr.dtype.kind not in "iuf" or (arr.size and not np.all(arr == np.round(arr))):
            raise ValueError(f"{who}: expected a list of joint indices in 0..{dof - 1}, got {value!r}")
        index = arr.reshape(-1).astype(np.int64)
        if ((index < 0) | (index >= dof)).any():
            raise ValueError(f"{who}: joint indices must be in 0..{dof - 1} (6N, segment-major), got {index.tolist()}")
        if len(set(index.tolist())) != len(index):
            raise ValueError(f"{who}: a joint is listed twice: {index.tolist()}")
        mask = np.zeros((1, dof), dtype=bool)
        mask[0, index] = True
        return mask

    def render(self):
        if self.cfg.render_mode is None:
            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array'", stacklevel=3)
            return None
        if self.renderer is None:
            from .render import ArmRenderer

            self.renderer = ArmRenderer(self.cfg.arm, self.cfg.render_width, self.cfg.render_height,
                                        self.cfg.render_mode)
        e, obstacles = self.engine, self.obstacles()
        if not self._framed:
            points = e.chain_frames_fn(e.q.reshape(1, -1), joints=True)[2].reshape(-1, 3)  # (the starting pose)
            scene = np.concatenate([points, np.zeros((1, 3)), e.goal[:1]])
            self.renderer.frame(scene, obstacles, e.goal[0] - points[-1])
            self._framed = True
        return self.renderer.render(e.q[0], e.goal[0], e.subgoal_world[0] if e.subgoals else None, obstacles,
                                    bool(e.hazards.collision[0]))

    def obstacles(self) -> np.ndarray | None:
        """(M, 4) the obstacles present (x, y, z, r), or None where the env has no obstacle slots: what is drawn."""
        hz = self.engine.hazards
        return hz.spheres[0][hz.sphere_present[0] > 0] if self.cfg.max_obstacles else None

    def joint_angles(self) -> np.ndarray:
        """(6N,) float32 joint angles, segment-major: the pixels mode's ``"observation"``."""
        e = self.engine
        return e.record[0].take(e.layout.flat_obs[: 6 * self.cfg.num_segments]).astype(np.float32)

    def pixels(self) -> dict[str, np.ndarray]:
        """The cameras' images of the current pose, goal and obstacles (:class:`~.pixels.CameraRig`)."""
        if self.rig is None:
            from .pixels import CameraRig

            self.rig = CameraRig(self.cfg.arm, self.cfg.pixel_size, self.cfg.pixel_depth)
        e = self.engine
        return self.rig.images(e.q[0], e.goal[0], self.obstacles())

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
        if self.rig is not None:
            self.rig.close()
            self.rig = None
