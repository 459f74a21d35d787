"""segmented_arm_env: multi-agent RL for hyper-redundant arms of identical 6-DOF segments.

``parallel_env(**cfg)`` (PettingZoo ParallelEnv), ``env(**cfg)`` (AEC), ``raw_env(**cfg)`` (AEC, unwrapped),
``gymnasium.make("SegmentedArmReach-v0", ...)`` (flat), ``ArmSpec``/``SegmentSpec``/``ArmKinematics``.
"""

from __future__ import annotations

import os
import sys

if sys.platform.startswith("linux") and not any(os.environ.get(k) for k in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")):
    os.environ["MUJOCO_GL"] = "egl"  # headless: MuJoCo's offscreen rendering through EGL (set before mujoco loads)

import gymnasium
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .config import EnvConfig, default_config, make_config
from .robot.kinematics import ArmKinematics
from .robot.spec import ArmSpec, SegmentSpec
from .views.flat_env import SegmentedArmReachEnv
from .views.multiagent import COORDINATOR, SegmentedArmParallelEnv

__version__ = "0.1.0"


def parallel_env(**cfg) -> SegmentedArmParallelEnv:
    """The multi-agent env (PettingZoo ``ParallelEnv``); keywords are :class:`EnvConfig` fields."""
    return SegmentedArmParallelEnv(**cfg)


def raw_env(**cfg) -> parallel_to_aec_wrapper:
    """The AEC env without wrappers."""
    return parallel_to_aec_wrapper(parallel_env(**cfg))


def env(**cfg) -> OrderEnforcingWrapper:
    """The AEC env (``parallel_to_aec`` of :func:`parallel_env`)."""
    return OrderEnforcingWrapper(raw_env(**cfg))


def __getattr__(name: str):
    """The torch/rsl-rl views load on first use, so the single envs do not import torch."""
    if name in ("LocalSegmentsVecEnv", "FlatArmVecEnv"):
        from .views import vec_env

        return getattr(vec_env, name)
    raise AttributeError(f"module 'segmented_arm_env' has no attribute {name!r}")


if "SegmentedArmReach-v0" not in gymnasium.registry:
    gymnasium.register(id="SegmentedArmReach-v0", entry_point="segmented_arm_env.views.flat_env:SegmentedArmReachEnv",
                       max_episode_steps=None)

__all__ = [
    "COORDINATOR", "ArmKinematics", "ArmSpec", "EnvConfig", "FlatArmVecEnv", "LocalSegmentsVecEnv", "SegmentSpec",
    "SegmentedArmParallelEnv",
    "SegmentedArmReachEnv", "default_config", "env", "make_config", "parallel_env", "raw_env",
]
