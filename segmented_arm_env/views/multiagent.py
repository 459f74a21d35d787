"""The PettingZoo view: a coordinator agent over one agent per segment."""

from __future__ import annotations

import math
import operator
import warnings

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..config import EnvConfig, make_config
from ..engine import OneStep, record
from .single import NumpyArm
from .validation import as_action, as_discrete

COORDINATOR = "coordinator_0"
_REAL = "biuf"  # numpy dtype kinds an action may have (bool, integers, floats)


def segment_agent(i: int) -> str:
    return f"segment_{i}"


class SegmentedArmParallelEnv(ParallelEnv):
    """N segment agents with identical spaces, and ``coordinator_0`` that sets their sub-goals (with
    ``subgoal_source="coordinator"``; with ``"random"`` or ``"ik"`` the env sets them and the segments are all the
    agents).

    Build it with :func:`segmented_arm_env.parallel_env`; every keyword is an :class:`EnvConfig` field.
    """

    metadata = {"name": "segmented_arm_v0", "render_modes": ["rgb_array", "human"], "render_fps": 25,
                "is_parallelizable": True}

    def __init__(self, config: EnvConfig | None = None, **kwargs):
        self.cfg = cfg = make_config(config, **kwargs)
        self.render_mode = cfg.render_mode
        n = self.num_segments = cfg.num_segments
        self.segment_agents = [segment_agent(i) for i in range(n)]
        # a coordinator agent only where it sets the sub-goals ("random", "ik": the segments alone, homogeneous)
        self._coordinator = cfg.subgoal_source == "coordinator"
        self.possible_agents = [COORDINATOR, *self.segment_agents] if self._coordinator else list(self.segment_agents)
        base = cfg.subgoal_frame == "base"
        self._coord_reach = np.float32(cfg.arm.segment.reach if base else cfg.arm.reach)
        self._coord_bounds = (f"tip targets in each segment's base frame within +-{self._coord_reach:g}" if base
                              else f"world-frame tip targets within +-{self._coord_reach:g}")
        self._discrete = cfg.coordinator_action == "discrete"
        # the continuous action: (N, 3) tip targets, or the same flattened row-major ("continuous_flat")
        self._coord_shape = {"discrete": (), "continuous": (n, 3), "continuous_flat": (3 * n,)}[cfg.coordinator_action]
        self._coord_batch = (1, n, 3)
        self._seg_shape = (n, 6)
        # the segments' actions from the dict in one call (a tuple; one segment: None, a list of one)
        self._segment_getter = operator.itemgetter(*self.segment_agents) if n > 1 else None
        self.agents: list[str] = []
        self._arm = NumpyArm(cfg)
        self._engine = self._arm.engine
        local = cfg.subgoal_source != "coordinator" or cfg.subgoal_frame == "base"
        limits, shape = record.bounds(cfg.arm, cfg.subgoal_frame, local), record.Shape.of(cfg)
        segment_obs = record.space(shape.segment(), 1, limits)
        self.observation_spaces, self.action_spaces = {}, {}
        self._pixels = cfg.observation_mode == "pixels"
        if self._coordinator:
            self.observation_spaces[COORDINATOR] = record.space(shape.coordinator(), n, limits)
            if self._pixels:  # (the joint angles alone, and the cameras' images)
                from .pixels import pixel_spaces

                self.observation_spaces[COORDINATOR] = spaces.Dict(
                    {"observation": record.space(((record.FLAT[:1], 1),), n, limits), **pixel_spaces(cfg)})
            self.action_spaces[COORDINATOR] = (
                spaces.Discrete(len(self._engine.directions)) if cfg.coordinator_action == "discrete"
                else spaces.Box(-self._coord_reach, self._coord_reach, self._coord_shape, dtype=np.float32))
        segment_action = spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        self._n_discrete = len(self._engine.directions)
        for a in self.segment_agents:
            self.observation_spaces[a] = segment_obs
            self.action_spaces[a] = segment_action
        self.state_space = record.space(shape.state(), n, limits)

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
        rewards = {COORDINATOR: out.coordinator_reward} if self._coordinator else {}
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
            if not self._coordinator and isinstance(actions, dict) and len(actions) == len(self.agents) \
                    == len(self.possible_agents):
                get = self._segment_getter
                seg = np.array(get(actions) if get is not None else [actions[self.segment_agents[0]]])
                if seg.dtype.kind in _REAL and seg.shape == self._seg_shape:
                    seg = seg.astype(np.float64)
                    if math.isfinite(np.vdot(seg, seg)):
                        return seg[None], None
            elif isinstance(actions, dict) and len(actions) == len(self.agents) == len(self.possible_agents):
                get = self._segment_getter
                seg = np.array(get(actions) if get is not None else [actions[self.segment_agents[0]]])
                coord = np.asarray(actions[COORDINATOR])
                if seg.dtype.kind in _REAL and coord.dtype.kind in _REAL:  # (complex, text...: the slow path says so)
                    seg, coord = seg.astype(np.float64), coord.astype(np.float64, copy=False)
                    # (the finiteness of both from two dot products: a NaN, an inf or an overflow of huge values
                    # takes the slow path, which says which or accepts them)
                    if seg.shape == self._seg_shape and coord.shape == self._coord_shape \
                            and math.isfinite(np.vdot(seg, seg) + np.vdot(coord, coord)) \
                            and (not self._discrete or self._coord_ok(coord)):
                        # (one reshape to the engine's (1, N, 3); the discrete index as (1,) int64)
                        coord = coord.astype(np.int64)[None] if self._discrete else coord.reshape(self._coord_batch)
                        return seg[None], coord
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
        if not self._coordinator:
            return seg, None
        raw = actions[COORDINATOR]
        if self.cfg.coordinator_action == "discrete":
            coord = np.array([as_discrete(raw, self.action_spaces[COORDINATOR].n, COORDINATOR)])
        else:
            coord = as_action(raw, self._coord_shape, COORDINATOR, bounds=self._coord_bounds).reshape(1, -1, 3)
        return seg, coord

    def _observations(self) -> dict:
        segments, coordinator = self._engine.observations_one()
        obs = dict(zip(self.segment_agents, segments, strict=True))
        if self._coordinator:
            obs[COORDINATOR] = {"observation": self._arm.joint_angles(), **self._arm.pixels()} if self._pixels \
                else coordinator
        return obs

    def _infos(self, out: OneStep | None) -> dict:
        e = self._engine
        if out is None:  # after reset
            dists = e.target_distances()[0]
            dist, unstable, decided, collision = float(dists[-1]), False, False, False
            success = dist < self.cfg.goal_tolerance
            sub_d = dists[:-1].tolist()
            sub_r = [d < self.cfg.goal_tolerance for d in sub_d]
            acting = e.coordinated and bool(e.decision[0])
            clearance, failed = float(e.hazards.min_clearance[0]), e.hazards.failed_joints
        else:
            dist, success, unstable, decided, acting = out.distance, out.success, out.unstable, out.decided, out.acting
            sub_d, sub_r = out.subgoal_distance, out.subgoal_reached
            collision, clearance, failed = out.collision, out.min_clearance, out.failed_joints
        common = {"distance_to_goal": dist, "is_success": success, "physics_unstable": unstable,
                  "collision": collision, "min_clearance": clearance, "failed_joints": failed}
        infos = {}
        if self._coordinator:
            info = infos[COORDINATOR] = common.copy()
            info["acting"], info["decided"] = acting, decided
        for a, d, r in zip(self.segment_agents, sub_d, sub_r, strict=True):
            info = infos[a] = common.copy()  # (a copy and two items: half the cost of a literal)
            info["subgoal_distance"] = d
            info["subgoal_reached"] = r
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

    @property
    def obstacles(self) -> np.ndarray:
        """(M, 4) the episode's obstacles (fixed, then random or given), world frame: x, y, z, r."""
        e = self._engine
        hz = e.hazards
        return hz.spheres[0][hz.sphere_present[0] > 0].copy()
