"""The local pre-training task: every segment chases random sub-goals, each the tip of a random configuration of
that segment alone, drawn and held in the segment's own base frame (so it stays feasible whatever the other segments
do), redrawn ``subgoal_hold`` steps after it was reached or ``subgoal_timeout`` steps after it was drawn.

The random sub-goals (``subgoal_source="random"``) are the functions below; the engine calls them under any task.
"""

from __future__ import annotations

from typing import Any

from .. import maths
from .base import Task, register

Array = Any


@register("local")
class LocalTask(Task):
    """Random sub-goals, a progress reward (targets are redrawn when reached, held a few steps first) and no end
    on reaching the global goal."""

    defaults = {"subgoal_source": "random", "reward_mode": "progress", "subgoal_hold": 5,
                "terminate_on_success": False}


def draw(engine, k: int) -> Array:
    """(k, 3) tips of random configurations of one segment, in its own base frame."""
    return engine.segment_frames_fn(engine.sample_q(k, 6))[:, :3, 3]


def reset(engine, ids: Array) -> None:
    """New random sub-goals for every segment of the arms ``ids``."""
    engine.subgoal_local[ids] = draw(engine, ids.shape[0] * engine.n).reshape(ids.shape[0], engine.n, 3)


def after_step(engine, reached: Array) -> None:
    """Count reached and timed-out sub-goals and redraw the due ones (their world points, errors and progress
    baselines too)."""
    xp, cfg = engine.xp, engine.cfg
    engine.subgoal_age = engine.subgoal_age + 1
    # (counters are zeroed by a product with a mask: cheaper than torch's where with a scalar)
    engine.subgoal_streak = (engine.subgoal_streak + 1) * reached
    engine.subgoal_hits = engine.subgoal_hits + (reached & ~engine.subgoal_met)
    engine.subgoal_met = engine.subgoal_met | reached
    renew = (engine.subgoal_streak > cfg.subgoal_hold) | (engine.subgoal_age >= cfg.subgoal_timeout)
    engine.subgoal_misses = engine.subgoal_misses + (renew & ~engine.subgoal_met)
    rows = xp.nonzero(renew.reshape(-1))[0]
    if not rows.shape[0]:
        return
    arm, seg = rows // engine.n, rows % engine.n
    new = draw(engine, rows.shape[0])
    engine.subgoal_local[arm, seg] = new
    keep = ~renew
    engine.subgoal_age = engine.subgoal_age * keep
    engine.subgoal_streak = engine.subgoal_streak * keep
    engine.subgoal_met = engine.subgoal_met & keep
    engine.subgoal_world[arm, seg] = maths.to_world(engine.bases[arm, seg], new)
    error = new - engine.tip_local[arm, seg]
    engine.error[arm, seg] = error
    if engine.progress:  # (a copy: prev_dist is this step's distances, which the step returns)
        engine.prev_dist = xp.asarray(engine.prev_dist, copy=True)
        engine.prev_dist[arm, seg] = maths.norm(error)
