"""The hierarchy on the batched engine: a coordinator plans sub-goals, the shared local policy drives segments.

``reach_rollout`` runs one reach episode in each of B arms at once (the global task of the PettingZoo env,
same engine): the fast way to evaluate a coordinator + local policy pair, and the loop the learned
coordinators train in.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDict

from segmented_arm_env import task
from segmented_arm_env.config import make_config
from segmented_arm_env.vec_env import TorchArm

Plan = Callable[[object], torch.Tensor]  # engine -> (B, N, 3) world-frame sub-goals


def local_actions(policy, engine) -> torch.Tensor:
    """(B, N, 6) actions of the shared local policy for every segment of every arm."""
    obs = engine.segment_observations()
    b, n, d = obs.shape
    out = policy(TensorDict({"policy": obs.reshape(b * n, d)}, batch_size=[b * n]))
    return out.clamp(-1.0, 1.0).reshape(b, n, 6).to(engine.dtype)


def with_subgoals(obs: np.ndarray, sub_local: np.ndarray) -> np.ndarray:
    """One arm's segment observations (N, D) with every sub-goal replaced by ``sub_local`` (N, 3), each in its
    segment's base frame: the error, the sub-goal and the neighbour slots are recomputed, the rest is kept."""
    depth = (obs.shape[1] - task.SEGMENT_CORE) // (2 * task.SLOT_SIZE)
    f = task.SEGMENT_FIELDS
    return task.segment_observations(obs[:, f["q"]], obs[:, f["tip"]], sub_local, depth)


class Relay:
    """Base-frame sub-goals carried from a controller's coordinator to its own segments, in a world-frame env.

    The env applies a coordinator action only at its decisions and judges "reached" against world points, which
    these sub-goals are not; so the relay keeps the base-frame env's rules itself: the segments start by holding
    their tips, act on the sub-goals in force, and a new plan takes effect from the next step; a plan is due every
    ``period`` steps or once every segment is within ``tolerance`` of its target (the env's defaults). Each
    segment gets its target by a rewrite of its observation (:func:`with_subgoals`). Measured: the same timing
    as the env matters (16 segments: 87% of goals; acting on a plan in the step it is made, 57%).
    """

    def __init__(self, period: int = 10, tolerance: float = 0.05):
        self.period, self.tolerance = period, tolerance
        self.reset()

    def reset(self) -> None:
        self.targets: np.ndarray | None = None
        self.age = 0

    def step(self, segments: np.ndarray) -> tuple[np.ndarray, bool]:
        """The env's (N, D) segment observations relabelled with the targets in force, and whether a plan is due."""
        if self.targets is None:
            self.targets = segments[:, task.SEGMENT_FIELDS["tip"]].copy()  # hold the pose until the coordinator speaks
        relabelled = with_subgoals(segments, self.targets)
        reached = bool((np.linalg.norm(relabelled[:, task.SEGMENT_FIELDS["error"]], axis=-1) < self.tolerance).all())
        self.age += 1
        return relabelled, reached or self.age >= self.period

    def plan(self, targets: np.ndarray) -> None:
        """New (N, 3) base-frame targets, in force from the next step."""
        self.targets, self.age = np.asarray(targets, dtype=np.float32), 0


@torch.inference_mode()
def reach_rollout(plan: Plan, policy, num_segments: int, num_arms: int = 256, seed: int = 0,
                  device: str = "cpu", **cfg) -> dict:
    """One reach episode per arm; success = end effector within tolerance before ``max_cycles``."""
    cfg = make_config(num_segments=num_segments, subgoal_source="coordinator", coordinator_action="continuous",
                      terminate_on_success=False, **cfg)
    engine = TorchArm(cfg, num_arms, device, seed=seed).engine
    success = torch.zeros(num_arms, dtype=torch.bool, device=engine.device)
    final = torch.zeros(num_arms, dtype=engine.dtype, device=engine.device)
    steps = torch.full((num_arms,), cfg.max_cycles, device=engine.device)
    for t in range(cfg.max_cycles):
        coord = plan(engine) if bool(engine.decision.any()) else None
        out = engine.step(local_actions(policy, engine), coord)
        new = out.success & ~success
        final = torch.where(new | ~success, out.distance, final)  # frozen at the first success
        steps = torch.where(new, t + 1, steps)
        success |= out.success
    return {"task": "reach", "num_segments": num_segments, "episodes": num_arms, "seed": seed,
            "success_rate": float(success.float().mean()), "mean_final_error": float(final.mean()),
            "mean_steps": float(steps.float().mean())}
