"""RL of the learned goal-setter from the window rewards of :class:`~agents.train.goal_setter_dagger.GoalSetterEnv`,
warm-started from its imitation, and phase 2.

- :func:`reinforce`: TD3 with a behaviour-cloning term toward the teacher's labels (seed 003: demonstrations and a BC
  loss) for the continuous head; double DQN with a target network, replay, epsilon decay and a large-margin
  demonstration loss (DQfD) for the branching DQN head. The BC weight decays, so the rewards decide.
- :func:`joint`: phase 2, the goal-setter and the local policy trained together, in alternation.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from ..algorithms.dqn import Ring
from ..algorithms.ppo import distribution_of
from ..checkpoints import actor, load_checkpoint, local_part, read, resolve
from ..curves import summary_writer
from ..policies import goal_setter as sg
from . import local as local_recipe
from .goal_setter_dagger import (
    MARGIN,
    MIX,
    Critic,
    Windows,
    _bins,
    _distance,
    _envs,
    _log,
    _margin_loss,
    _rates,
    finish,
)


@dataclass
class RLConfig:
    env_steps: int = 2000  # batched env steps of every env
    num_arms: int = 64
    sizes: tuple[int, ...] = (4, 8)
    batch: int = 128
    gamma: float = 0.95  # per decision
    learning_rate: float = 3e-4
    tau: float = 0.005  # TD3: soft target updates
    target_every: int = 250  # DQN: hard target updates, in gradient steps
    policy_delay: int = 2  # TD3
    noise: float = 0.1  # TD3 exploration (fraction of MAX_STEP)
    eps_start: float = 0.1  # DQN: per-branch epsilon-greedy, linear decay over the run
    eps_end: float = 0.01
    bc_start: float = 1.0  # the behaviour-cloning weight, linear decay over the run
    bc_end: float = 0.5
    alpha: float = 0.05  # TD3+BC: the Q term's weight (over mean |Q|) against the BC term (the imitation MSE is ~0.01)
    critic_warmup: int = 300  # gradient steps of the critics alone before the actor moves
    margin: float = MARGIN  # DQfD's large margin
    buffer: int = 50_000
    warmup: int = 2000  # transitions per env before updates start
    updates: int = 1  # gradient steps per env step
    log_every: int = 100  # env steps between logged rows



@torch.no_grad()
def _soft_update(src: nn.Module, dst: nn.Module, tau: float) -> None:
    for p, tp in zip(src.parameters(), dst.parameters(), strict=True):
        tp.lerp_(p, tau)



def reinforce(start: str | Path, local: str = "default", seed: int = 0, config: RLConfig | None = None,
              log_dir: str | None = "runs/subgoals_rl", progress: bool = True, mix: tuple[dict, ...] = MIX,
              head: str | None = None, save_every: int | None = None) -> dict:
    """RL of the goal-setter from the window rewards, warm-started from the checkpoint ``start`` (see the module):
    TD3 + BC for the continuous head, double DQN + DQfD's margin loss for the branching one (``head="dqn"``: a
    fresh branching network whose trunk is copied from ``start``). Arm-steps count on from ``start``'s;
    ``save_every``: also write ``subgoals_at_{arm-steps}.pt`` every this many env steps."""
    cfg = config or RLConfig()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    data = read(start)
    net = sg.load_net(data, start).train()
    head = head or data["head"]
    before = int(data["info"].get("arm_steps", 0))
    if head == "dqn" and data["head"] != "dqn":
        net = sg.branch_from(net).train()
    policy = actor(local_part(local))[0]
    mix = tuple({**m, "terminate_on_collision": True} if m.get("num_obstacles") else m for m in mix)
    envs = _envs(policy, cfg.sizes, cfg.num_arms, seed + 1, mix)
    replays = [Ring(cfg.buffer, s=(e.n, sg.FEATURES), a=(e.n, 3), y=(e.n, 3), r=(), s2=(e.n, sg.FEATURES), d=())
               for e in envs]
    windows = [Windows(e.b, s=(e.n, sg.FEATURES), a=(e.n, 3), y=(e.n, 3)) for e in envs]
    target = copy.deepcopy(net).requires_grad_(False)
    hidden = net.encode[0].out_features
    if head == "continuous":
        critics = nn.ModuleList([Critic(hidden), Critic(hidden)])
        critic_target = copy.deepcopy(critics).requires_grad_(False)
        critic_optim = torch.optim.Adam(critics.parameters(), lr=cfg.learning_rate)
    optim = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    writer = summary_writer(log_dir)
    history, start_time, updates, loss = [], time.time(), 0, torch.zeros(())
    steps = tqdm(range(cfg.env_steps), desc=f"goal-setter RL ({head})", disable=not progress)
    for t in steps:
        frac = t / max(cfg.env_steps - 1, 1)
        bc = cfg.bc_start + (cfg.bc_end - cfg.bc_start) * frac
        for env, replay, win in zip(envs, replays, windows, strict=True):
            ids = torch.nonzero(env.deciding)[:, 0]
            disp = torch.zeros(env.b, env.n, 3)
            if len(ids):
                x, y = env.features(ids), env.teach(ids)
                with torch.no_grad():
                    if head == "continuous":
                        a = (net(x) + cfg.noise * torch.randn(x.shape[0], env.n, 3, generator=gen)).clamp(-1, 1)
                        disp[ids] = sg.MAX_STEP * a
                        win.start(ids, s=x, a=a, y=y / sg.MAX_STEP)
                    else:
                        a = net(x).argmax(-1)
                        eps = cfg.eps_start + (cfg.eps_end - cfg.eps_start) * frac
                        explore = torch.rand(a.shape, generator=gen) < eps
                        a = torch.where(explore, torch.randint(len(sg.BINS), a.shape, generator=gen), a)
                        disp[ids] = sg.BIN_VALUES[a]
                        win.start(ids, s=x, a=a.float(), y=_bins(y))
            out, done = env.step(disp, final=True)
            ids, w = win.close(env.deciding | done)
            if len(ids):
                replay.add(w["s"], w["a"], w["y"], out.coordinator_reward.float()[ids], env.final[ids],
                           out.terminated[ids].float())
        warm = min(r.len for r in replays) >= cfg.warmup
        for _ in range(cfg.updates if warm else 0):
            batches = [r.sample(cfg.batch, gen) for r in replays]
            if head == "continuous":
                critic_loss = 0.0
                for s, a, _, r, s2, d in batches:
                    with torch.no_grad():
                        noise = (0.2 * torch.randn(a.shape, generator=gen)).clamp(-0.5, 0.5)
                        a2 = (target(s2) + noise).clamp(-1, 1)
                        q2 = torch.minimum(*(c(s2, a2) for c in critic_target))
                        goal = r + cfg.gamma * (1 - d) * q2
                    critic_loss = critic_loss + sum(((c(s, a) - goal) ** 2).mean() for c in critics)
                critic_optim.zero_grad()
                critic_loss.backward()
                critic_optim.step()
                _soft_update(critics, critic_target, cfg.tau)
                loss = critic_loss
                if updates % cfg.policy_delay == 0 and updates >= cfg.critic_warmup:
                    actor_loss = 0.0
                    for s, _, y, *_ in batches:
                        pi = net(s)
                        q = critics[0](s, pi)
                        lam = cfg.alpha / q.abs().mean().detach().clamp(min=1e-3)
                        actor_loss = actor_loss - lam * q.mean() + bc * ((pi - y) ** 2).mean()
                    optim.zero_grad()
                    actor_loss.backward()
                    optim.step()
                    _soft_update(net, target, cfg.tau)
            else:
                loss = 0.0
                for s, a, y, r, s2, d in batches:
                    q = net(s)
                    qa = q.gather(-1, a.long()[..., None])[..., 0]
                    with torch.no_grad():
                        best = net(s2).argmax(-1, keepdim=True)
                        q2 = target(s2).gather(-1, best)[..., 0].mean((1, 2))
                        goal = (r + cfg.gamma * (1 - d) * q2)[:, None, None]
                    loss = (loss + nn.functional.smooth_l1_loss(qa, goal.expand_as(qa))
                            + bc * _margin_loss(q, y, cfg.margin))
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), 10.0)
                optim.step()
                if updates % cfg.target_every == 0:
                    target.load_state_dict(net.state_dict())
            updates += 1
        arm_steps = before + (t + 1) * sum(e.b for e in envs)
        if (t + 1) % cfg.log_every == 0:
            row = {"env_steps": t + 1, "arm_steps": arm_steps, "updates": updates, "bc_weight": bc,
                   "loss": float(loss.detach()), "distance_to_goal": _distance(envs), **_rates(envs, len(mix))}
            history.append(row)
            _log(writer, "subgoals", row, arm_steps)
            steps.set_postfix({k[8:]: f"{v:.2f}" for k, v in row.items() if k.startswith("success")})

        def info(done: int = arm_steps) -> dict:
            algo = "TD3 + BC" if head == "continuous" else "double DQN + DQfD margin"
            return {"trained_by": f"RL ({algo}) from {start}", "local_source": str(local), "start": str(start),
                    "sizes": list(cfg.sizes), "mix": [dict(m) for m in mix], "config": asdict(cfg), "seed": seed,
                    "history": history, "wall_time_s": time.time() - start_time, "arm_steps": done}

        if log_dir is not None and save_every and ((t + 1) % save_every == 0 or t + 1 == cfg.env_steps):
            sg.save(Path(log_dir) / f"subgoals_at_{arm_steps}.pt", net.eval(), head, local_part(local), info())
            net.train()
    return finish(net, head, local, info(), log_dir, f"subgoals_{head}.pt", writer, start_time)


def joint(start: str | Path, local: str | Path | None = None, seed: int = 0, rounds: int = 2,
          ppo_iterations: int = 25, rl: RLConfig | None = None, num_envs: int = 64, num_segments: int = 8,
          log_dir: str = "runs/subgoals_joint", mix: tuple[dict, ...] = MIX, progress: bool = True,
          critic_warmup: int = 50, ppo: dict | None = None, **env_cfg) -> dict:
    """Phase 2, the goal-setter and the local policy trained together, in alternation: ``ppo_iterations`` of rsl-rl
    PPO of the local policy on its local reward under the goal-setter's sub-goals (``num_segments``, the goal-setter
    frozen; first ``critic_warmup`` iterations of its critic alone, the actor's observation normalisation kept),
    then RL of the goal-setter over that local policy (:func:`reinforce`, the local policy frozen); ``rounds`` times.
    ``local``: the full rsl-rl checkpoint it starts from (default: the shipped phase-1 one); ``ppo``: rsl-rl PPO
    overrides of the local fine-tuning (a small fixed learning rate keeps a cloned policy's precision); ``env_cfg``:
    settings of its training env (the reward terms it was trained with, e.g. ``action_penalty``).
    Returns the final goal-setter checkpoint (it embeds the fine-tuned local policy) and every round's files."""
    local = str(resolve(local or "default", "local"))
    distribution = distribution_of(load_checkpoint(local)["infos"])  # (the actor PPO goes on with)
    ckpt, history = str(start), []
    for k in range(rounds):
        net = sg.load_net(read(ckpt), ckpt)

        def coordinator(env, net=net) -> torch.Tensor:  # base-frame sub-goals of every arm (the env keeps the
            f = env.fields()  # ones of the arms not deciding)
            with torch.no_grad():
                return f.tip_local + sg.displacement(net, sg.field_features(f)).to(f.tip_local.dtype)

        out = Path(log_dir) / f"round_{k}"
        trained = local_recipe.train(num_envs=num_envs, num_segments=num_segments, iterations=ppo_iterations,
                                     seed=seed + k, log_dir=str(out / "local"), resume=local,
                                     coordinator=coordinator, task="reach", subgoal_frame="base",
                                     terminate_on_success=True, progress=progress, critic_warmup=critic_warmup,
                                     freeze_normalizer=True, ppo=ppo, distribution=distribution, **env_cfg)
        local = trained["checkpoint"]
        ckpt = reinforce(ckpt, local, seed + k, rl, str(out), progress, mix)["checkpoint"]
        history.append({"round": k, "local": local, "subgoals": ckpt})
    return {"checkpoint": ckpt, "local": local, "history": history}
