"""Run a controller in a ``parallel_env``: episode statistics, and a GIF/MP4 of a rollout."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

import segmented_arm_env as sae
from segmented_arm_env.bench import markdown_table
from segmented_arm_env.views.multiagent import COORDINATOR


@dataclass
class EpisodeStats:
    seed: int
    success: bool
    final_error: float
    steps: int
    subgoals_reached: float  # fraction of segments within tolerance of their sub-goal at the end
    collided: bool = False  # a collision happened in the episode


def recording_env(make, **cfg) -> tuple:
    """An ``rgb_array`` ``parallel_env(**cfg)`` and the controller ``make(env)`` for it. A controller that would
    relay base-frame sub-goals through a world-frame env gets a base-frame env instead: a world-frame env holds, and
    draws, the plan's world points of each decision, while the segments chase targets that move with their bases."""
    env = sae.parallel_env(render_mode="rgb_array", **cfg)
    controller = make(env)
    if getattr(controller, "relay", None) is not None:
        env.close()
        env = sae.parallel_env(**{**cfg, "render_mode": "rgb_array", "subgoal_frame": "base"})
        controller = make(env)
    return env, controller


def run_episode(env, controller, seed: int, frames: list | None = None, options: dict | None = None) -> EpisodeStats:
    obs, _ = env.reset(seed=seed, options=options)
    controller.reset()
    steps, infos, collided = 0, {}, False
    if frames is not None:
        frames.append(env.render())
    while env.agents:
        obs, _, _, _, infos = env.step(controller.act(obs))
        steps += 1
        collided = collided or bool(infos[COORDINATOR]["collision"])
        if frames is not None:
            frames.append(env.render())
    segs = [infos[a] for a in infos if a.startswith("segment_")]
    return EpisodeStats(seed, bool(segs[0]["is_success"]), float(segs[0]["distance_to_goal"]), steps,
                        float(np.mean([s["subgoal_reached"] for s in segs])), collided)


HOLD = 12  # frames that repeat an episode's last frame in a recording (half a second at 25 fps)


def evaluate(env, controller, episodes: int, seed: int = 0, progress: bool = True, scene=None,
             frames: list | None = None) -> list[EpisodeStats]:
    """``episodes`` episodes of seeds ``seed, seed + 1, ...``; with ``scene`` (a ``parallel_env`` with obstacles
    and/or failures), each episode gets the obstacles and failed joints the scene draws for its seed, given to
    ``env``'s reset (so an env without obstacle slots simulates them unobserved, and every controller meets the
    same episodes). With ``frames``, every episode's frames are appended to it, each episode's last held for
    :data:`HOLD` frames."""
    def played(seed_k: int) -> EpisodeStats:
        own: list | None = None if frames is None else []
        stats = run_episode(env, controller, seed_k, own, options(seed_k))
        if own is not None:
            frames.extend(own + own[-1:] * HOLD)
        return stats

    def options(seed_k: int) -> dict | None:
        if scene is None:
            return None
        _, infos = scene.reset(seed=seed_k)
        return {"obstacles": scene.obstacles, "failed_joints": list(infos[COORDINATOR]["failed_joints"])}

    return [played(seed + k) for k in tqdm(range(episodes), disable=not progress, desc="episodes", leave=False)]


def summary(stats: list[EpisodeStats], num_segments: int) -> dict:
    return {
        "episodes": len(stats),
        "num_segments": num_segments,
        "success_rate": float(np.mean([s.success for s in stats])),
        "mean_final_error": float(np.mean([s.final_error for s in stats])),
        "mean_steps": float(np.mean([s.steps for s in stats])),
        "collision_rate": float(np.mean([s.collided for s in stats])),
    }


def video_path(path: str | Path) -> Path:
    """``path`` if a GIF or an MP4 (with ``imageio-ffmpeg``) can be written there, else a ``ValueError`` saying why."""
    path = Path(path)
    if path.suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: expected a .gif or .mp4 path, got {path.suffix or 'no extension'!r}")
    if path.suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError as exc:
            raise ValueError(f"{path}: writing .mp4 needs imageio-ffmpeg (pip install 'segmented-arm-env[video]'); "
                             "or write a .gif") from exc
    return path


def write_video(frames: list[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """A GIF, or an MP4 (needs ``imageio-ffmpeg``), of rgb frames."""
    import imageio.v2 as imageio

    path = video_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps)
    return path


def table(stats: list[EpisodeStats]) -> str:
    """Markdown table of episodes."""
    return markdown_table(["seed", "success", "final error", "steps", "sub-goals reached"],
                          [[s.seed, "yes" if s.success else "no", f"{s.final_error:.4f}", s.steps,
                            f"{s.subgoals_reached:.2f}"] for s in stats])


__all__ = ["EpisodeStats", "asdict", "evaluate", "run_episode", "summary", "table", "video_path", "write_video"]
