"""The coordinator's batched view: B arms whose segments a frozen local policy drives, their sub-goals the action.

What coordinator learners (DQN, PPO, the learned goal-setter) and batched evaluations train and run through,
instead of driving the engine in their own loop.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict

from ..engine.observations import ArmFields
from .vec_env import ArmVecEnv

Observe = Callable[[ArmFields], torch.Tensor]


class DecisionVecEnv(ArmVecEnv):
    """rsl-rl ``VecEnv`` of the coordinator over a frozen local policy: one row per arm.

    ``local``: the local policy, ``(B, N, D)`` segment observations -> ``(B, N, 6)`` actions (run without
    gradients). ``step(subgoals)`` takes every arm's sub-goals ``(B, N, 3)`` in the frame of ``subgoal_frame``
    (world, or each segment's base frame), applied in the arms that decide in this step (:attr:`deciding`) and
    ignored in the others; ``None``: no new sub-goals. The reward is the coordinator's: the window's global reward,
    paid when the window closes. Observation ``policy``: ``observe(fields)`` (default: the coordinator observation of
    the record). ``extras``: ``time_outs``, ``log``, ``outcome`` (the step's per-arm outcome,
    :class:`~segmented_arm_env.engine.StepResult`, before the resets), ``decided`` (the arms whose sub-goals were
    applied), ``closed`` (their window closed: a decision is due or the episode ended), ``terminal``, ``collided``
    (whether each episode collided so far, before the resets; None while nothing is checked) and, where
    :attr:`final` is set (a callable like ``observe``), ``final_observation``: it, of every arm before the finished
    ones were reset. ``auto_reset=False``: finished arms are not reset but go on stepping (fixed-length rollouts).
    """

    def __init__(self, num_envs: int, num_segments: int = 4, local: Callable | None = None, device="cpu",
                 seed: int = 0, observe: Observe | None = None, final: Observe | None = None, auto_reset: bool = True,
                 **cfg):
        super().__init__(num_envs, num_segments, device, seed, subgoals=True,
                         **{**cfg, "subgoal_source": "coordinator", "coordinator_action": "continuous"})
        if local is None:
            raise TypeError("DecisionVecEnv: local (the frozen local policy, observations -> actions) is required")
        self.local, self.observe, self.final, self.auto_reset = local, observe, final, auto_reset
        self.num_actions = 3 * self.num_segments

    @property
    def deciding(self) -> torch.Tensor:
        """(B,) the arms whose sub-goals the next step applies."""
        return self.engine.decision

    def get_observations(self) -> TensorDict:
        obs = (self.engine.coordinator_observations() if self.observe is None
               else self.observe(self.engine.fields()))
        return TensorDict({"policy": obs}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor | None):
        e = self.engine
        decided = e.decision.clone()
        with torch.no_grad():  # (not inference_mode: the engine's state is written in place after resets)
            out = e.step(self.local(e.segment_observations()).to(e.dtype), actions)
        collided = e.hazards.collided.clone() if e.hazards.checks else None
        final = None if self.final is None else self.final(e.fields())
        done, time_outs, log = self._finish(out, self.auto_reset)
        extras = {"time_outs": time_outs, "log": log, "outcome": out, "decided": decided, "closed": e.decision | done,
                  "terminal": out.terminated, "collided": collided}
        if final is not None:
            extras["final_observation"] = final
        return self.get_observations(), out.coordinator_reward.float(), done, extras


__all__ = ["DecisionVecEnv"]
