"""PPO of the continuous goal-setter over the frozen local policy, warm-started from its imitation.

The goal-setter's displacements are the mean of a Gaussian of fixed width ``sigma`` (in units of ``MAX_STEP``).
Transitions are :mod:`.subgoals`' (one per arm and decision window: a semi-MDP; the window's reward: progress, a
success bonus, a collision penalty; episodes in the sphere envs end on a collision). GAE runs over each arm's windows
with a pooled critic (:class:`~.goal_setter.Critic` without the action, one network for every N), then PPO's clipped
surrogate with rsl-rl's adaptive learning rate on the KL to the rollout's policy, beside a penalty on the mean's
distance from the starting (imitation) network's: RL refines the imitation where the rewards say so instead of
replacing it. (Off-policy RL of the same network, TD3 + BC and double DQN, made it worse: docs/history.md.)
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from ..checkpoints import actor, local_part
from ..curves import summary_writer
from ..policies import goal_setter as sg
from .goal_setter_dagger import (
    MIX,
    Critic,
    GoalSetterEnv,
    Windows,
    _distance,
    _envs,
    _log,
    _rates,
    continuous_start,
    finish,
)


@dataclass
class PPOConfig:
    env_steps: int = 6000  # batched env steps of every env (iterations = env_steps // steps)
    steps: int = 100  # env steps per env and rollout
    num_arms: int = 64
    sizes: tuple[int, ...] = (4, 8)
    sigma: float = 0.03  # the Gaussian's width (fraction of MAX_STEP): the sub-goals need little exploration
    gamma: float = 0.95  # per decision
    lam: float = 0.95
    learning_rate: float = 3e-5  # the goal-setter's (adapted to desired_kl)
    value_learning_rate: float = 1e-3
    epochs: int = 4
    mini_batch: int = 512  # windows per gradient step
    clip: float = 0.2
    desired_kl: float = 0.01
    anchor: float = 1.0  # weight of the mean's squared distance from the start's (in units of sigma^2)
    critic_iterations: int = 5  # rollouts that train the critic alone first


@torch.no_grad()
def rollout(env: GoalSetterEnv, net: nn.Module, anchor: nn.Module, value: Critic, cfg: PPOConfig,
            gen: torch.Generator) -> dict[str, torch.Tensor]:
    """``cfg.steps`` env steps of ``env`` under the Gaussian goal-setter; every window that closed in them (its state,
    action, log-probability, value, the policy's and the anchor's means) with its GAE advantage and return. Windows
    still open at the end are left out (the next rollout does not finish them)."""
    b, n = env.b, env.n
    windows = Windows(b, s=(n, sg.FEATURES), a=(n, 3), mu=(n, 3), m=(n, 3), lp=(), v=())
    closed = []
    for _ in range(cfg.steps):
        ids = torch.nonzero(env.deciding)[:, 0]
        disp = torch.zeros(b, n, 3)
        if len(ids):
            x = env.features(ids)
            mu = net(x)
            a = mu + cfg.sigma * torch.randn(mu.shape, generator=gen)
            lp = torch.distributions.Normal(mu, cfg.sigma).log_prob(a).sum((1, 2))
            windows.start(ids, s=x, a=a, mu=mu, m=anchor(x), lp=lp, v=value(x))
            disp[ids] = sg.MAX_STEP * a.clamp(-1.0, 1.0)
        out, done = env.step(disp, final=True)
        ids, w = windows.close(env.deciding | done)
        if len(ids):
            closed.append({**w, "arm": ids, "r": out.coordinator_reward.float()[ids], "v2": value(env.final[ids]),
                           "term": out.terminated[ids].float(), "done": done[ids].float()})
    following = torch.zeros(b)  # each arm's advantage of its next window (GAE, backwards in time)
    for w in reversed(closed):
        delta = w["r"] + cfg.gamma * (1.0 - w["term"]) * w["v2"] - w["v"]
        w["adv"] = delta + cfg.gamma * cfg.lam * (1.0 - w["done"]) * following[w["arm"]]
        following[w["arm"]] = w["adv"]
        w["ret"] = w["adv"] + w["v"]
    keys = (*windows.fields, "adv", "ret")
    return {k: torch.cat([w[k] for w in closed]) for k in keys} if closed else {}


def train(start: str | Path, local: str = "default", seed: int = 0, config: PPOConfig | None = None,
          log_dir: str | None = "runs/subgoals_ppo", progress: bool = True, mix: tuple[dict, ...] = MIX,
          save_every: int | None = None) -> dict:
    """PPO of the continuous goal-setter of checkpoint ``start`` over the frozen local policy ``local`` (see the
    module). Arm-steps count on from ``start``'s; ``save_every``: also write ``subgoals_at_{arm-steps}.pt`` at the end
    of the rollout in which each further this many env steps were done. Returns the checkpoint path, the
    per-iteration history and the wall time."""
    cfg = config or PPOConfig()
    if not cfg.sigma > 0.0 or cfg.steps < 1 or cfg.env_steps < cfg.steps:
        raise ValueError(f"sigma, steps, env_steps: expected sigma > 0 and env_steps >= steps >= 1, got {cfg.sigma}, "
                         f"{cfg.steps}, {cfg.env_steps}")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    data, net = continuous_start(start, "PPO")
    anchor = copy.deepcopy(net).eval().requires_grad_(False)
    value = Critic(net.encode[0].out_features, action_dim=0)
    optim = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    value_optim = torch.optim.Adam(value.parameters(), lr=cfg.value_learning_rate)
    before = int(data["info"].get("arm_steps", 0))
    mix = tuple({**m, "terminate_on_collision": True} if m.get("num_obstacles") else m for m in mix)
    envs = _envs(actor(local_part(local))[0], cfg.sizes, cfg.num_arms, seed + 1, mix)
    writer = summary_writer(log_dir)
    history, began = [], time.time()
    iterations = tqdm(range(cfg.env_steps // cfg.steps), desc="goal-setter PPO", disable=not progress)
    for it in iterations:
        batches = [b for b in (rollout(e, net, anchor, value, cfg, gen) for e in envs) if b]
        stats = []
        for _ in range(cfg.epochs):
            for batch in batches:
                adv = (batch["adv"] - batch["adv"].mean()) / (batch["adv"].std() + 1e-8)
                order = torch.randperm(len(adv), generator=gen)
                for j in order.split(cfg.mini_batch):
                    value_loss = ((value(batch["s"][j]) - batch["ret"][j]) ** 2).mean()
                    value_optim.zero_grad()
                    value_loss.backward()
                    value_optim.step()
                    if it < cfg.critic_iterations:
                        continue
                    mu = net(batch["s"][j])
                    ratio = (torch.distributions.Normal(mu, cfg.sigma).log_prob(batch["a"][j]).sum((1, 2))
                             - batch["lp"][j]).exp()
                    surrogate = -torch.minimum(ratio * adv[j], ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv[j]).mean()
                    drift = ((mu - batch["m"][j]) ** 2).mean() / cfg.sigma**2
                    optim.zero_grad()
                    (surrogate + cfg.anchor * drift).backward()
                    nn.utils.clip_grad_norm_(net.parameters(), 1.0)
                    optim.step()
                    with torch.no_grad():  # rsl-rl's adaptive schedule, on the KL to the rollout's Gaussian
                        kl = float((((mu - batch["mu"][j]) ** 2).sum((1, 2)) / (2 * cfg.sigma**2)).mean())
                    for group in optim.param_groups:
                        if kl > 2 * cfg.desired_kl:
                            group["lr"] = max(group["lr"] / 1.5, 1e-7)
                        elif kl < cfg.desired_kl / 2:
                            group["lr"] = min(group["lr"] * 1.5, 1e-3)
                    stats.append((float(surrogate.detach()), float(drift.detach()), kl))
        arm_steps = before + (it + 1) * cfg.steps * sum(e.b for e in envs)
        s = torch.tensor(stats).mean(0).tolist() if stats else [0.0, 0.0, 0.0]
        row = {"iteration": it, "arm_steps": arm_steps, "surrogate": s[0], "anchor_drift": s[1], "kl": s[2],
               "learning_rate": optim.param_groups[0]["lr"], "value_loss": float(value_loss.detach()),
               "windows": sum(len(b["adv"]) for b in batches), "distance_to_goal": _distance(envs),
               **_rates(envs, len(mix))}
        history.append(row)
        _log(writer, "subgoals", row, arm_steps)
        iterations.set_postfix({k[8:]: f"{v:.2f}" for k, v in row.items() if k.startswith("success")})

        def info(done: int = arm_steps) -> dict:
            return {"trained_by": f"RL (PPO anchored to the start) from {start}", "local_source": str(local),
                    "start": str(start), "sizes": list(cfg.sizes), "mix": [dict(m) for m in mix],
                    "config": asdict(cfg), "seed": seed, "history": history, "wall_time_s": time.time() - began,
                    "arm_steps": done}

        if log_dir is not None and save_every and ((it + 1) * cfg.steps) // save_every > (it * cfg.steps) // save_every:
            sg.save(Path(log_dir) / f"subgoals_at_{arm_steps}.pt", net.eval(), "continuous", local_part(local), info())
            net.train()
    return finish(net, "continuous", local, info(), log_dir, "subgoals_ppo.pt", writer, began)
