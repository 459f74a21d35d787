"""DQN pieces shared by the coordinator and the flat baseline: config, epsilon schedules, Q-network, replay, update.

Double DQN (the online net picks the next action, the target net values it), a hard-updated target network,
uniform replay, Huber loss, linear or exponential epsilon decay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class DQNConfig:
    num_arms: int = 128
    env_steps: int = 6000  # batched env steps (x num_arms arm-steps)
    buffer_size: int = 100_000
    batch_size: int = 256
    learning_rate: float = 2.5e-4  # the paper's 0.25e-3
    gamma: float = 0.99  # the paper's discount, per decision
    hidden: tuple[int, ...] = (128, 128)
    target_update: int = 250  # env steps between hard target-network updates
    learning_starts: int = 1000  # transitions in the buffer before updates begin
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay: int = 3000  # env steps from eps_start to eps_end (linear) or e-folding time (exponential)
    eps_schedule: str = "linear"  # or "exponential"
    double_q: bool = True
    max_grad_norm: float = 10.0

    def __post_init__(self) -> None:
        if self.eps_schedule not in ("linear", "exponential"):
            raise ValueError(f"eps_schedule: expected 'linear' or 'exponential', got {self.eps_schedule!r}")


def epsilon(cfg: DQNConfig, step: int) -> float:
    """Exploration rate after ``step`` env steps."""
    if cfg.eps_schedule == "linear":
        return cfg.eps_end + (cfg.eps_start - cfg.eps_end) * max(0.0, 1.0 - step / cfg.eps_decay)
    return cfg.eps_end + (cfg.eps_start - cfg.eps_end) * math.exp(-step / cfg.eps_decay)


def q_network(obs_dim: int, hidden: tuple[int, ...], n_actions: int) -> nn.Sequential:
    layers, last = [], obs_dim
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ReLU()]
        last = h
    return nn.Sequential(*layers, nn.Linear(last, n_actions))


class Replay:
    """Uniform replay of (s, a, r, s', done) on fixed tensors."""

    def __init__(self, size: int, obs_dim: int):
        self.s = torch.zeros(size, obs_dim)
        self.s2 = torch.zeros(size, obs_dim)
        self.a = torch.zeros(size, dtype=torch.long)
        self.r = torch.zeros(size)
        self.d = torch.zeros(size)
        self.size, self.pos, self.full = size, 0, False

    def __len__(self) -> int:
        return self.size if self.full else self.pos

    def add(self, s, a, r, s2, d) -> None:
        idx = (self.pos + torch.arange(s.shape[0])) % self.size
        self.s[idx], self.a[idx], self.r[idx], self.s2[idx], self.d[idx] = s, a, r, s2, d
        self.full = self.full or self.pos + s.shape[0] >= self.size
        self.pos = int(idx[-1] + 1) % self.size

    def sample(self, n: int, generator: torch.Generator):
        idx = torch.randint(len(self), (n,), generator=generator)
        return self.s[idx], self.a[idx], self.r[idx], self.s2[idx], self.d[idx]


def update(qnet, target, optim, batch, cfg: DQNConfig) -> float:
    s, a, r, s2, d = batch
    with torch.no_grad():
        if cfg.double_q:  # the online net picks, the target net evaluates
            nxt = target(s2).gather(1, qnet(s2).argmax(-1, keepdim=True))[:, 0]
        else:
            nxt = target(s2).max(-1).values
        y = r + cfg.gamma * (1.0 - d) * nxt
    q = qnet(s).gather(1, a[:, None])[:, 0]
    loss = nn.functional.smooth_l1_loss(q, y)
    optim.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(qnet.parameters(), cfg.max_grad_norm)
    optim.step()
    return loss.item()
