"""The multi-agent baselines' shared segment policy (MAPPO / IPPO) as a controller for a ``parallel_env``.

One rsl-rl actor drives every segment: its input is :func:`agents.policies.goal_setter.features` of its segment
(its angles and tip, the end effector, the goal, goal - end effector and how many segments follow, all in its own
base frame: N-agnostic), trained on the arm's global reach reward with no sub-goals and no coordinator
(:mod:`agents.train.marl`). The controller rebuilds those features from the PettingZoo observations: every
segment's joint angles (its base frame by the torch FK of the observed angles) and the goal in ``coordinator_0``'s
observation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from segmented_arm_env.config import make_config
from segmented_arm_env.robot.torch_kinematics import TorchArmFK
from segmented_arm_env.views.multiagent import COORDINATOR, segment_agent

from ..checkpoints import policy_from_checkpoint
from .fields import SEGMENT_FIELDS, coordinator_fields, coordinator_obs_size
from .goal_setter import FEATURES, observed_features


class MarlController:
    """A MAPPO / IPPO checkpoint playing every agent of a ``parallel_env`` of any N.

    ``act(observations)`` returns the shared policy's six commands for every ``segment_*`` agent and, for
    ``coordinator_0`` (a continuous coordinator), the current tips: this policy sets no sub-goals, and they play no
    part in the global reward or success. The checkpoint's episode length (``env_cfg["max_cycles"]``) is the one
    it was trained on.
    """

    def __init__(self, checkpoint: str | Path, num_segments: int = 4, device: str = "cpu"):
        self.policy, self.meta = policy_from_checkpoint(checkpoint, device, "marl", num_segments)
        if int(self.meta.get("obs_dim", -1)) != FEATURES:
            raise ValueError(f"checkpoint {checkpoint}: a policy over {self.meta.get('obs_dim')} inputs, not this "
                             f"version's {FEATURES} segment features: retrain it (segarm train mappo/ippo)")
        self.env_cfg, self.algo = dict(self.meta.get("env_cfg", {})), str(self.meta.get("algo", "marl"))
        self.num_segments, self.device = num_segments, device
        self.agents = [segment_agent(i) for i in range(num_segments)]
        self.fk = TorchArmFK(make_config(num_segments=num_segments).arm, dtype=torch.float64)
        self._goal = coordinator_fields(num_segments)["goal"]
        self._size = coordinator_obs_size(num_segments)

    def reset(self) -> None:
        pass

    def inputs(self, observations: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, FEATURES) policy inputs and (N, 3) world tips from a PettingZoo observation dict."""
        n = self.num_segments
        missing = [a for a in (COORDINATOR, *self.agents) if a not in observations]
        if missing:
            raise ValueError(f"observations: missing {missing} (this controller plays {COORDINATOR} and {n} "
                             f"segments: load it with the env's num_segments)")
        extra = [a for a in observations if str(a).startswith("segment_") and a not in self.agents]
        if extra:
            raise ValueError(f"observations: {extra} beyond the {n} segments this controller drives: load it with "
                             f"num_segments={n + len(extra)}")
        coord = np.asarray(observations[COORDINATOR], dtype=np.float64).reshape(-1)
        if coord.shape[0] < self._size:
            raise ValueError(f"observations[{COORDINATOR!r}]: expected at least {self._size} values for {n} "
                             f"segments, got shape {coord.shape}")
        q = np.stack([np.asarray(observations[a], dtype=np.float64).reshape(-1)[SEGMENT_FIELDS["q"]]
                      for a in self.agents])
        goal = coord[self._goal]
        if q.shape != (n, 6) or not (np.isfinite(q).all() and np.isfinite(goal).all()):
            raise ValueError(f"observations: expected finite segment observations starting with 6 joint angles, "
                             f"got shapes {[np.shape(observations[a]) for a in self.agents]}")
        x, chain = observed_features(self.fk, torch.as_tensor(q), torch.as_tensor(goal))
        return x[0], chain[0, 1:, :3, 3]

    @torch.no_grad()
    def act(self, observations: dict) -> dict:
        x, tips = self.inputs(observations)
        x = x.to(self.device)
        joints = self.policy(TensorDict({"policy": x}, batch_size=[x.shape[0]])).clamp(-1.0, 1.0).cpu().numpy()
        actions = dict(zip(self.agents, joints, strict=True))
        actions[COORDINATOR] = tips.numpy().astype(np.float32)  # (holds the sub-goals where the tips are)
        return actions


__all__ = ["MarlController"]
