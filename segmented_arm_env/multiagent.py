"""The PettingZoo view: a coordinator agent over one agent per segment."""

from __future__ import annotations

import math
import warnings

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import task
from .backends import MujocoBackend, PinocchioFK
from .config import EnvConfig, make_config
from .engine import ArmEngine, OneStep
from .kinematics import ArmKinematics
from .validation import as_action, as_discrete, as_point

COORDINATOR = "coordinator_0"
_REAL = "biuf"  # numpy dtype kinds an action may have (bool, integers, floats)


def segment_agent(i: int) -> str:
    return f"segment_{i}"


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


class SegmentedArmParallelEnv(ParallelEnv):
    """N segment agents with identical spaces, and ``coordinator_0`` that sets their sub-goals.

    Build it with :func:`segmented_arm_env.parallel_env`; every keyword is an :class:`EnvConfig` field.
    """

    metadata = {"name": "segmented_arm_v0", "render_modes": ["rgb_array", "human"], "render_fps": 25,
                "is_parallelizable": True}

    def __init__(self, config: EnvConfig | None = None, **kwargs):
        self.cfg = cfg = make_config(config, **kwargs)
        self.render_mode = cfg.render_mode
        n = self.num_segments = cfg.num_segments
        self.segment_agents = [segment_agent(i) for i in range(n)]
        self.possible_agents = [COORDINATOR, *self.segment_agents]
        base = cfg.subgoal_frame == "base"
        self._coord_reach = np.float32(cfg.arm.segment.reach if base else cfg.arm.reach)
        self._coord_bounds = (f"tip targets in each segment's base frame within +-{self._coord_reach:g}" if base
                              else f"world-frame tip targets within +-{self._coord_reach:g}")
        self._discrete = cfg.coordinator_action == "discrete"
        self._seg_shape, self._coord_shape = (n, 6), (() if self._discrete else (n, 3))
        self.agents: list[str] = []
        self._arm = NumpyArm(cfg)
        self._engine = self._arm.engine
        reach, seg = cfg.arm.reach, cfg.arm.segment
        big = np.inf  # positions in a segment's frame: unbounded, so the space is the same for every N
        jlo, jhi = seg.lower - 0.5, seg.upper + 0.5
        depth = cfg.neighbor_depth
        slot_lo = np.concatenate([[0.0], jlo, [-big] * 3])
        slot_hi = np.concatenate([[1.0], jhi, [big] * 3])
        lo = np.concatenate([jlo, [-big] * 9, np.tile(slot_lo, 2 * depth)]).astype(np.float32)
        hi = np.concatenate([jhi, [big] * 9, np.tile(slot_hi, 2 * depth)]).astype(np.float32)
        segment_obs = spaces.Box(lo, hi, dtype=np.float32)
        r = np.float32(reach)
        # world sub-goals: within the reach box, or, held in the base frames (a box of one segment's reach around
        # each base), within (N - 1) segment reaches + sqrt(3) of one
        g = np.float32(reach + (np.sqrt(3.0) - 1.0) * seg.reach if base else reach)
        c_lo = np.concatenate([np.full(3 * n + 6, -r), np.full(3 * n, -g), [0.0, 0.0]]).astype(np.float32)
        c_hi = np.concatenate([np.full(3 * n + 6, r), np.full(3 * n, g), [1.0, 1.0]]).astype(np.float32)
        self.observation_spaces = {COORDINATOR: spaces.Box(c_lo, c_hi, dtype=np.float32)}
        segment_action = spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        self.action_spaces = {
            COORDINATOR: spaces.Discrete(len(self._engine.directions)) if cfg.coordinator_action == "discrete"
            else spaces.Box(-self._coord_reach, self._coord_reach, (n, 3), dtype=np.float32)
        }
        self._n_discrete = len(self._engine.directions)
        for a in self.segment_agents:
            self.observation_spaces[a] = segment_obs
            self.action_spaces[a] = segment_action
        s_lo = np.concatenate([np.tile(jlo, n), np.full(3 * n + 3, -r), np.full(3 * n, -g), [0.0]]).astype(np.float32)
        s_hi = np.concatenate([np.tile(jhi, n), np.full(3 * n + 3, r), np.full(3 * n, g), [1.0]]).astype(np.float32)
        self.state_space = spaces.Box(s_lo, s_hi, dtype=np.float32)
        assert segment_obs.shape[0] == task.segment_obs_size(depth)
        assert self.state_space.shape[0] == task.state_size(n)
        assert self.observation_spaces[COORDINATOR].shape[0] == task.coordinator_obs_size(n)

    # PettingZoo API --------------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return agent

    @property
    def np_random(self) -> np.random.Generator:
        return self._arm.np_random

    def reset(self, seed: int | None = None, options: dict | None = None):
        self._arm.reset(seed, options)
        self.agents = list(self.possible_agents)
        infos = self._infos(None)
        return self._observations(), infos

    def step(self, actions: dict):
        seg, coord = self._parse(actions)
        e = self._engine
        out = e.step_one(seg, coord) if e.one_step_ok else e.step(seg, coord).first(e)
        obs = self._observations()
        rewards = {COORDINATOR: out.coordinator_reward}
        rewards.update(zip(self.segment_agents, out.segment_reward, strict=True))
        term, trunc = out.terminated, out.truncated
        terminations = dict.fromkeys(self.agents, term)
        truncations = dict.fromkeys(self.agents, trunc)
        infos = self._infos(out)
        if out.unstable:
            warnings.warn("MuJoCo became unstable; the episode is truncated (infos['physics_unstable'])",
                          RuntimeWarning, stacklevel=2)
        if term or trunc:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _parse(self, actions: dict):
        """Validate every action before anything changes; return (1, N, 6) segment and coordinator arrays."""
        try:  # fast path: everything well formed (one array, one finiteness check)
            if isinstance(actions, dict) and len(actions) == len(self.agents) == len(self.possible_agents):
                seg = np.array([actions[a] for a in self.segment_agents])
                coord = np.asarray(actions[COORDINATOR])
                if seg.dtype.kind in _REAL and coord.dtype.kind in _REAL:  # (complex, text...: the slow path says so)
                    seg, coord = seg.astype(np.float64), coord.astype(np.float64, copy=False)
                    # (one sum for the finiteness of both: a NaN, an inf or an overflow of huge values: the slow path)
                    if seg.shape == self._seg_shape and coord.shape == self._coord_shape \
                            and math.isfinite(seg.sum() + coord.sum()) and self._coord_ok(coord):
                        return seg[None], (coord.astype(np.int64) if self._discrete else coord)[None]
        except (KeyError, TypeError, ValueError):
            pass
        return self._parse_slowly(actions)

    def _coord_ok(self, coord: np.ndarray) -> bool:
        return not self._discrete or (0 <= coord < self._n_discrete and float(coord).is_integer())

    def _parse_slowly(self, actions: dict):
        """Find what is wrong and say so (the slow path of :meth:`_parse`)."""
        if not self.agents:
            raise ValueError("step() called with no live agents: call reset() first (the episode is over)")
        if not isinstance(actions, dict):
            raise TypeError(f"actions: expected a dict agent -> action, got {type(actions).__name__}")
        unknown = [a for a in actions if a not in self.observation_spaces]
        if unknown:
            raise ValueError(f"actions: unknown agent(s) {unknown}; agents are {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: missing action for agent(s) {missing}")
        seg = np.stack([as_action(actions[a], (6,), a) for a in self.segment_agents])[None]
        raw = actions[COORDINATOR]
        if self.cfg.coordinator_action == "discrete":
            coord = np.array([as_discrete(raw, self.action_spaces[COORDINATOR].n, COORDINATOR)])
        else:
            coord = as_action(raw, (self.num_segments, 3), COORDINATOR, bounds=self._coord_bounds)[None]
        return seg, coord

    def _observations(self) -> dict:
        segments, coordinator = self._engine.observations_one()
        obs = dict(zip(self.segment_agents, segments, strict=True))
        obs[COORDINATOR] = coordinator
        return obs

    def _infos(self, out: OneStep | None) -> dict:
        e = self._engine
        if out is None:  # after reset
            dists = e.target_distances()[0]
            dist, unstable, decided = float(dists[-1]), False, False
            success = dist < self.cfg.goal_tolerance
            sub_d = dists[:-1].tolist()
            sub_r = [d < self.cfg.goal_tolerance for d in sub_d]
            acting = e.coordinated and bool(e.decision[0])
        else:
            dist, success, unstable, decided, acting = out.distance, out.success, out.unstable, out.decided, out.acting
            sub_d, sub_r = out.subgoal_distance, out.subgoal_reached
        infos = {COORDINATOR: {"distance_to_goal": dist, "is_success": success, "physics_unstable": unstable,
                               "acting": acting, "decided": decided}}
        for a, d, r in zip(self.segment_agents, sub_d, sub_r, strict=True):
            infos[a] = {"distance_to_goal": dist, "is_success": success, "physics_unstable": unstable,
                        "subgoal_distance": d, "subgoal_reached": r}
        return infos

    def state(self) -> np.ndarray:
        return self._engine.states()[0].astype(np.float32)

    def render(self):
        return self._arm.render()

    def close(self) -> None:
        self._arm.close()

    # extras ----------------------------------------------------------------------------------------------
    @property
    def goal(self) -> np.ndarray:
        """The global goal (world frame)."""
        return self._engine.goal[0].copy()

    @property
    def joint_angles(self) -> np.ndarray:
        """(6N,) current joint angles."""
        return self._engine.q[0].reshape(-1).copy()

    @property
    def tip_positions(self) -> np.ndarray:
        """(N, 3) world positions of every segment tip."""
        return self._engine.tips[0].copy()

    @property
    def subgoals(self) -> np.ndarray:
        """(N, 3) current world-frame sub-goals."""
        return self._engine.subgoal_world[0].copy()
