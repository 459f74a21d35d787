"""Evaluation: the PettingZoo protocols (through a controller's ``act``), episode rollouts and videos, and the
batched evaluator of any checkpoint."""

from .batched import evaluate_batched, flat_episodes, reach_rollout
from .protocols import hold_and_move_last, local_subgoals, reach, reach_controller
from .rollout import EpisodeStats, evaluate, run_episode, summary, table, video_path, write_video

__all__ = ["EpisodeStats", "evaluate", "evaluate_batched", "flat_episodes", "hold_and_move_last", "local_subgoals",
           "reach", "reach_controller", "reach_rollout", "run_episode", "summary", "table", "video_path",
           "write_video"]
