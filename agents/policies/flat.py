"""The flat baseline as a controller: one network (PPO or DQN) for all 6N joints, no hierarchy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from segmented_arm_env.engine.record import SEGMENT_CORE
from segmented_arm_env.views.multiagent import COORDINATOR, segment_agent

from ..algorithms.dqn import DQNConfig, q_network
from ..checkpoints import checkpoint_kind, load_checkpoint, policy_from_checkpoint
from .fields import SEGMENT_FIELDS, check_agents, coordinator_fields, coordinator_observation


def action_table(num_segments: int) -> torch.Tensor:
    """(12N + 1, 6N) joint actions of flat DQN in [-1, 1]: hold, then +/- one joint at a time."""
    dof = 6 * num_segments
    table = torch.zeros(2 * dof + 1, dof)
    idx = torch.arange(dof)
    table[1 + 2 * idx, idx] = 1.0
    table[2 + 2 * idx, idx] = -1.0
    return table


def greedy_actor(checkpoint: str | Path, device: str = "cpu"):
    """``act(obs (K, D)) -> (K, 6N)`` greedy joint steps of a flat DQN checkpoint, and its metadata."""
    data = load_checkpoint(checkpoint, "flat_dqn")
    table = action_table(int(data["num_segments"])).to(device)
    qnet = q_network(int(data["obs_dim"]), DQNConfig.from_dict(data["dqn_config"]).hidden, len(table))
    try:
        qnet.load_state_dict(data["q_state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {checkpoint}: Q-network weights do not match ({exc})") from exc
    qnet = qnet.to(device).eval()
    return (lambda x: table[qnet(x).argmax(-1)]), data


def flat_label(algo: str) -> str:
    """How evaluation names a flat controller of ``algo``: ``flat-ppo``, ``flat-td3``, ``flat-dagger``, ..."""
    return algo if algo.startswith("flat-") else f"flat-{algo}"


class FlatController:
    """A flat policy (PPO or DQN: one network for all 6N joints) playing a ``parallel_env`` of its N segments.

    Its input, ``FlatArmVecEnv``'s observation (joint angles 6N, tips 3N, goal 3, goal - end effector 3), is
    rebuilt from the PettingZoo observations (every segment's joint angles; the coordinator's tips, end effector
    and goal). Every segment gets its six commands; ``coordinator_0`` (a continuous coordinator) gets the current
    tips as sub-goals: the flat policy sets none, and they play no part in the global reward or success.
    """

    def __init__(self, checkpoint: str | Path = "default", num_segments: int = 4, device: str = "cpu"):
        if checkpoint_kind(checkpoint, "flat") == "flat_dqn":
            self._act, data = greedy_actor(checkpoint, device)
            trained, self.env_cfg, self.algo = int(data["num_segments"]), data["env_cfg"], "dqn"
        else:
            policy, meta = policy_from_checkpoint(checkpoint, device, "flat", num_segments)
            trained, self.env_cfg = int(meta["num_segments_trained"]), meta["env_cfg"]
            self.algo = meta.get("algo", "ppo")  # (rsl-rl's flat format: PPO, TD3, DDPG, the flat DAgger student)
            self._act = lambda x: policy(TensorDict({"policy": x}, batch_size=[x.shape[0]])).clamp(-1.0, 1.0)
        if num_segments != trained:
            raise ValueError(f"num_segments: this flat policy commands {6 * trained} joints ({trained} segments); "
                             f"got num_segments={num_segments} (a flat policy does not transfer to other N)")
        self.num_segments, self.device = num_segments, device
        self.agents = [segment_agent(i) for i in range(num_segments)]

    def reset(self) -> None:
        pass

    def observation(self, observations: dict) -> np.ndarray:
        """The flat observation (9N + 6,) from a PettingZoo observation dict."""
        n = self.num_segments
        check_agents(observations, self.agents, (COORDINATOR,))
        coord = coordinator_observation(observations, n).astype(np.float32)  # (it reads the arm's fields alone)
        for a in self.agents:
            x = np.asarray(observations[a])
            if x.ndim != 1 or x.shape[0] < SEGMENT_CORE:
                raise ValueError(f"observations[{a!r}]: expected a segment observation (its joint angles first) of "
                                 f"shape (>= {SEGMENT_CORE},), got {x.shape}")
        q = [np.asarray(observations[a], dtype=np.float32).reshape(-1)[SEGMENT_FIELDS["q"]] for a in self.agents]
        f = coordinator_fields(n)
        tips, ee, goal = coord[f["tips"]], coord[f["end_effector"]], coord[f["goal"]]
        obs = np.concatenate([*q, tips, goal, goal - ee])
        if obs.shape != (9 * n + 6,) or not np.isfinite(obs).all():
            raise ValueError(f"observations: expected finite segment observations starting with 6 joint angles, "
                             f"got shapes {[np.shape(observations[a]) for a in self.agents]}")
        return obs

    @torch.no_grad()
    def act(self, observations: dict) -> dict:
        n = self.num_segments
        obs = self.observation(observations)
        x = torch.as_tensor(obs, device=self.device)[None]
        joints = self._act(x)[0].cpu().numpy().reshape(n, 6)
        actions = dict(zip(self.agents, joints, strict=True))
        actions[COORDINATOR] = obs[6 * n : 9 * n].reshape(n, 3)  # the tips, in the flat observation
        return actions
