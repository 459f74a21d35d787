"""Reach with failed joints: the reach task with four random joints stuck (unobserved) in every episode."""

from __future__ import annotations

from .reach import ReachTask, register


@register("failures")
class FailureTask(ReachTask):
    """Reach with ``joint_failures`` (default 4) random joints failed at reset (``"stuck"``, unobserved)."""

    defaults = {"joint_failures": 4, "failure_mode": "stuck"}
