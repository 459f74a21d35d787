"""The paper's DQN goal-setter learned from reward alone: no planner, IK solver, expert or demonstration.

A branching dueling double DQN (:class:`~agents.policies.goal_setter.BranchQNet`: one branch per segment and axis
over :data:`~agents.policies.goal_setter.BINS` tip displacements, weights shared by the segments, so it runs on any
N) over the frozen shared local policy, learned on decisions (a semi-MDP: one transition per decision window of k
steps, discounted by gamma^k):

- each window costs ``-(1 - gamma^k)``, a success ends the episode (terminal), a collision ends it at the worst
  return, -1: every return lies in [-1, 0], and so do the double-Q targets (the mean over the branches), clipped;
- hindsight goals (HER's ``future`` strategy, ``her`` per transition): at an episode's end its windows are stored
  again with the global goal replaced by the end effector a later window of the episode reached (features
  recomputed), a success where the window itself reached it;
- n-step returns over decisions (``n_step`` windows per transition, cut at the episode's end; default 1);
- Polyak-averaged target network, Huber loss per branch, gradient clip 10, epsilon-greedy per branch.

Training logs the mean Q(s, a) of the decisions of finished episodes beside their discounted Monte-Carlo return
(``q_mean``, ``return_mean``): the value scale is checked every run.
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
from ..checkpoints import actor, load_checkpoint, local_part
from ..curves import summary_writer
from ..policies import goal_setter as sg
from .goal_setter_dagger import GoalSetterEnv, _log, evaluate, finish

RAW = ("q", "tips", "bases", "goal")  # what a decision's features are computed from (and the obstacles, if any)


@dataclass
class RewardDQNConfig:
    env_steps: int = 20_000  # batched env steps of every env
    num_arms: int = 128
    sizes: tuple[int, ...] = (2,)
    gamma: float = 0.99  # per env step: a window of k steps is discounted by gamma^k
    learning_rate: float = 3e-4
    batch: int = 256
    tau: float = 0.005  # Polyak averaging of the target network, per gradient step
    eps_start: float = 0.3  # per-branch epsilon-greedy, linear decay over the first eps_decay of the run
    eps_end: float = 0.05
    eps_decay: float = 0.5
    her: int = 4  # hindsight relabels per transition (0: none)
    buffer: int = 400_000
    warmup: int = 2_000  # transitions per env before updates start
    updates: int = 1  # gradient steps per env step
    hidden: int = 128
    log_every: int = 500  # env steps between logged rows
    eval_arms: int = 64  # arms per size of the held-out check at each logged row (0: none)
    n_step: int = 1  # decision windows per transition (n-step returns; 1: one-step TD)


def _snapshot(f, ids: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The raw fields a decision's features come from, for arms ``ids`` (copies)."""
    pick = (lambda t: t.clone()) if ids is None else (lambda t: t[ids].clone())
    raw = {k: pick(getattr(f, k)) for k in RAW}
    raw["bases"] = raw["bases"][..., :3, :]
    if f.obstacles is not None:
        raw["spheres"], raw["present"] = pick(f.obstacles), pick(f.present)
    return raw


def _features(raw: dict[str, torch.Tensor], goal: torch.Tensor | None = None) -> torch.Tensor:
    return sg.features(raw["q"], raw["tips"], raw["bases"], raw["goal"] if goal is None else goal,
                       raw.get("spheres"), raw.get("present"))


class Episodes:
    """Every arm's closed windows of the episode it is playing; at the episode's end they become transitions (and
    their hindsight copies)."""

    def __init__(self, num_arms: int):
        self.arms: list[list[dict]] = [[] for _ in range(num_arms)]

    def add(self, arm: int, window: dict) -> None:
        self.arms[arm].append(window)

    def end(self, arm: int) -> list[dict]:
        out, self.arms[arm] = self.arms[arm], []
        return out


def _cat(windows: list[dict], key: str) -> dict[str, torch.Tensor] | torch.Tensor:
    if isinstance(windows[0][key], dict):
        return {k: torch.stack([w[key][k] for w in windows]) for k in windows[0][key]}
    return torch.stack([torch.as_tensor(w[key]) for w in windows])


def transitions(windows: list[dict], her: int, tolerance: float, gamma: float, gen: torch.Generator,
                n_step: int = 1) -> tuple:
    """An episode's windows (in order) as (s, a, r, s2, d, discount) rows: as played, and ``her`` copies of each
    with the goal replaced by the end effector of the same or a later window (its reward and end recomputed).
    ``n_step``: each row spans up to that many windows (to the first that ends its episode): its reward is theirs
    discounted, ``-(1 - gamma^K)`` over their K steps (-1 if the last collided), its discount ``gamma^K``."""
    k = len(windows)
    s_raw, s2_raw = _cat(windows, "s"), _cat(windows, "s2")
    a, steps = _cat(windows, "a"), _cat(windows, "k").float()
    reached, collided = _cat(windows, "reached").bool(), _cat(windows, "collided").bool()
    achieved = s2_raw["tips"][:, -1]
    idx = torch.arange(k)
    span = (idx[None] >= idx[:, None]) & (idx[None] < idx[:, None] + n_step)  # [i, m]: window m within row i's reach
    goals = [None]
    for _ in range(her):
        later = idx + (torch.rand(k, generator=gen) * (k - idx)).long()
        goals.append(achieved[later])
    out = []
    for goal in goals:
        hit = reached[None].expand(k, k) if goal is None else (achieved[None] - goal[:, None]).norm(dim=-1) < tolerance
        ends = (hit | collided[None]) & span
        last = torch.where(ends.any(1), ends.float().argmax(1), (idx + n_step - 1).clamp(max=k - 1))
        disc = torch.where(span & (idx[None] <= last[:, None]), gamma ** steps[None], torch.ones(())).prod(1)
        d = ends[idx, last]
        r = torch.where(collided[last] & d, -torch.ones(k), -(1 - disc))
        s, s2 = _features(s_raw, goal), _features({key: v[last] for key, v in s2_raw.items()}, goal)
        out.append((s, a, r, s2, d.float(), disc))
    return tuple(torch.cat(parts) for parts in zip(*out, strict=True))


def _returns(windows: list[dict], gamma: float) -> list[tuple[float, float]]:
    """(Q at the decision, the discounted return that followed) of a finished episode's windows, where the return is
    whole: the episode ended in a success (``-(1 - gamma^T)``, T steps to its end) or a collision (-1)."""
    if windows[-1]["collided"]:
        return [(w["q"], -1.0) for w in windows]
    if not windows[-1]["reached"]:  # (a time-out: the return is cut off, not known)
        return []
    left = torch.tensor([w["k"] for w in windows]).flip(0).cumsum(0).flip(0)  # steps from each decision to the end
    return [(w["q"], -(1.0 - gamma ** float(t))) for w, t in zip(windows, left, strict=True)]


def train(local: str = "local-ppo-beta", seed: int = 0, config: RewardDQNConfig | None = None,
          log_dir: str | None = "runs/goal_setter_dqn", progress: bool = True, mix: tuple[dict, ...] = ({},),
          start: str | None = None, save_every: int | None = None) -> dict:
    """Learn the branching DQN goal-setter from reward over the frozen local policy ``local`` (default: the
    reward-only one) on arms of ``config.sizes`` and the tasks of ``mix``; ``start``: go on from a goal-setter this
    recipe wrote (a curriculum over N), which must itself have had no teacher; ``save_every``: also write
    ``subgoals_at_{arm-steps}.pt`` every this many env steps and at the end. Returns the checkpoint, the history
    (its rows: env and arm steps, loss, epsilon, mean Q vs the Monte-Carlo return, held-out success per size) and
    the wall time."""
    cfg = config or RewardDQNConfig()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = actor(local_part(local))[0]
    before = 0
    if start is not None:
        data = load_checkpoint(start, "hierarchical")
        if data.get("head") != "dqn" or data.get("info", {}).get("teacher") != "none":
            raise ValueError(f"start: {start} is not a reward-only DQN goal-setter (head {data.get('head')!r}, "
                             f"teacher {data.get('info', {}).get('teacher', 'not recorded')!r})")
        before = int(data["info"].get("arm_steps", 0))
    mix = tuple({**m, "terminate_on_collision": True} if m.get("num_obstacles") else m for m in mix)
    envs = [GoalSetterEnv(cfg.num_arms, n, policy, seed + 97 * i + 13 * j, **m)
            for i, n in enumerate(cfg.sizes) for j, m in enumerate(mix)]
    net = sg.BranchQNet(cfg.hidden) if start is None else sg.load_net(data, start)
    net.train()
    target = copy.deepcopy(net).requires_grad_(False)
    optim = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    replays = [Ring(cfg.buffer, s=(e.n, sg.FEATURES), a=(e.n, 3), r=(), s2=(e.n, sg.FEATURES), d=(), g=())
               for e in envs]
    state = [{"open": torch.zeros(e.b, dtype=torch.bool), "k": torch.zeros(e.b), "s": None, "a": None,
              "q": torch.zeros(e.b), "episodes": Episodes(e.b)} for e in envs]
    writer = summary_writer(log_dir)
    history, began, updates, loss = [], time.time(), 0, torch.zeros(())
    values: list[tuple[float, float]] = []  # (Q at a decision, its discounted return) of finished episodes
    steps = tqdm(range(cfg.env_steps), desc="goal-setter DQN (reward only)", disable=not progress)
    for t in steps:
        eps = cfg.eps_start + (cfg.eps_end - cfg.eps_start) * min(1.0, t / max(cfg.eps_decay * cfg.env_steps, 1))
        for env, replay, st in zip(envs, replays, state, strict=True):
            ids = torch.nonzero(env.deciding)[:, 0]
            disp = torch.zeros(env.b, env.n, 3)
            if len(ids):
                raw = _snapshot(env.view.fields(), ids)
                with torch.no_grad():
                    q = net(_features(raw))
                a = q.argmax(-1)
                a = torch.where(torch.rand(a.shape, generator=gen) < eps,
                                torch.randint(len(sg.BINS), a.shape, generator=gen), a)
                disp[ids] = sg.BIN_VALUES[a]
                if st["s"] is None:
                    st["s"] = {k: torch.zeros(env.b, *v.shape[1:]) for k, v in raw.items()}
                    st["a"] = torch.zeros(env.b, env.n, 3, dtype=torch.long)
                for key, v in raw.items():
                    st["s"][key][ids] = v
                st["a"][ids], st["open"][ids], st["k"][ids] = a, True, 0.0
                st["q"][ids] = q.gather(-1, a[..., None])[..., 0].mean((1, 2))
            out, done = env.step(disp, final=_snapshot)  # (env.final: every arm's raw fields before the resets)
            st["distance"] = out.distance
            st["k"] += st["open"].float()
            closing = torch.nonzero((env.deciding | done) & st["open"])[:, 0]
            collided = out.collision if out.collision is not None else torch.zeros(env.b, dtype=torch.bool)
            for arm in closing.tolist():
                st["episodes"].add(arm, {"s": {k: v[arm].clone() for k, v in st["s"].items()},
                                         "s2": {k: v[arm] for k, v in env.final.items()}, "a": st["a"][arm].clone(),
                                         "k": float(st["k"][arm]), "reached": bool(out.success[arm] and done[arm]),
                                         "collided": bool(collided[arm] and done[arm]), "q": float(st["q"][arm])})
            st["open"][closing] = False
            for arm in torch.nonzero(done)[:, 0].tolist():
                windows = st["episodes"].end(arm)
                if windows:
                    replay.add(*transitions(windows, cfg.her, env.cfg.goal_tolerance, cfg.gamma, gen, cfg.n_step))
                    values += _returns(windows, cfg.gamma)
        if min(r.len for r in replays) >= cfg.warmup:
            for _ in range(cfg.updates):
                loss = 0.0
                for replay in replays:
                    s, a, r, s2, d, g = replay.sample(cfg.batch, gen)
                    q = net(s).gather(-1, a.long()[..., None])[..., 0]
                    with torch.no_grad():
                        best = net(s2).argmax(-1, keepdim=True)
                        q2 = target(s2).gather(-1, best)[..., 0].mean((1, 2))
                        goal = (r + g * (1 - d) * q2).clamp(-1.0, 0.0)[:, None, None]
                    loss = loss + nn.functional.smooth_l1_loss(q, goal.expand_as(q))
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), 10.0)
                optim.step()
                with torch.no_grad():
                    for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                        tp.lerp_(p, cfg.tau)
                updates += 1
        arm_steps = before + (t + 1) * sum(e.b for e in envs)
        if (t + 1) % cfg.log_every == 0 or t + 1 == cfg.env_steps:
            q_mean = sum(v[0] for v in values) / max(len(values), 1)
            g_mean = sum(v[1] for v in values) / max(len(values), 1)
            row = {"env_steps": t + 1, "arm_steps": arm_steps, "updates": updates, "epsilon": eps,
                   "loss": float(loss.detach()) if torch.is_tensor(loss) else float(loss),
                   "q_mean": q_mean, "return_mean": g_mean, "decisions": len(values),
                   "distance_to_goal": float(torch.cat([st["distance"] for st in state]).float().mean())}
            if cfg.eval_arms:
                net.eval()
                row |= {f"success_{n}": evaluate(net, n, cfg.eval_arms, 10_000 + seed, policy=policy)["success_rate"]
                        for n in cfg.sizes}
                net.train()
            values = []
            history.append(row)
            _log(writer, "goal_setter_dqn", row, arm_steps)
            steps.set_postfix({k: f"{v:.2f}" for k, v in row.items() if k.startswith(("success", "q_", "return"))})

        def info(done: int = arm_steps) -> dict:
            return {"trained_by": "RL alone (branching dueling double DQN on decisions, HER; no teacher)",
                    "teacher": "none", "local_source": str(local), "sizes": list(cfg.sizes),
                    "mix": [dict(m) for m in mix], "config": asdict(cfg), "seed": seed, "history": history,
                    "wall_time_s": time.time() - began, "arm_steps": done, **({"start": str(start)} if start else {})}

        if log_dir is not None and save_every and ((t + 1) % save_every == 0 or t + 1 == cfg.env_steps):
            sg.save(Path(log_dir) / f"subgoals_at_{arm_steps}.pt", net.eval(), "dqn", local_part(local), info())
            net.train()
    return finish(net, "dqn", local, info(), log_dir, "goal_setter_dqn.pt", writer, began)


@torch.no_grad()
def value_check(net: nn.Module, num_segments: int, num_arms: int = 64, seed: int = 20_000,
                local: str = "local-ppo-beta", gamma: float = 0.99, **cfg) -> dict:
    """The greedy goal-setter's values against its returns: every arm plays one episode; at each decision Q(s, a)
    (the mean over the branches of the chosen bins) and the discounted return that followed (-(1 - gamma^T) to a
    success T steps later, -1 for a collision, a time-out's cut-off return left out). Returns both means, their
    correlation and how many decisions had a whole return."""
    env = GoalSetterEnv(num_arms, num_segments, actor(local_part(local))[0], seed, **cfg)
    finished = torch.zeros(num_arms, dtype=torch.bool)
    decided: list[list[tuple[float, int]]] = [[] for _ in range(num_arms)]  # (Q, the step it was taken at)
    pairs, t = [], 0
    while not bool(finished.all()):
        ids = torch.nonzero(env.deciding & ~finished)[:, 0]
        disp = torch.zeros(env.b, env.n, 3)
        if len(ids):
            q = net(env.features(ids))
            a = q.argmax(-1)
            disp[ids] = sg.BIN_VALUES[a]
            for arm, value in zip(ids.tolist(), q.gather(-1, a[..., None])[..., 0].mean((1, 2)).tolist(), strict=True):
                decided[arm].append((value, t))
        out, done = env.step(disp)
        t += 1
        for arm in torch.nonzero(done & ~finished)[:, 0].tolist():
            collided = out.collision is not None and bool(out.collision[arm])
            if collided or bool(out.success[arm]):
                pairs += [(v, -1.0 if collided else -(1.0 - gamma ** (t - at))) for v, at in decided[arm]]
        finished |= done
    q, g = torch.tensor(pairs).T if pairs else (torch.zeros(0), torch.zeros(0))
    corr = float(torch.corrcoef(torch.stack([q, g]))[0, 1]) if len(pairs) > 2 else float("nan")
    return {"q_mean": float(q.mean()), "return_mean": float(g.mean()), "correlation": corr, "decisions": len(pairs)}


__all__ = ["RewardDQNConfig", "train", "transitions", "value_check"]
