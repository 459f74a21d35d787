"""The Gymnasium view: one agent commands all 6N joints (the conventional flat baseline)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .. import maths
from ..config import EnvConfig, make_config
from ..engine import record
from ..tasks import base as terms
from .single import NumpyArm
from .validation import as_action


class SegmentedArmReachEnv(gym.Env):
    """Reach a random goal with the whole arm. GoalEnv-style dict observation, for HER.

    ``observation``: joint angles (6N), every tip position (3N, world frame), then the obstacle slots and health
    flags where the env has them (:meth:`segmented_arm_env.engine.record.Shape.flat`); ``achieved_goal``: the end
    effector; ``desired_goal``: the global goal. ``observation_mode="pixels"``: ``observation`` is the joint angles
    alone, and ``pixels`` (and ``depth``) the three cameras' images (:mod:`segmented_arm_env.views.pixels`). Rewards
    are the task's reward terms on the goal, as in the multi-agent env.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}

    def __init__(self, config: EnvConfig | None = None, **kwargs):
        self.cfg = cfg = make_config(config, **kwargs)
        if cfg.reward_mode == "progress":
            raise ValueError("reward_mode: the GoalEnv reward must be a function of the goals; use 'dense' or "
                             "'sparse' here ('progress' needs the previous distance)")
        self.render_mode = cfg.render_mode
        n = cfg.num_segments
        self._arm = NumpyArm(cfg, subgoals=False)
        self._engine = self._arm.engine
        limits = record.bounds(cfg.arm)
        goal = record.box(record.FLAT[1:2], 1, limits)
        self._pixels = cfg.observation_mode == "pixels"
        if self._pixels:  # (the joint angles alone, and the cameras' images)
            from .pixels import pixel_spaces

            observation, extra = record.space(((record.FLAT[:1], 1),), n, limits), pixel_spaces(cfg)
        else:
            observation, extra = record.space(record.Shape.of(cfg).flat(), n, limits), {}
        self.observation_space = spaces.Dict({"observation": observation, "achieved_goal": goal,
                                              "desired_goal": goal, **extra})
        self.action_space = spaces.Box(-1.0, 1.0, (6 * n,), dtype=np.float32)

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray | float:
        """Vectorised reward of (..., 3) achieved/desired goals (GoalEnv convention, for HER relabelling); the
        collision penalty too where ``info`` (a dict, or an array of them) has ``collision``."""
        d = maths.distance(np.asarray(achieved_goal, dtype=float), np.asarray(desired_goal, dtype=float))
        tol = self.cfg.goal_tolerance
        collision = None
        if isinstance(info, dict) and "collision" in info:
            collision = np.asarray(info["collision"])
        elif isinstance(info, (list, tuple, np.ndarray)) and len(info) and isinstance(np.ravel(info)[0], dict):
            collision = np.array([i.get("collision", False) for i in np.ravel(info)]).reshape(np.shape(info))
        return terms.total(self._engine.target_terms, terms.Inputs(d, d < tol, None, tol, None, collision))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        opts = self._arm.parse_options(options)  # (checked before anything changes, the generator included)
        saved = self._np_random, self._np_random_seed
        super().reset(seed=seed)
        self._arm.np_random = self.np_random  # one generator: gymnasium's
        try:
            self._arm.start(opts)
        except ValueError:
            self._np_random, self._np_random_seed = saved
            self._arm.np_random = self._np_random
            raise
        e, hz = self._engine, self._engine.hazards
        d = float(e.target_distances()[0, -1])
        return self._obs(), {"is_success": d < self.cfg.goal_tolerance, "distance_to_goal": d,
                             "physics_unstable": False, "collision": False, "min_clearance": float(hz.min_clearance[0]),
                             "failed_joints": hz.failed_joints}

    def step(self, action):
        a = as_action(action, self.action_space.shape, "action")
        out = self._engine.step(a.reshape(1, self.cfg.num_segments, 6))
        info = {"is_success": bool(out.success[0]), "distance_to_goal": float(out.distance[0]),
                "physics_unstable": bool(out.unstable[0]), "collision": bool(out.collision[0]),
                "min_clearance": float(out.min_clearance[0]), "failed_joints": self._engine.hazards.failed_joints}
        if out.unstable[0]:
            warnings.warn("MuJoCo became unstable; the episode is truncated (info['physics_unstable'])",
                          RuntimeWarning, stacklevel=2)
        obs = self._obs()
        # the GoalEnv contract, bit for bit: the reward is compute_reward of the observation's own (float32) goals
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, bool(out.terminated[0]), bool(out.truncated[0]), info

    def _obs(self) -> dict:
        e = self._engine
        obs = {
            "observation": self._arm.joint_angles() if self._pixels else
            e.record[0].take(e.layout.flat_obs).astype(np.float32),
            "achieved_goal": e.tips[0, -1].astype(np.float32),
            "desired_goal": e.goal[0].astype(np.float32),
        }
        return {**obs, **self._arm.pixels()} if self._pixels else obs

    def render(self):
        return self._arm.render()

    def close(self) -> None:
        self._arm.close()
