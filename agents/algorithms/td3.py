"""DDPG and TD3 over the arms of a batched env, with the humanoid study's adaptive exploration.

One implementation with flags (:class:`TD3Config`, :func:`config`): TD3 (Fujimoto et al., 2018) has twin critics
whose smaller value is the target (clipped double Q), target policy smoothing (clipped Gaussian noise on the target
action) and delayed actor and target updates; DDPG (Lillicrap et al., 2016) has one critic, no smoothing, and moves
the actor and the targets at every gradient step. Both: a deterministic tanh actor, soft (Polyak) target updates,
uniform replay (:class:`~agents.algorithms.dqn.Ring`), and per env step one batched action of every arm, then
``updates`` gradient steps. :func:`learn` is the training loop on ``FlatArmVecEnv`` (one row per arm, 6N actions).

Exploration (``TD3Config.exploration``):

- ``"fixed"``: the actor's action plus Gaussian noise N(0, ``action_noise``^2), clipped to [-1, 1]; with
  ``fixed_epsilon`` > 0 (default 0: the noise alone) also a uniformly random action with that constant probability
  (a constant-eps control for the adaptive rule).
- ``"adaptive"``: the same, and in addition each arm takes, at each step, a uniformly random action in [-1, 1]^6N
  with probability eps = 1 / max(1, Q(s, pi(s))) (:func:`adaptive_epsilon`). This is the humanoid study's rule
  (seed 002, section 4.3: eps-greedy with eps = 1 / max(1, V(s)), Eq. 7, implemented for an actor-critic as
  eps = 1 / max(1, Q(s, argmax_a Q(s, a))), Eq. 8, the actor standing for the argmax), taken per arm and step from
  the critic (TD3: the smaller twin, the value its targets trust; DDPG: its one critic).

Why Q goes into the rule as it is, unshifted and unscaled: the study's reward is the difference of a potential,
r = -(AccelZ(s') - AccelZ(s)), positive while the torso rises toward vertical, so its Q is the predicted
discounted gain still to come: about 9.8 (m/s^2, gravity) at the start, about 0 once up. Its eps is then ~0.1 while
much is to be gained, and 1 where little is left or where the critic knows nothing yet (Q ~ 0). The flat env's
reward, ``reward_mode="progress"`` (``agents.train.flat.FLAT_ENV``, the default here), is of the same kind:
``progress_scale`` (10) per metre gained toward the goal, plus ``success_bonus`` (1) on reaching it, so Q(s, pi(s))
is again the predicted gain to the goal, ~10 d + 1 for a goal d metres away: about 10 (6 DOF) to 20 (12 DOF) from
the start, the study's order. No shift or scale is needed to make the rule the study's. Rewards that are costs, not
gains (``reward_mode="dense"``: minus the distance at every step; ``"sparse"``: -1 until reached), give Q < 1 almost
everywhere, so eps = 1 (a random policy): adaptive exploration refuses them (:func:`check_reward`). In practice eps
starts at 1 (an untrained critic's Q is ~0: uniform random actions, much as TD3's usual random warm-up) and falls
as the critic learns the gains (benchmarks/studies/td3_exploration.py: to ~0.5 at 12 DOF in 256k arm-steps).

Time-outs are terminal in the targets, as in flat DQN: the flat observation carries no clock, and the env hands back
each finished arm's reset observation, not its last one.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict
from torch import nn
from tqdm import tqdm

from ..curves import summary_writer
from .dqn import Ring, q_network

Exploration = Literal["fixed", "adaptive"]
Algo = Literal["td3", "ddpg"]


@dataclass
class TD3Config:
    num_arms: int = 64
    env_steps: int = 3000  # batched env steps (x num_arms arm-steps)
    buffer_size: int = 200_000
    batch_size: int = 256
    learning_rate: float = 3e-4  # actor and critics (Adam)
    gamma: float = 0.99
    tau: float = 0.005  # soft target updates
    hidden: tuple[int, ...] = (256, 256)
    learning_starts: int = 5000  # transitions in the buffer before updates begin
    updates: int = 1  # gradient steps per env step
    action_noise: float = 0.1  # std of the Gaussian exploration noise (action units, [-1, 1])
    exploration: Exploration = "fixed"
    fixed_epsilon: float = 0.0  # "fixed": the constant probability of a uniformly random action (0: the noise alone)
    twin: bool = True  # TD3: two critics, the smaller target
    policy_delay: int = 2  # TD3: the actor and the targets move every this many critic steps
    target_noise: float = 0.2  # TD3: target policy smoothing (0: none)
    noise_clip: float = 0.5
    log_every: int = 100  # env steps between history rows
    # the goal-conditioned learner on the binary reward (agents/algorithms/her.py; off by default):
    episode_length: int = 50  # env steps per episode, every arm's at once (the Fetch study's 50)
    her: int = 0  # hindsight goals per transition (future strategy): a goal is relabelled w.p. her / (her + 1)
    demonstrations: int = 0  # episodes of the teacher in the demonstration buffer (0: none)
    demo_batch: int = 128  # demonstration rows beside batch_size replay rows in every gradient step
    bc_weight: float = 1.0  # the behaviour-cloning loss's weight beside the scale-free Q term
    q_filter: bool = True  # clone a demonstrated action only where the critic rates it above the actor's
    curiosity: float = 0.0  # eta of the forward model's bonus eta / 2 * ||s2_hat - s2||^2 (0: none)
    action_l2: float = 0.0  # the actor's penalty on mean(pi(s)^2) (HER's reference code: 1)

    def __post_init__(self) -> None:
        if self.exploration not in ("fixed", "adaptive"):
            raise ValueError(f"exploration: expected 'fixed' or 'adaptive', got {self.exploration!r}")
        if not 0.0 <= self.fixed_epsilon <= 1.0:
            raise ValueError(f"fixed_epsilon: expected a probability in [0, 1], got {self.fixed_epsilon}")
        if self.policy_delay < 1 or self.log_every < 1:
            raise ValueError(f"policy_delay, log_every: expected >= 1, got {self.policy_delay}, {self.log_every}")
        for name in ("episode_length", "demo_batch"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")
        for name in ("her", "demonstrations", "bc_weight", "curiosity", "action_l2"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, data: dict) -> TD3Config:
        """The config as stored in a checkpoint (``asdict``)."""
        return cls(**{**data, "hidden": tuple(data["hidden"])})


ALGOS: dict[str, dict] = {"td3": {}, "ddpg": {"twin": False, "policy_delay": 1, "target_noise": 0.0}}


def config(algo: Algo = "td3", **fields) -> TD3Config:
    """:class:`TD3Config` for ``algo``: ``"td3"`` as it is, ``"ddpg"`` without TD3's three changes; ``fields`` win."""
    if algo not in ALGOS:
        raise ValueError(f"algo: expected one of {sorted(ALGOS)}, got {algo!r}")
    return replace(TD3Config(), **{**ALGOS[algo], **fields})


def adaptive_epsilon(q: torch.Tensor) -> torch.Tensor:
    """The humanoid study's random-action probability, eps = 1 / max(1, Q(s, pi(s))), elementwise."""
    return 1.0 / q.clamp(min=1.0)


def check_reward(exploration: str, reward_mode: str) -> None:
    """Adaptive exploration needs Q to be a predicted gain (``reward_mode="progress"``): see the module."""
    if exploration == "adaptive" and reward_mode != "progress":
        raise ValueError(f"exploration='adaptive': eps = 1/max(1, Q) needs positive gains (reward_mode='progress'); "
                         f"with reward_mode={reward_mode!r} Q <= 0 everywhere and eps would be 1 (a random policy)")


class TanhActor(MLPModel):
    """rsl-rl's deterministic ``MLPModel`` with a tanh on its output: actions in [-1, 1].

    Built and stored the rsl-rl way (``actor_state_dict``, ``infos.actor_cfg`` naming this class), so a flat
    checkpoint of DDPG or TD3 loads wherever flat PPO's does (``segarm evaluate``, ``FlatController``).
    """

    def forward(self, obs: TensorDict, masks=None, hidden_state=None, stochastic_output: bool = False) -> torch.Tensor:
        return torch.tanh(super().forward(obs, masks, hidden_state, stochastic_output))

    def act(self, x: torch.Tensor) -> torch.Tensor:
        """The actions of (B, D) observations as a plain tensor (no normalisation: the actor has none)."""
        return torch.tanh(self.mlp(x))


def actor_cfg(hidden: tuple[int, ...]) -> dict:
    """The ``actor_cfg`` of the checkpoint's ``infos`` (rsl-rl's :func:`~rsl_rl.utils.resolve_class` format)."""
    return {"class_name": f"{__name__}:TanhActor", "hidden_dims": list(hidden), "activation": "relu",
            "obs_normalization": False}


@torch.no_grad()
def soft_update(src: nn.Module, dst: nn.Module, tau: float) -> None:
    for p, tp in zip(src.parameters(), dst.parameters(), strict=True):
        tp.lerp_(p, tau)


class Agent:
    """The actor, the critic(s), their targets and optimisers, and one gradient step (:meth:`update`)."""

    def __init__(self, obs_dim: int, num_actions: int, cfg: TD3Config):
        self.cfg = cfg
        dummy = TensorDict({"policy": torch.zeros(1, obs_dim)}, batch_size=[1])
        spec = actor_cfg(cfg.hidden)
        del spec["class_name"]
        self.actor = TanhActor(dummy, {"actor": ["policy"]}, "actor", num_actions, **spec)
        self.critics = nn.ModuleList(q_network(obs_dim + num_actions, cfg.hidden, 1)
                                     for _ in range(2 if cfg.twin else 1))
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critics).requires_grad_(False)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=cfg.learning_rate)
        self.critic_optim = torch.optim.Adam(self.critics.parameters(), lr=cfg.learning_rate)
        self.updates = 0
        self.stats: dict[str, float] = {}  # the last actor step's behaviour-cloning loss and Q-filter pass rate

    def value(self, s: torch.Tensor, a: torch.Tensor, critics: nn.ModuleList | None = None) -> torch.Tensor:
        """(B,) Q(s, a): the smaller of the critics (one critic: its value)."""
        sa = torch.cat([s, a], -1)
        return torch.stack([c(sa)[:, 0] for c in (self.critics if critics is None else critics)]).min(0).values

    def update(self, batch: list[torch.Tensor], gen: torch.Generator, demo_rows: int = 0,
               target_range: tuple[float, float] | None = None) -> tuple[float, float | None]:
        """One critic step (and every ``policy_delay``-th: an actor step and the soft target updates); the losses.

        The actor's loss is -Q(s, pi(s)) plus ``action_l2`` * mean(pi(s)^2). ``demo_rows``: the batch's last rows
        are demonstrations; that loss is then divided by mean|Q| (scale-free, as TD3+BC) and ``bc_weight`` times
        the squared error to the demonstrated actions is added, where the critic rates them above the actor's (the
        Q-filter, Nair et al. 2018). ``target_range``: the targets are clipped to it (the binary reward's
        [-1 / (1 - gamma), 0], as HER's)."""
        s, a, r, s2, d = batch
        cfg = self.cfg
        with torch.no_grad():
            a2 = self.actor_target.act(s2)
            if cfg.target_noise:
                noise = (cfg.target_noise * torch.randn(a2.shape, generator=gen)).clamp(-cfg.noise_clip,
                                                                                      cfg.noise_clip)
                a2 = (a2 + noise).clamp(-1.0, 1.0)
            y = r + cfg.gamma * (1.0 - d) * self.value(s2, a2, self.critic_target)
            if target_range is not None:
                y = y.clamp(*target_range)
        sa = torch.cat([s, a], -1)
        critic_loss = sum(nn.functional.mse_loss(c(sa)[:, 0], y) for c in self.critics)
        self.critic_optim.zero_grad()
        critic_loss.backward()
        self.critic_optim.step()
        self.updates += 1
        if self.updates % cfg.policy_delay:
            return critic_loss.item(), None
        pi = self.actor.act(s)
        q_pi = self.critics[0](torch.cat([s, pi], -1))[:, 0]  # (TD3: the first critic)
        actor_loss = -q_pi.mean()
        if cfg.action_l2:
            actor_loss = actor_loss + cfg.action_l2 * pi.square().mean()
        if demo_rows:
            with torch.no_grad():
                keep = torch.ones(demo_rows)
                if cfg.q_filter:
                    keep = (self.critics[0](sa[-demo_rows:])[:, 0] > q_pi[-demo_rows:]).float()
            bc = (keep * (pi[-demo_rows:] - a[-demo_rows:]).square().sum(-1)).mean()
            actor_loss = actor_loss / q_pi.abs().mean().detach().clamp(min=1e-6) + cfg.bc_weight * bc
            self.stats = {"bc_loss": bc.item(), "q_filter": float(keep.mean())}
        self.actor_optim.zero_grad()
        actor_loss.backward()
        self.actor_optim.step()
        soft_update(self.critics, self.critic_target, cfg.tau)
        soft_update(self.actor, self.actor_target, cfg.tau)
        return critic_loss.item(), actor_loss.item()


@torch.no_grad()
def explore(agent: Agent, state: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The (B, A) actions the arms take in ``state``, the (B,) eps each was given, and (B,) Q(s, pi(s)): the actor's
    action plus Gaussian noise, or with probability eps a uniformly random one."""
    cfg = agent.cfg
    pi = agent.actor.act(state)
    q = agent.value(state, pi)
    action = (pi + cfg.action_noise * torch.randn(pi.shape, generator=gen)).clamp(-1.0, 1.0)
    eps = adaptive_epsilon(q) if cfg.exploration == "adaptive" else torch.full_like(q, cfg.fixed_epsilon)
    uniform = 2.0 * torch.rand(pi.shape, generator=gen) - 1.0
    return torch.where((torch.rand(q.shape, generator=gen) < eps)[:, None], uniform, action), eps, q


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


def learn(env, agent: Agent, gen: torch.Generator, log_dir: str | None = None, tag: str = "td3",
          save: Callable[[int, list[dict]], Path] | None = None, save_every: int | None = None,
          progress: bool = True, desc: str = "TD3") -> dict:
    """Train ``agent`` on ``env`` (a ``FlatArmVecEnv`` of ``cfg.num_arms`` arms) for ``cfg.env_steps`` batched steps.

    Episode lengths start staggered (each arm at a random step of its first episode), so that episodes end at every
    step and a window's success rate is not the time-outs' alone. Every ``log_every`` env steps a history row: the
    episodes that ended in the window (``episodes``, ``success_rate``, ``mean_return``), the mean ``epsilon`` the
    arms were given (0 with fixed exploration) and their mean ``q`` = Q(s, pi(s)), the mean losses and
    ``distance_to_goal``; also TensorBoard scalars ``{tag}/...`` under ``log_dir``. ``save(env_steps, history)``
    writes a checkpoint and returns its path: every ``save_every`` steps and at the end. Returns ``checkpoint``,
    ``history`` and ``wall_time_s``.
    """
    cfg, b = agent.cfg, env.num_envs
    env.episode_length_buf = torch.randint(env.max_episode_length, (b,), generator=gen)
    state = env.get_observations()["policy"]
    replay = Ring(cfg.buffer_size, s=(state.shape[1],), a=(env.num_actions,), r=(), s2=(state.shape[1],), d=())
    writer = summary_writer(log_dir)
    returns, history = torch.zeros(b), []
    window: dict[str, list[float]] = {k: [] for k in ("success", "return", "epsilon", "q", "critic", "actor")}
    t0 = time.time()
    for step in tqdm(range(cfg.env_steps), disable=not progress, desc=desc):
        action, eps, q = explore(agent, state, gen)
        obs, reward, done, _ = env.step(action)
        obs = obs["policy"]  # (a finished arm's is its reset observation: unused, as the transition is terminal)
        replay.add(state, action, reward.float(), obs, done.float())
        returns += reward.float()
        if bool(done.any()):
            window["success"] += env.last_success[done].float().tolist()
            window["return"] += returns[done].tolist()
            returns[done] = 0.0
        window["epsilon"].append(float(eps.mean()))
        window["q"].append(float(q.mean()))
        state = obs
        for _ in range(cfg.updates if replay.len >= cfg.learning_starts else 0):
            critic_loss, actor_loss = agent.update(replay.sample(cfg.batch_size, gen), gen)
            window["critic"].append(critic_loss)
            if actor_loss is not None:
                window["actor"].append(actor_loss)
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.env_steps:
            row = {"env_steps": step + 1, "arm_steps": (step + 1) * b, "episodes": len(window["success"]),
                   "success_rate": _mean(window["success"]), "mean_return": _mean(window["return"]),
                   "epsilon": _mean(window["epsilon"]), "q": _mean(window["q"]),
                   "critic_loss": _mean(window["critic"]), "actor_loss": _mean(window["actor"]),
                   "distance_to_goal": float(env.last_distance.mean()), "wall_time_s": time.time() - t0}
            history.append(row)
            window = {k: [] for k in window}
            if writer is not None:
                for key, value in row.items():
                    if key not in ("env_steps", "arm_steps") and not math.isnan(value):
                        writer.add_scalar(f"{tag}/{key}", value, step + 1)
        if save is not None and save_every and (step + 1) % save_every == 0 and step + 1 < cfg.env_steps:
            save(step + 1, history)
    if writer is not None:
        writer.close()
    checkpoint = None if save is None else str(save(cfg.env_steps, history))
    return {"checkpoint": checkpoint, "history": history, "wall_time_s": time.time() - t0}
