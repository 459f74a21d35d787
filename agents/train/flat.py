"""The flat baselines: one policy over all 6N joints on ``FlatArmVecEnv``, no hierarchy.

Flat PPO (rsl-rl) and flat DQN over discretised joint steps (:func:`~agents.policies.flat.action_table`: hold, or
move one joint by ``+/-max_joint_step``). The paper's handicap in the flat methods' favour is the default: twice
the steps per episode (``max_cycles=400``), a wider initial action noise than the local policy's (PPO) and more
exploration (DQN: epsilon ends at 0.1, not 0.05). Flat DQN treats time-outs as terminal in its targets (the
observation carries no clock).
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import torch
from tqdm import tqdm

from segmented_arm_env.views.vec_env import FlatArmVecEnv

from ..algorithms import dqn
from ..algorithms.dqn import DQNConfig
from ..algorithms.ppo import SegarmRunner, ppo_config
from ..checkpoints import load_checkpoint, write
from ..curves import summary_writer
from ..policies.flat import action_table

FLAT_ENV = {"max_cycles": 400, "reward_mode": "progress"}


def flat_ppo_config(**top) -> dict:
    """Flat PPO's config: wider networks, more initial noise, a longer horizon than the local policy's."""
    return ppo_config([256, 256], init_std=0.6, gamma=0.99, **top)


FLAT_CFG = flat_ppo_config()


def make_runner(num_envs: int, num_segments: int, seed: int, log_dir: str | None, device: str = "cpu",
                save_interval: int | None = None, **env_cfg) -> tuple[SegarmRunner, FlatArmVecEnv]:
    torch.manual_seed(seed)
    env_cfg = {**FLAT_ENV, **env_cfg}
    env = FlatArmVecEnv(num_envs, num_segments=num_segments, device=device, seed=seed, **env_cfg)
    cfg = flat_ppo_config(seed=seed, save_interval=save_interval or FLAT_CFG["save_interval"])
    meta = {"kind": "flat", "num_segments_trained": num_segments, "env_cfg": env_cfg, "actor_cfg": FLAT_CFG["actor"],
            "obs_dim": int(env.get_observations()["policy"].shape[-1]), "num_actions": env.num_actions}
    return SegarmRunner(env, cfg, log_dir, device, meta), env


def train(num_envs: int = 512, num_segments: int = 4, iterations: int = 300, seed: int = 0,
          log_dir: str | None = "runs/flat_ppo", resume: str | None = None, device: str = "cpu",
          save_interval: int | None = None, **env_cfg) -> dict:
    """Train (or resume) flat PPO; returns the checkpoint path, wall time and env-step count."""
    runner, env = make_runner(num_envs, num_segments, seed, log_dir, device, save_interval, **env_cfg)
    if resume:
        load_checkpoint(resume, "flat")
        runner.load(resume)
    start = time.time()
    runner.learn(iterations)
    wall = time.time() - start
    path = str(Path(log_dir) / f"model_{runner.current_learning_iteration}.pt") if log_dir is not None else None
    steps = iterations * FLAT_CFG["num_steps_per_env"] * env.num_envs
    return {"checkpoint": path, "wall_time_s": wall, "arm_steps": steps, "arm_steps_per_s": steps / wall,
            "iterations": iterations}


class FlatTask:
    """Flat DQN's view of ``FlatArmVecEnv``: every arm chooses a joint step at every env step."""

    def __init__(self, env: FlatArmVecEnv, num_segments: int):
        self.env, self.table = env, action_table(num_segments)
        self.num_actions = len(self.table)

    def observe(self) -> torch.Tensor:
        return self.env.get_observations()["policy"]

    def deciding(self) -> None:
        return None

    def step(self, action: torch.Tensor, chosen: bool) -> dqn.Outcome:
        obs, reward, dones, _ = self.env.step(self.table[action])
        obs = obs["policy"]  # (the env restarts finished arms: their next state is unused, as terminal)
        successes = self.env.last_success[dones].tolist() if bool(dones.any()) else []
        return dqn.Outcome(None, reward.float(), obs, dones.float(), successes, obs)

    def distance(self) -> float:
        return float(self.env.last_distance.mean())


def default_dqn_config() -> DQNConfig:
    return DQNConfig(eps_end=0.1)


def train_dqn(num_segments: int = 4, seed: int = 0, config: DQNConfig | None = None,
              log_dir: str | None = "runs/flat_dqn", progress: bool = True, save_every: int | None = None,
              **env_cfg) -> dict:
    """Train flat DQN on ``FlatArmVecEnv``; returns the checkpoint path and statistics.

    ``save_every``: also write a checkpoint every this many env steps (learning curves).
    """
    cfg = config or default_dqn_config()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    env_cfg = {**FLAT_ENV, **env_cfg}
    task = FlatTask(FlatArmVecEnv(cfg.num_arms, num_segments=num_segments, seed=seed, **env_cfg), num_segments)
    obs_dim = task.observe().shape[-1]
    qnet = dqn.q_network(obs_dim, cfg.hidden, task.num_actions)
    optim = torch.optim.Adam(qnet.parameters(), lr=cfg.learning_rate)

    def checkpoint(env_steps: int) -> Path:
        return write(Path(log_dir) / f"flat_dqn_{env_steps}.pt",
                     {"kind": "flat_dqn", "q_state_dict": qnet.state_dict(), "dqn_config": asdict(cfg),
                      "num_segments": num_segments, "env_cfg": env_cfg, "obs_dim": int(obs_dim)})

    return dqn.learn(task, qnet, optim, cfg, gen, 0, log_dir, "flat_dqn", None if log_dir is None else checkpoint,
                     save_every, progress, "flat DQN")


def train_dagger(num_segments: int = 4, seed: int = 0, num_envs: int = 64, rounds: int = 30, steps: int = 60,
                 replan: int = 1, updates: int = 25, batch_size: int = 2048, buffer: int = 200_000,
                 learning_rate: float = 1e-3, log_dir: str | None = "runs/flat_dagger", save_every: int | None = None,
                 progress: bool = True, device: str = "cpu", **env_cfg) -> dict:
    """Flat DAgger of the hierarchy's teacher: one policy over all 6N joints (flat PPO's actor, no RL) regresses
    the joint motion toward the plan of the goal-setter's teacher (:class:`~agents.experts.avoid.ClearancePlanner`
    with :data:`~agents.experts.avoid.TEACHER`, a step of ``TEACHER_STEP`` rad, re-planned every ``replan`` steps
    and at every fresh episode; it sees the env's spheres), at the rate limit.

    Round 0 is driven by the teacher, later ones by the student (greedy); every visited state is labelled and
    kept (the last ``buffer``), and the actor's mean takes ``updates`` steps on batches of them after each round
    (:func:`~agents.algorithms.dagger.clone_loss`; by default as many samples per round as the goal-setter's
    DAgger). It separates the hierarchy's gain from its teacher's (Table I's ``flat-dagger`` row). Checkpoints are
    flat PPO's (``model_{round}.pt``, every ``save_every`` rounds and the last), so ``segarm evaluate`` plays them."""
    from ..algorithms.dagger import clone_loss, weights
    from ..experts.avoid import TEACHER, TEACHER_STEP, ClearancePlanner

    runner, env = make_runner(num_envs, num_segments, seed, log_dir, device, **env_cfg)  # (rsl-rl's actor, no PPO)
    actor, b = runner.alg.actor, env.num_envs
    planner = ClearancePlanner(env.cfg.arm, max_step=TEACHER_STEP, **TEACHER)
    plan = env.fields().q.reshape(b, -1).double().cpu().numpy().copy()
    stale, age = torch.ones(b, dtype=torch.bool), 0
    optim = torch.optim.Adam(actor.mlp.parameters(), lr=learning_rate)
    gen = torch.Generator().manual_seed(seed)
    xs, ys, t0, writer = [], [], time.time(), summary_writer(log_dir)

    def label() -> torch.Tensor:
        f = env.fields()
        q, goal = f.q.reshape(b, -1).double().cpu().numpy(), f.goal.double().cpu().numpy()
        sees = env.cfg.obstacle_slots_exist
        s, p = (f.obstacles.double().cpu().numpy(), f.present.cpu().numpy() > 0.5) if sees else (None, None)
        for i in torch.nonzero(stale)[:, 0].tolist():
            plan[i] = planner.plan_angles(q[i], goal[i], spheres=s[i][p[i]] if sees else None)
        stale.zero_()
        label = torch.as_tensor((plan - q) / env.cfg.max_joint_step, dtype=torch.float32).clamp(-1.0, 1.0)
        return label.to(env.device)

    obs = env.get_observations()
    for r in tqdm(range(rounds), disable=not progress, desc="flat DAgger rounds"):
        for _ in range(steps):
            stale |= age % replan == 0
            y = label()
            xs.append(obs["policy"].clone())
            ys.append(y)
            with torch.no_grad():
                action = y if r == 0 else actor(obs).clamp(-1.0, 1.0)
            obs, _, done, _ = env.step(action)
            stale |= done.cpu().bool()
            age += 1
        actor.train()
        actor.update_normalization({"policy": torch.cat(xs[-steps:])})  # (this round's states)
        x, y = torch.cat(xs)[-buffer:], torch.cat(ys)[-buffer:]
        xs, ys, w = [x], [y], weights(y)
        for _ in range(updates):
            idx = torch.randint(x.shape[0], (batch_size,), generator=gen)
            loss = clone_loss(actor, x[idx], y[idx], w[idx])
            optim.zero_grad()
            loss.backward()
            optim.step()
        actor.eval()
        runner.current_learning_iteration = runner.iterations_done = r + 1
        if writer is not None:  # (on arm-steps, as the goal-setter's logs)
            writer.add_scalar("flat_dagger/loss", loss.item(), (r + 1) * steps * b)
            writer.add_scalar("flat_dagger/distance_to_goal", float(env.last_distance.mean()), (r + 1) * steps * b)
        if log_dir is not None and (r + 1 == rounds or (save_every and (r + 1) % save_every == 0)):
            runner.save(str(Path(log_dir) / f"model_{r + 1}.pt"),
                        {"algo": "flat-dagger", "teacher": "ClearancePlanner (obstacle-aware DLS IK)",
                         "arm_steps": (r + 1) * steps * b, "rounds": rounds, "replan": replan})
    path = str(Path(log_dir) / f"model_{rounds}.pt") if log_dir is not None else None
    return {"checkpoint": path, "wall_time_s": time.time() - t0, "arm_steps": rounds * steps * b}
