"""The engine's gathers: every observation and the state as one gather of the record's columns, and the record's
fields as named tensors (:meth:`Gathers.fields`: what agents read) (a mixin of
:class:`~segmented_arm_env.engine.ArmEngine`)."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .state import EngineState

Array = Any


class ArmFields(NamedTuple):
    """Every arm's record fields as named arrays (views of the live state: copy what you keep)."""

    q: Array  # (B, N, 6) joint angles
    tips: Array  # (B, N, 3) every segment tip, world frame
    goal: Array  # (B, 3) the global goal, world frame
    subgoal_world: Array  # (B, N, 3) the current sub-goals, world frame
    subgoal_local: Array  # (B, N, 3) ... each in its segment's base frame
    tip_local: Array  # (B, N, 3) every tip in its segment's base frame
    bases: Array  # (B, N, 3, 4) or (B, N, 4, 4): every segment's base frame (world), its top rows [R | t]
    deciding: Array  # (B,) bool: the coordinator's next action takes effect
    obstacles: Array | None  # (B, M, 4) x, y, z, r (world frame; zeros when absent); None: no obstacle slots
    present: Array | None  # (B, M) 1 where a slot holds an obstacle; None: no obstacle slots
    collided: Array | None  # (B,) bool: a collision so far in the episode; None while nothing is checked


class Gathers(EngineState):
    """Observations, state and named fields of an :class:`~segmented_arm_env.engine.ArmEngine`."""

    def _take(self, table: str) -> Array:
        """Columns ``table`` of the record (numpy's method: its function wrapper costs as much as the gather)."""
        if self.xp is np:
            return self.record.take(self.tables[table], axis=1)
        return self.xp.take(self.record, self.tables[table], axis=1)

    def _gather(self, table: str) -> Array:
        out = self._take(table)
        if out.dtype != self.obs_dtype:
            out = out.astype(self.obs_dtype) if self.xp is np else self.xp.astype(out, self.obs_dtype)
        return out

    def _coordinator_fields(self) -> None:
        rec, (acting, window, per_step) = self.record, self._window_columns
        if self.one_step_ok or (self.xp is np and self.b == 1):  # (one arm: two item writes)
            rec[0, acting] = self.coordinated and self.decision.item(0)
            rec[0, window] = self.since_decision.item(0) * per_step
            return
        rec[:, acting] = self.decision if self.coordinated else self._false
        rec[:, window] = self.since_decision * per_step

    def segment_observations(self) -> Array:
        """(B, N, D) every segment's observation (layout: :class:`~segmented_arm_env.engine.record.Record`)."""
        return self._gather("segment").reshape(self.b, self.n, -1)

    def coordinator_observations(self) -> Array:
        """(B, 6N + 8) the coordinator's observation."""
        self._coordinator_fields()
        return self._gather("coordinator")

    def observations(self) -> tuple[Array, Array]:
        """Both of the above from one gather (the single env's step)."""
        self._coordinator_fields()
        both = self._gather("both")
        cut = self.n * self.layout.segment.shape[1]
        return both[:, :cut].reshape(self.b, self.n, -1), both[:, cut:]

    def observations_one(self) -> tuple[np.ndarray, np.ndarray]:
        """Arm 0's (N, D) segment and (6N + 8,) coordinator observations, fresh float32 arrays (numpy: the single env's
        step, one gather from the record's row)."""
        self._coordinator_fields()
        table, cut, shape = self._both_one
        both = self.record[0].take(table).astype(self.obs_dtype)
        return both[:cut].reshape(shape), both[cut:]

    def states(self) -> Array:
        """(B, 12N + 4) the centralised state: a view of the record (copy it to keep it)."""
        self.record[:, self.layout.slices["progress"].start] = self.steps * (1.0 / self.cfg.max_cycles)
        return self.record[:, : self.layout.state_size]

    def fields(self) -> ArmFields:
        """The record's fields of every arm by name (:class:`ArmFields`): what agents read instead of attributes."""
        slots, hz = self.cfg.obstacle_slots_exist, self.hazards
        return ArmFields(self.q, self.tips, self.goal, self.subgoal_world, self.subgoal_local, self.tip_local,
                         self.bases, self.decision, hz.spheres if slots else None,
                         hz.sphere_present if slots else None, hz.collided if hz.checks else None)
