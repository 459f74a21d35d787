"""Goal-conditioned DDPG / TD3 on the binary-reward reach: the Fetch study's (seed 003) hindsight experience replay,
demonstrations and curiosity, over :class:`agents.algorithms.td3.Agent`.

The task is the flat GoalEnv's with ``reward_mode="sparse"`` (0 within ``goal_tolerance`` of the goal, else -1), on
its batched view ``FlatArmVecEnv``; every reward here is the task's own reward terms of (achieved, desired) goal
(:func:`goal_reward`, what ``SegmentedArmReachEnv.compute_reward`` computes), so relabelled rewards are the env's.
Episodes are the study's: every arm starts together, runs ``episode_length`` steps without stopping at the goal
(the policy learns to reach and stay) and is reset by the learner, so every stored next state is a true one and the
time limit is not a terminal state (the targets bootstrap there, clipped to the reward's range [-1 / (1 - gamma), 0]).

- **HER** (Andrychowicz et al., 2017; ``her`` = k): each sampled transition's goal is replaced, with probability
  k / (k + 1), by the end effector a uniformly drawn step later in its episode (the *future* strategy; k = 4 gives
  the study's 80 %), and its reward recomputed.
- **Demonstrations** (Nair et al., 2018; ``demonstrations`` = K): K episodes of a teacher (``teacher(env) ->
  actions``; the recipe's is the classical IK reference, :meth:`agents.experts.ik.IKPlanner.joint_actions`) kept
  in their own buffer; every gradient step adds ``demo_batch`` of them (relabelled alike) to the critic's batch and
  a behaviour-cloning loss on them to the actor's, where the critic rates the demonstrated action above the actor's
  (the Q-filter): see :meth:`~agents.algorithms.td3.Agent.update`.
- **Curiosity** (Pathak et al., 2017; ``curiosity`` = eta): a forward model s2_hat = s + f(s, a), trained on every
  batch, pays the intrinsic reward eta / 2 * ||s2_hat - s2||^2 beside the extrinsic one (computed before its step).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import torch
from tqdm import tqdm

from segmented_arm_env.engine import record
from segmented_arm_env.tasks import base as terms

from ..curves import summary_writer
from .dqn import q_network
from .td3 import Agent, _mean, explore

Teacher = Callable[[object], torch.Tensor]


class GoalLayout(NamedTuple):
    """Where the end effector, the goal and goal - end effector sit in ``FlatArmVecEnv``'s observation."""

    end: slice
    goal: slice
    error: slice

    @classmethod
    def of(cls, num_segments: int) -> GoalLayout:
        at, spans = 0, {}
        for f in record.FLAT_VEC:
            k = f.size * (num_segments if f.per_segment else 1)
            spans[f.name], at = slice(at, at + k), at + k
        tips = spans["tips"]
        return cls(slice(tips.stop - 3, tips.stop), spans["goal"], spans["goal_error"])

    def with_goal(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, D) observations with (B, 3) ``goal`` in place of theirs (and their goal - end effector)."""
        out = obs.clone()
        out[:, self.goal] = goal
        out[:, self.error] = goal - obs[:, self.end]
        return out


def goal_reward(env, achieved: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(B,) the task's reward of (B, 3) achieved and desired goals: its reward terms, as the GoalEnv's
    ``compute_reward`` (no collision: the reach task checks none)."""
    d = torch.linalg.vector_norm(achieved - goal, dim=-1)
    tol = env.cfg.goal_tolerance
    return terms.total(env.engine.target_terms, terms.Inputs(d, d < tol, None, tol)).float()


class Episodes:
    """A FIFO of whole episodes, (E, T) transitions (s, a, s2); :meth:`sample` draws transitions, relabelled."""

    def __init__(self, transitions: int, length: int, obs_dim: int, num_actions: int):
        self.size, self.length = max(1, transitions // length), length
        self.s = torch.zeros(self.size, length, obs_dim)
        self.a = torch.zeros(self.size, length, num_actions)
        self.s2 = torch.zeros(self.size, length, obs_dim)
        self.len = self.pos = 0

    def add(self, s: torch.Tensor, a: torch.Tensor, s2: torch.Tensor) -> None:
        """Store (E, T, ...) episodes (more than fit: the newest)."""
        s, a, s2 = s[-self.size:], a[-self.size:], s2[-self.size:]
        idx = (self.pos + torch.arange(s.shape[0])) % self.size
        self.s[idx], self.a[idx], self.s2[idx] = s, a, s2
        self.pos, self.len = (self.pos + s.shape[0]) % self.size, min(self.len + s.shape[0], self.size)

    def sample(self, k: int, gen: torch.Generator, layout: GoalLayout, her: int):
        """``k`` transitions (s, a, s2, goal), each goal relabelled w.p. her / (her + 1) by a future end effector."""
        e = torch.randint(self.len, (k,), generator=gen)
        t = torch.randint(self.length, (k,), generator=gen)
        s, a, s2 = self.s[e, t], self.a[e, t], self.s2[e, t]
        goal = s[:, layout.goal]
        if her:
            future = t + (torch.rand(k, generator=gen) * (self.length - t)).long()  # in [t, T - 1]
            relabel = torch.rand(k, generator=gen) < her / (her + 1)
            goal = torch.where(relabel[:, None], self.s2[e, future][:, layout.end], goal)
            s, s2 = layout.with_goal(s, goal), layout.with_goal(s2, goal)
        return s, a, s2, goal


class Curiosity:
    """The forward model s2_hat = s + f(s, a) and its intrinsic reward eta / 2 * ||s2_hat - s2||^2."""

    def __init__(self, obs_dim: int, num_actions: int, hidden: tuple[int, ...], eta: float, lr: float):
        self.net, self.eta = q_network(obs_dim + num_actions, hidden, obs_dim), eta
        self.optim = torch.optim.Adam(self.net.parameters(), lr=lr)

    def bonus(self, s: torch.Tensor, a: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
        """(B,) the bonus of the batch under the model as it is, then one Adam step of the model on it."""
        err = (self.net(torch.cat([s, a], -1)) - (s2 - s)).square().sum(-1)
        self.optim.zero_grad()
        err.mean().backward()
        self.optim.step()
        return 0.5 * self.eta * err.detach()


@torch.no_grad()
def rollout(env, act: Callable[[torch.Tensor], torch.Tensor], length: int):
    """One ``length``-step episode of every arm from a reset: (B, T) s, a, s2, (B,) reached at some step, the
    return and the final distance; ``act(obs) -> actions``."""
    obs = env.reset()[0]["policy"].clone()
    s, a, s2 = [], [], []
    reached = torch.zeros(env.num_envs, dtype=torch.bool)
    ret = torch.zeros(env.num_envs)
    for _ in range(length):
        action = act(obs)
        nxt, reward, done, _ = env.step(action)
        if bool(done.any()):
            raise RuntimeError("an arm's episode ended inside the learner's episode (the env must not stop it: "
                               "terminate_on_success=False, max_cycles > episode_length)")
        nxt = nxt["policy"].clone()
        s.append(obs), a.append(action), s2.append(nxt)
        reached |= env.last_success
        ret += reward.float()
        obs = nxt
    return (torch.stack(s, 1), torch.stack(a, 1), torch.stack(s2, 1), reached, ret,
            env.last_distance.float().clone())


def record_demonstrations(env, teacher: Teacher, episodes: int, length: int) -> tuple[torch.Tensor, ...]:
    """(K, T) s, a, s2 of ``episodes`` episodes of ``teacher`` (``teacher(env)``: (B, 6N) actions in [-1, 1])."""
    parts = [rollout(env, lambda obs: teacher(env), length)[:3] for _ in range(math.ceil(episodes / env.num_envs))]
    return tuple(torch.cat(p)[:episodes] for p in zip(*parts, strict=True))


def check_env(env, length: int) -> None:
    cfg = env.cfg
    if cfg.reward_mode != "sparse":
        raise ValueError(f"reward_mode: the goal-conditioned learner's reward is the binary one ('sparse'), got "
                         f"{cfg.reward_mode!r}")
    if cfg.terminate_on_success or env.max_episode_length <= length:
        raise ValueError(f"the learner ends every episode itself after {length} steps: the env needs "
                         f"terminate_on_success=False and max_cycles > {length}, got {cfg.terminate_on_success} "
                         f"and {env.max_episode_length}")


def learn(env, agent: Agent, gen: torch.Generator, teacher: Teacher | None = None, log_dir: str | None = None,
          tag: str = "td3", save: Callable[[int, list[dict]], Path] | None = None, save_every: int | None = None,
          progress: bool = True, desc: str = "TD3 + HER") -> dict:
    """Train ``agent`` on ``env`` (``FlatArmVecEnv``, ``reward_mode="sparse"``) for ``cfg.env_steps`` batched steps,
    in episodes of ``cfg.episode_length`` (then ``cfg.updates`` gradient steps per env step of the episode).

    ``teacher``: what the demonstrations record (needed when ``cfg.demonstrations`` > 0). History rows as
    :func:`agents.algorithms.td3.learn`'s (``success_rate``: the arms that reached the goal at some step of their
    episode), plus ``bc_loss``, ``q_filter`` (the share of demonstrations cloned) and ``curiosity`` (the mean
    bonus); one row per episode, or per ``log_every`` env steps where that is longer. Returns ``checkpoint``,
    ``history``, ``wall_time_s``.
    """
    cfg, b, length = agent.cfg, env.num_envs, agent.cfg.episode_length
    check_env(env, length)
    layout, obs_dim = GoalLayout.of(env.num_segments), int(env.get_observations()["policy"].shape[1])
    replay = Episodes(cfg.buffer_size, length, obs_dim, env.num_actions)
    demos = None
    if cfg.demonstrations:
        if teacher is None:
            raise ValueError(f"demonstrations: {cfg.demonstrations} episodes need a teacher, got none")
        demos = Episodes(cfg.demonstrations * length, length, obs_dim, env.num_actions)
        demos.add(*record_demonstrations(env, teacher, cfg.demonstrations, length))
    curiosity = Curiosity(obs_dim, env.num_actions, cfg.hidden, cfg.curiosity, cfg.learning_rate) \
        if cfg.curiosity else None
    target_range = (-1.0 / (1.0 - cfg.gamma), math.inf if curiosity else 0.0)
    writer, history, t0 = summary_writer(log_dir), [], time.time()
    episodes, every = max(1, cfg.env_steps // length), max(1, cfg.log_every // length)
    window: dict[str, list[float]] = {k: [] for k in ("success", "return", "epsilon", "q", "critic", "actor",
                                                       "bc_loss", "q_filter", "curiosity")}

    def act(obs: torch.Tensor) -> torch.Tensor:
        action, eps, q = explore(agent, obs, gen)
        window["epsilon"].append(float(eps.mean()))
        window["q"].append(float(q.mean()))
        return action

    for episode in tqdm(range(episodes), disable=not progress, desc=desc):
        s, a, s2, reached, ret, final = rollout(env, act, length)
        replay.add(s, a, s2)
        window["success"] += reached.float().tolist()
        window["return"] += ret.tolist()
        for _ in range(length * cfg.updates if replay.len * length >= cfg.learning_starts else 0):
            s, a, s2, goal = replay.sample(cfg.batch_size, gen, layout, cfg.her)
            if demos is not None:
                ds, da, ds2, dgoal = demos.sample(cfg.demo_batch, gen, layout, cfg.her)
                s, a, s2, goal = torch.cat([s, ds]), torch.cat([a, da]), torch.cat([s2, ds2]), torch.cat([goal, dgoal])
            r = goal_reward(env, s2[:, layout.end], goal)
            if curiosity is not None:
                bonus = curiosity.bonus(s, a, s2)
                window["curiosity"].append(float(bonus.mean()))
                r = r + bonus
            critic_loss, actor_loss = agent.update([s, a, r, s2, torch.zeros_like(r)], gen,
                                                   0 if demos is None else cfg.demo_batch, target_range)
            window["critic"].append(critic_loss)
            if actor_loss is not None:
                window["actor"].append(actor_loss)
                for key, value in agent.stats.items():
                    window[key].append(value)
        steps = (episode + 1) * length
        if (episode + 1) % every == 0 or episode + 1 == episodes:
            row = {"env_steps": steps, "arm_steps": steps * b, "episodes": len(window["success"]),
                   **{k: _mean(window[w]) for k, w in (("success_rate", "success"), ("mean_return", "return"),
                                                       ("epsilon", "epsilon"), ("q", "q"),
                                                       ("critic_loss", "critic"), ("actor_loss", "actor"),
                                                       ("bc_loss", "bc_loss"), ("q_filter", "q_filter"),
                                                       ("curiosity", "curiosity"))},
                   "distance_to_goal": float(final.mean()), "wall_time_s": time.time() - t0}
            history.append(row)
            for values in window.values():
                values.clear()
            if writer is not None:
                for key, value in row.items():
                    if key not in ("env_steps", "arm_steps") and not math.isnan(value):
                        writer.add_scalar(f"{tag}/{key}", value, steps)
        if save is not None and save_every and (episode + 1) * length % save_every < length \
                and episode + 1 < episodes:
            save(steps, history)
    if writer is not None:
        writer.close()
    checkpoint = None if save is None else str(save(episodes * length, history))
    return {"checkpoint": checkpoint, "history": history, "wall_time_s": time.time() - t0}
