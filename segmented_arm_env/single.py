"""One arm of the engine on numpy (B = 1), with Pinocchio FK and the configured backend: what the single envs (the
PettingZoo and Gymnasium views) share."""

from __future__ import annotations

import warnings

import numpy as np

from .backends import MujocoBackend, PinocchioFK
from .config import EnvConfig
from .engine import ArmEngine
from .kinematics import ArmKinematics
from .validation import as_action, as_point


class NumpyArm:
    """One arm (B = 1) of the engine on numpy, with Pinocchio FK and the configured backend; shared by the views."""

    def __init__(self, cfg: EnvConfig, subgoals: bool = True):
        self.cfg = cfg
        self.fk = PinocchioFK(cfg.arm)
        self.np_random = np.random.default_rng()
        backend = MujocoBackend(cfg.arm, cfg.frame_skip) if cfg.backend == "mujoco" else None
        self.engine = ArmEngine(cfg, 1, np, np.zeros(1), self.fk.frames_and_local, self.fk.segment_frames,
                                self.uniform, backend, subgoals=subgoals)
        self.renderer = None
        self._probe: ArmKinematics | None = None  # IK for the reachability of a goal given to reset

    def uniform(self, shape) -> np.ndarray:
        return self.np_random.random(shape)

    def reset(self, seed: int | None, options: dict | None) -> None:
        """Reset; ``options`` may fix ``goal`` (3,) and/or initial joint angles ``q`` (6N,); other keys are ignored."""
        goal, q = self.parse_options(options)
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        self.engine.reset(goal=goal, q=q)

    def parse_options(self, options: dict | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The reset options' goal (1, 3) and angles (1, N, 6), checked (a ``ValueError`` naming the field)."""
        options = options or {}
        goal = q = None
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
        return goal, q

    def render(self):
        if self.cfg.render_mode is None:
            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array'", stacklevel=3)
            return None
        if self.renderer is None:
            from .render import ArmRenderer

            self.renderer = ArmRenderer(self.cfg.arm, self.cfg.render_width, self.cfg.render_height,
                                        self.cfg.render_mode)
        e = self.engine
        return self.renderer.render(e.q[0], e.goal[0], e.subgoal_world[0] if e.subgoals else None)

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
