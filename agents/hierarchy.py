"""The hierarchy on the batched engine: a coordinator plans sub-goals, the shared local policy drives segments.

``reach_rollout`` runs one reach episode in each of B arms at once (the global task of the PettingZoo env,
same engine): the fast way to evaluate a coordinator + local policy pair, and the loop the learned
coordinators train in.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict

from segmented_arm_env.config import make_config
from segmented_arm_env.vec_env import TorchArm

Plan = Callable[[object], torch.Tensor]  # engine -> (B, N, 3) world-frame sub-goals


def local_actions(policy, engine) -> torch.Tensor:
    """(B, N, 6) actions of the shared local policy for every segment of every arm."""
    obs = engine.segment_observations()
    b, n, d = obs.shape
    out = policy(TensorDict({"policy": obs.reshape(b * n, d)}, batch_size=[b * n]))
    return out.clamp(-1.0, 1.0).reshape(b, n, 6).to(engine.dtype)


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
