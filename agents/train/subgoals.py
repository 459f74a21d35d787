"""Training the learned goal-setter (:mod:`agents.policies.subgoals`) over the frozen shared local policy.

:class:`SubgoalEnv` runs B arms on the batched engine with base-frame sub-goals, as the hierarchical controller
hands them out: at every step, the arms whose window closed (``subgoal_period`` steps, or every sub-goal reached)
get new sub-goals, their tips moved by the goal-setter's displacements. One transition per arm and decision
window (a semi-MDP): the features at the decision, the displacements, the window's reward (progress toward the goal,
a bonus on success, a penalty on collision), the features at the next decision.

- :func:`imitate`: DAgger of the obstacle-aware IK teacher (:class:`~agents.experts.avoid.ClearancePlanner`, a
  bounded step of whole-chain DLS IK with a clearance term); the teacher labels every decision state the student
  visits, and acts in a share of the arms that decays to zero.
- :func:`reinforce`: RL from the window rewards, warm-started from the imitation: TD3 with a behaviour-cloning
  term toward the teacher's labels (seed 003: demonstrations and a BC loss) for the continuous head, double DQN
  with a target network, replay, epsilon decay and a large-margin demonstration loss (DQfD) for the branching
  DQN head. The BC weight decays, so the rewards decide.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from segmented_arm_env import oracle
from segmented_arm_env.config import make_config
from segmented_arm_env.vec_env import TorchArm

from ..checkpoints import load_checkpoint, policy_from_checkpoint
from ..curves import summary_writer
from ..experts.avoid import ClearancePlanner
from ..policies import subgoals as sg
from ..policies.local import local_actions

SUCCESS_BONUS = 10.0
COLLISION_PENALTY = 1.0  # per step in contact (the window reward sums it)
TEACHER_STEP = 0.25  # (rad) the teacher's joint travel per decision
# what the goal-setter trains on: free space, one sphere in the way, four stuck joints (unobserved)
MIX = ({}, {"num_obstacles": 1, "obstacle_placement": "path"}, {"joint_failures": 4, "failure_mode": "stuck"})


class SubgoalEnv:
    """B arms driven by a frozen local policy, their sub-goals set at each arm's decisions (see the module)."""

    def __init__(self, num_arms: int, num_segments: int, policy, seed: int = 0, **cfg):
        cfg = {"reward_mode": "progress", "success_bonus": SUCCESS_BONUS, "collision_penalty": COLLISION_PENALTY,
               **cfg, "subgoal_source": "coordinator", "coordinator_action": "continuous", "subgoal_frame": "base"}
        self.cfg = make_config(num_segments=num_segments, **cfg)
        self.engine = TorchArm(self.cfg, num_arms, seed=seed).engine
        self.b, self.n, self.policy = num_arms, num_segments, policy
        self.teacher = ClearancePlanner(self.cfg.arm, max_step=TEACHER_STEP)
        self.obstacles = self.cfg.obstacle_slots_exist
        self.episodes, self.successes, self.collisions = 0, 0, 0

    @property
    def deciding(self) -> torch.Tensor:
        return self.engine.decision

    def features(self, ids: torch.Tensor | None = None) -> torch.Tensor:
        e = self.engine
        pick = (lambda t: t) if ids is None else (lambda t: t[ids])
        spheres = present = None
        if self.obstacles:
            spheres, present = pick(e.spheres), pick(e.sphere_present)
        return sg.features(pick(e.q), pick(e.tips), pick(e.bases), pick(e.goal), spheres, present)

    def teach(self, ids: torch.Tensor) -> torch.Tensor:
        """(k, N, 3) the teacher's displacements for arms ``ids``: its planned tips in their base frames - the tips,
        clipped to the goal-setter's box."""
        e = self.engine
        q, goal = e.q[ids].reshape(len(ids), -1).double().numpy(), e.goal[ids].double().numpy()
        spheres = None
        if self.obstacles:
            s, p = e.spheres[ids].double().numpy(), e.sphere_present[ids].numpy() > 0.5
        out = np.empty((len(ids), self.n, 3))
        for k in range(len(ids)):
            if self.obstacles:
                spheres = s[k][p[k]]
            plan = self.teacher.plan_angles(q[k], goal[k], spheres=spheres)
            out[k] = oracle.targets(self.teacher.kin, plan)[1]
        disp = torch.as_tensor(out, dtype=e.dtype) - e.tip_local[ids]
        return disp.clamp(-sg.MAX_STEP, sg.MAX_STEP)

    def step(self, disp: torch.Tensor):
        """One env step; ``disp`` (B, N, 3): the displacements of the arms deciding now (the others' are ignored).
        Returns the step's outcome and the (B,) done flags (the done arms are reset)."""
        e = self.engine
        with torch.no_grad():
            out = e.step(local_actions(self.policy, e), e.tip_local + disp)
        done = out.terminated | out.truncated
        if bool(done.any()):
            self.episodes += int(done.sum())
            self.successes += int(out.success[done].sum())
            if e.checks:
                self.collisions += int(e.collided[done].sum())
            e.reset(torch.nonzero(done)[:, 0])
        return out, done

    def rates(self) -> dict:
        """Success and collision rates of the episodes finished since the last call."""
        n = max(self.episodes, 1)
        out = {"episodes": self.episodes, "success": self.successes / n, "collision": self.collisions / n}
        self.episodes = self.successes = self.collisions = 0
        return out


def _envs(policy, sizes: tuple[int, ...], num_arms: int, seed: int, mix: tuple[dict, ...]) -> list[SubgoalEnv]:
    return [SubgoalEnv(num_arms, n, policy, seed + 97 * i + 13 * j, **cfg)
            for i, n in enumerate(sizes) for j, cfg in enumerate(mix)]


@dataclass
class ImitationConfig:
    rounds: int = 30
    steps: int = 60  # env steps per env and round
    num_arms: int = 64
    sizes: tuple[int, ...] = (4, 8)
    updates: int = 200  # gradient steps per round
    batch: int = 256
    learning_rate: float = 1e-3
    buffer: int = 60_000  # decision states kept per env
    teacher_rounds: int = 10  # the teacher's share of the arms decays from 1 to 0 over these rounds
    hidden: int = 128


class _Buffer:
    def __init__(self, size: int, n: int, label: int = 3):
        self.x = torch.zeros(size, n, sg.FEATURES)
        self.y = torch.zeros(size, n, label)
        self.size, self.len, self.pos = size, 0, 0

    def add(self, x: torch.Tensor, y: torch.Tensor) -> None:
        k = x.shape[0]
        idx = (self.pos + torch.arange(k)) % self.size
        self.x[idx], self.y[idx] = x, y
        self.pos, self.len = (self.pos + k) % self.size, min(self.len + k, self.size)

    def sample(self, k: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        idx = torch.randint(self.len, (k,), generator=gen)
        return self.x[idx], self.y[idx]


def _act(net: nn.Module, env: SubgoalEnv, ids: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    disp = torch.zeros(env.b, env.n, 3)
    if len(ids):
        with torch.no_grad():
            disp[ids] = sg.displacement(net, x)
    return disp


def imitate(local: str = "default", seed: int = 0, config: ImitationConfig | None = None,
            log_dir: str | None = "runs/subgoals", progress: bool = True, net: nn.Module | None = None,
            mix: tuple[dict, ...] = MIX) -> dict:
    """DAgger of the teacher into the continuous goal-setter; returns the checkpoint path and per-round rates."""
    cfg = config or ImitationConfig()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = policy_from_checkpoint(local)[0]
    net = net or sg.SubgoalNet(cfg.hidden)
    optim = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    envs = _envs(policy, cfg.sizes, cfg.num_arms, seed, mix)
    buffers = [_Buffer(cfg.buffer, e.n) for e in envs]
    writer = summary_writer(log_dir)
    history, start = [], time.time()
    rounds = range(cfg.rounds)
    if progress:
        from tqdm import tqdm
        rounds = tqdm(rounds, desc="goal-setter DAgger")
    for r in rounds:
        share = max(0.0, 1.0 - r / max(cfg.teacher_rounds, 1))
        for env, buf in zip(envs, buffers, strict=True):
            for _ in range(cfg.steps):
                ids = torch.nonzero(env.deciding)[:, 0]
                disp = torch.zeros(env.b, env.n, 3)
                if len(ids):
                    x, y = env.features(ids), env.teach(ids)
                    buf.add(x, y)
                    teacher = torch.rand(len(ids), generator=gen) < share
                    with torch.no_grad():
                        disp[ids] = torch.where(teacher[:, None, None], y, sg.displacement(net, x))
                env.step(disp)
        losses = []
        for _ in range(cfg.updates):
            loss = 0.0
            for buf in buffers:
                x, y = buf.sample(cfg.batch, gen)
                loss = loss + ((net(x) - y / sg.MAX_STEP) ** 2).mean()
            optim.zero_grad()
            loss.backward()
            optim.step()
            losses.append(float(loss) / len(buffers))
        rates = [env.rates() for env in envs]
        row = {"round": r, "teacher_share": share, "loss": float(np.mean(losses)),
               **{f"success_{e.n}_{j % len(mix)}": x["success"] for j, (e, x) in enumerate(zip(envs, rates))}}
        history.append(row)
        if writer is not None:
            for k, v in row.items():
                writer.add_scalar(f"subgoals/{k}", v, r)
        if progress:
            rounds.set_postfix(loss=f"{row['loss']:.4f}", **{k[8:]: f"{v:.2f}" for k, v in row.items()
                                                           if k.startswith("success")})
    path = None
    if log_dir is not None:
        path = sg.save(Path(log_dir) / "subgoals_imitation.pt", net, "continuous", load_checkpoint(local),
                       {"trained_by": "imitation (DAgger of the clearance IK teacher)", "local_source": str(local),
                        "sizes": list(cfg.sizes), "mix": [dict(m) for m in mix], "config": asdict(cfg),
                        "seed": seed, "history": history, "wall_time_s": time.time() - start})
    if writer is not None:
        writer.close()
    return {"checkpoint": str(path) if path else None, "history": history, "wall_time_s": time.time() - start,
            "net": net}


@torch.no_grad()
def evaluate(net: nn.Module, num_segments: int, num_arms: int = 128, seed: int = 12345, local: str = "default",
             policy=None, **cfg) -> dict:
    """Batched check of a goal-setter: every arm plays one episode; success and collision rates."""
    policy = policy if policy is not None else policy_from_checkpoint(local)[0]
    env = SubgoalEnv(num_arms, num_segments, policy, seed, **cfg)
    finished = torch.zeros(num_arms, dtype=torch.bool)
    success = torch.zeros(num_arms, dtype=torch.bool)
    collided = torch.zeros(num_arms, dtype=torch.bool)
    steps = 0
    while not bool(finished.all()):
        ids = torch.nonzero(env.deciding)[:, 0]
        e = env.engine
        hit = e.collided.clone() if e.checks else collided
        out, done = env.step(_act(net, env, ids, env.features(ids) if len(ids) else None))
        new = done & ~finished
        success |= new & out.success
        if e.checks:
            collided |= new & (hit | out.collision)
        finished |= done
        steps += 1
    return {"num_segments": num_segments, "episodes": num_arms, "success_rate": float(success.float().mean()),
            "collision_rate": float(collided.float().mean()), "steps": steps}


def teacher_copy(net: nn.Module) -> nn.Module:
    return copy.deepcopy(net).requires_grad_(False)
