"""DQN for the coordinator and the flat baseline: config, epsilon schedules, Q-network, replay, update, training loop.

Double DQN (the online net picks the next action, the target net values it), a hard-updated target network,
uniform replay, Huber loss, linear or exponential epsilon decay. :func:`learn` is the one training loop; what
differs between agents (the env, when an arm decides, what closes a transition) is a :class:`DQNTask`.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from ..curves import summary_writer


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

    @classmethod
    def from_dict(cls, data: dict) -> DQNConfig:
        """The config as stored in a checkpoint (``asdict``)."""
        return cls(**{**data, "hidden": tuple(data["hidden"])})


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


class Ring:
    """A FIFO ring buffer of named tensors, one row per sample (the oldest overwritten first): ``add`` and ``sample``
    in the order of ``shapes``."""

    def __init__(self, size: int, device: str | torch.device = "cpu", **shapes: tuple[int, ...]):
        self.data = [torch.zeros(size, *shape, device=device) for shape in shapes.values()]
        self.size, self.len, self.pos = size, 0, 0

    def add(self, *rows: torch.Tensor) -> None:
        rows = tuple(row[-self.size:] for row in rows)  # (more rows than fit: the newest)
        k = rows[0].shape[0]
        idx = (self.pos + torch.arange(k, device=self.data[0].device)) % self.size
        for store, row in zip(self.data, rows, strict=True):
            store[idx] = row.to(store)
        self.pos, self.len = (self.pos + k) % self.size, min(self.len + k, self.size)

    def sample(self, k: int, gen: torch.Generator) -> list[torch.Tensor]:
        idx = torch.randint(self.len, (k,), generator=gen, device=self.data[0].device)
        return [store[idx] for store in self.data]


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


class Outcome(NamedTuple):
    """What one env step of a :class:`DQNTask` gives the training loop."""

    closing: torch.Tensor | None  # (B,) rows whose transition ends with this step (None: every row)
    reward: torch.Tensor  # (B,) float
    next_state: torch.Tensor  # (B, D) the transitions' next states
    terminal: torch.Tensor  # (B,) float: 1 where the targets do not bootstrap
    successes: list[bool]  # of the episodes that ended in this step
    state: torch.Tensor  # (B, D) the state the next choice is made in (after resets)


class DQNTask(Protocol):
    """A batched env as DQN sees it: ``B`` arms, each choosing one of ``num_actions`` when it decides."""

    num_actions: int

    def observe(self) -> torch.Tensor:
        """(B, D) states."""

    def deciding(self) -> torch.Tensor | None:
        """(B,) the arms that choose an action in this step (None: all of them)."""

    def step(self, action: torch.Tensor, chosen: bool) -> Outcome:
        """One env step with the (B,) actions in force (``chosen``: some arm chose in this step)."""

    def distance(self) -> float:
        """Mean end-effector distance to the goal (logged)."""


def learn(task: DQNTask, qnet: nn.Module, optim: torch.optim.Optimizer, cfg: DQNConfig, gen: torch.Generator,
          start_step: int = 0, log_dir: str | None = None, tag: str = "dqn",
          save: Callable[[int], Path] | None = None, save_every: int | None = None, progress: bool = True,
          desc: str = "DQN") -> dict:
    """Train ``qnet`` for ``cfg.env_steps`` batched steps from ``start_step``; returns the training statistics.

    Exploration and replay sampling draw from ``gen``. ``log_dir``: TensorBoard scalars ``{tag}/epsilon``,
    ``episode_success``, ``loss``, ``distance_to_goal`` every 50 steps. ``save(env_steps)`` writes a checkpoint
    and returns its path: every ``save_every`` steps and at the end.
    """
    target = copy.deepcopy(qnet)
    state = task.observe()
    replay = Replay(cfg.buffer_size, state.shape[-1])
    writer = summary_writer(log_dir)
    b = cfg.num_arms
    action = torch.zeros(b, dtype=torch.long)
    successes, losses, t0 = [], [], time.time()
    end = start_step + cfg.env_steps
    for step in tqdm(range(start_step, end), disable=not progress, desc=desc):
        deciding = task.deciding()
        chosen = deciding is None or bool(deciding.any())
        if chosen:  # eps-greedy for the deciding arms, the others keep theirs
            with torch.no_grad():
                greedy = qnet(state).argmax(-1)
            explore = torch.rand(b, generator=gen) < epsilon(cfg, step)
            choice = torch.where(explore, torch.randint(task.num_actions, (b,), generator=gen), greedy)
            action = choice if deciding is None else torch.where(deciding, choice, action)
        out = task.step(action, chosen)
        if out.closing is None:
            replay.add(state, action, out.reward, out.next_state, out.terminal)
        elif bool(out.closing.any()):
            ids = torch.nonzero(out.closing)[:, 0]
            replay.add(state[ids], action[ids], out.reward[ids], out.next_state[ids], out.terminal[ids])
        successes += out.successes
        state = out.state
        if len(replay) >= cfg.learning_starts:
            losses.append(update(qnet, target, optim, replay.sample(cfg.batch_size, gen), cfg))
        if (step + 1) % cfg.target_update == 0:
            target.load_state_dict(qnet.state_dict())
        if save is not None and save_every and (step + 1) % save_every == 0 and step + 1 < end:
            save(step + 1)
        if writer is not None and (step + 1) % 50 == 0:
            writer.add_scalar(f"{tag}/epsilon", epsilon(cfg, step), step + 1)
            if successes:
                writer.add_scalar(f"{tag}/episode_success", float(np.mean(successes[-200:])), step + 1)
            if losses:
                writer.add_scalar(f"{tag}/loss", float(np.mean(losses[-50:])), step + 1)
            writer.add_scalar(f"{tag}/distance_to_goal", task.distance(), step + 1)
    result = {"env_steps": end, "arm_steps": cfg.env_steps * b, "episodes": len(successes),
              "wall_time_s": time.time() - t0,
              "train_success_last_200": float(np.mean(successes[-200:])) if successes else 0.0,
              "final_loss": float(np.mean(losses[-50:])) if losses else float("nan"), "checkpoint": None}
    if writer is not None:
        writer.close()
    if save is not None:
        result["checkpoint"] = str(save(end))
    return result
