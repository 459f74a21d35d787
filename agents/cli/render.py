"""``segarm render``: a GIF/MP4 of one reach episode of a checkpoint (or the scripted reference)."""

from __future__ import annotations

import json

from ..evaluation.protocols import reach_controller
from ..evaluation.rollout import recording_env, run_episode, video_path, write_video


def run(args) -> int:
    video_path(args.out)  # (a bad path fails before the rollout)
    make, env_cfg, info = reach_controller(args.checkpoint, args.num_segments)
    env, controller = recording_env(make, num_segments=args.num_segments, backend=args.backend,
                                    render_width=args.width, render_height=args.height, **env_cfg)
    frames: list = []
    stats = run_episode(env, controller, args.seed, frames)
    env.close()
    path = write_video(frames, args.out, fps=args.fps)
    print(json.dumps({"out": str(path), "frames": len(frames), "checkpoint": str(args.checkpoint),
                      "num_segments": args.num_segments, "backend": args.backend, "seed": args.seed,
                      "success": stats.success, "final_error": stats.final_error, "steps": stats.steps, **info}))
    return 0
