"""The shared local policy: one rsl-rl actor for every segment of an arm of any N."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from segmented_arm_env.engine import record
from segmented_arm_env.views.multiagent import segment_agent

from ..checkpoints import policy_from_checkpoint
from .fields import check_agents

EXTRA = record.size(record.OBSTACLE_SLOT, 1)  # an obstacle slot, or the health flags, after the trained fields
assert record.size(record.HEALTH, 1) == EXTRA


def local_actions(policy, observations: torch.Tensor) -> torch.Tensor:
    """(B, N, 6) actions of the shared local policy for every segment of every arm, from their (B, N, D) observations
    (a batched view's ``local``: ``functools.partial(local_actions, policy)``)."""
    obs = observations[..., : policy.obs_dim]  # (obstacle slots or health flags may follow)
    b, n, d = obs.shape
    out = policy(TensorDict({"policy": obs.reshape(b * n, d)}, batch_size=[b * n]))
    return out.clamp(-1.0, 1.0).reshape(b, n, 6)


class LocalController:
    """The shared local policy for every ``segment_*`` agent of a ``parallel_env`` of any N.

    ``act(observations)`` returns actions for the segments only: the sub-goals come from whoever plays
    ``coordinator_0`` (add its action to the dict before stepping).
    """

    def __init__(self, checkpoint: str | Path, num_segments: int, device: str = "cpu", kind: str = "local"):
        self.policy, self.meta = policy_from_checkpoint(checkpoint, device, kind, num_segments)
        self.num_segments, self.device = num_segments, device
        self.agents = [segment_agent(i) for i in range(num_segments)]

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(K, D) segment observations -> (K, 6) actions in [-1, 1]."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        out = self.policy(TensorDict({"policy": x}, batch_size=[x.shape[0]]))
        return out.clamp(-1.0, 1.0).cpu().numpy()

    def check(self, observations: dict) -> np.ndarray:
        """(N, D) segment observations from a PettingZoo dict; a ``ValueError`` names what is missing or wrong (a
        ``TypeError`` what is not a dict)."""
        check_agents(observations, self.agents)
        dim = int(self.meta["obs_dim"])
        try:
            obs = np.array([observations[a] for a in self.agents], dtype=np.float32)
            # (obstacle slots and health flags may follow the fields it was trained on: it reads those alone)
            extra = obs.shape[1] - dim if obs.ndim == 2 else -1
            ok = obs.shape[0] == self.num_segments and extra >= 0 and extra % EXTRA == 0 and np.isfinite(obs).all()
        except (TypeError, ValueError):
            ok = False
        if not ok:  # (say which agent's observation is wrong, and how)
            for a in self.agents:
                x = np.asarray(observations[a])
                numeric = (x.ndim == 1 and x.shape[0] >= dim and (x.shape[0] - dim) % EXTRA == 0
                           and np.issubdtype(x.dtype, np.number))
                if not numeric or not np.isfinite(x).all():
                    got = "NaN or inf" if numeric else f"{x.dtype} of shape {x.shape}"
                    raise ValueError(f"observations[{a!r}]: expected a finite float array of shape ({dim},), got {got}")
            raise ValueError(f"observations: expected {self.num_segments} finite float arrays of shape ({dim},)")
        return obs[:, :dim]

    def act(self, observations: dict) -> dict:
        return dict(zip(self.agents, self.act_batch(self.check(observations)), strict=True))
