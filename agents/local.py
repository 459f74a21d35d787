"""Phase 1: one shared local PPO policy for every segment, trained with rsl-rl on random sub-goals.

Every segment of every arm is one row of ``LocalSegmentsVecEnv``; one policy over all rows *is* the
shared-parameter local controller. Checkpoints are rsl-rl's own format plus our metadata under ``infos``.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner

from segmented_arm_env import task
from segmented_arm_env.multiagent import segment_agent
from segmented_arm_env.vec_env import LocalSegmentsVecEnv

from .checkpoints import load_checkpoint, policy_from_checkpoint

TRAIN_TOLERANCE = 0.03
TRAIN_ACTION_PENALTY = 0.0  # 0.1 was tried: no better at holding, worse at reaching (see RESULTS.md)
EVAL_TOLERANCE = 0.05
DEMO_STD = 0.05  # action noise PPO starts from after cloning the IK expert
DEMO_HOLD = 20  # DAgger: a reached random sub-goal is redrawn after this many more steps within tolerance
DEMO_STEPS = 48  # DAgger: env steps per round
TRAIN_CFG = {
    "num_steps_per_env": 32,
    "save_interval": 25,
    "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
    "algorithm": {
        "class_name": "PPO", "num_learning_epochs": 5, "num_mini_batches": 4, "clip_param": 0.2, "gamma": 0.97,
        "lam": 0.95, "value_loss_coef": 1.0, "entropy_coef": 0.002, "learning_rate": 1e-3, "max_grad_norm": 1.0,
        "schedule": "adaptive", "desired_kl": 0.01,
    },
    "actor": {
        "class_name": "MLPModel", "hidden_dims": [128, 128], "activation": "elu", "obs_normalization": True,
        "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.4},
    },
    "critic": {"class_name": "MLPModel", "hidden_dims": [128, 128], "activation": "elu", "obs_normalization": True},
    "logger": "tensorboard",
}


class SegarmRunner(OnPolicyRunner):
    """rsl-rl's runner; every checkpoint also records how to rebuild the env and policy (``infos``), and how many
    PPO iterations it holds, so that a resumed run starts with the next one (rsl-rl's ``iter`` is the index of the
    last iteration run, and ``learn`` starts from it: a resumed run would repeat it)."""

    def __init__(self, env, train_cfg: dict, log_dir: str | None, device: str, meta: dict):
        super().__init__(env, train_cfg, log_dir, device)
        self.meta, self.iterations_done, self._learning = meta, 0, False

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        self.current_learning_iteration = self.iterations_done
        self._learning = True
        try:
            super().learn(num_learning_iterations, init_at_random_ep_len)
        finally:
            self._learning = False
        self.iterations_done = self.current_learning_iteration + 1

    def save(self, path: str, infos: dict | None = None) -> None:
        done = self.current_learning_iteration + 1 if self._learning else self.iterations_done
        super().save(path, {**self.meta, "iterations_done": done, **(infos or {})})

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None):
        infos = super().load(path, load_cfg, strict, map_location)
        done = (infos or {}).get("iterations_done")
        if load_cfg is None or load_cfg.get("iteration"):  # (a checkpoint from before this count: its iter)
            self.iterations_done = self.current_learning_iteration if done is None else done
        return infos


def make_runner(num_envs: int, num_segments: int, seed: int, log_dir: str | None, device: str = "cpu",
                coordinator=None, **env_cfg) -> tuple[SegarmRunner, LocalSegmentsVecEnv]:
    torch.manual_seed(seed)
    env = LocalSegmentsVecEnv(num_envs, num_segments=num_segments, device=device, seed=seed,
                              coordinator=coordinator, **env_cfg)
    cfg = copy.deepcopy(TRAIN_CFG)
    cfg["seed"] = seed
    meta = {"kind": "local", "num_segments_trained": num_segments, "num_envs": num_envs, "env_cfg": env_cfg,
            "subgoals": "random" if coordinator is None else "coordinator",
            "actor_cfg": TRAIN_CFG["actor"], "obs_dim": int(env.get_observations()["policy"].shape[-1]),
            "segment_obs": task.SEGMENT_LAYOUT}
    return SegarmRunner(env, cfg, log_dir, device, meta), env


def train(num_envs: int = 256, num_segments: int = 4, iterations: int = 700, seed: int = 0,
          log_dir: str | None = "runs/local", resume: str | None = None, device: str = "cpu", coordinator=None,
          demonstrations: int = 0, progress: bool = True, also: dict | None = None, **env_cfg) -> dict:
    """Train (or resume) the shared local policy; returns the final checkpoint path, wall time and throughput.

    ``demonstrations``: first clone the IK expert into the actor (fresh, or the ``resume``d one) for this many
    DAgger rounds (:mod:`agents.demonstrations`), then run ``iterations`` of PPO (0: the cloned policy as it is).
    Training uses a tighter tolerance (``TRAIN_TOLERANCE``) than the 0.05 the policy is evaluated at: the reward
    pays for being inside the ball, so the policy settles just inside its edge; training on a smaller ball puts
    that edge well inside the evaluation one. ``also`` (N -> coordinator callable): DAgger on arms of these sizes
    too, under their coordinators, with as many segment rows each as the main env.
    """
    env_cfg.setdefault("goal_tolerance", TRAIN_TOLERANCE)
    env_cfg.setdefault("action_penalty", TRAIN_ACTION_PENALTY)
    if demonstrations:
        env_cfg.setdefault("subgoal_hold", DEMO_HOLD)  # more states on a reached sub-goal: learn to hold still
    runner, env = make_runner(num_envs, num_segments, seed, log_dir, device, coordinator, **env_cfg)
    start = time.time()
    result = {}
    if resume:
        trained_n = load_checkpoint(resume)["infos"].get("num_segments_trained")  # clear error if bad
        # the critic sees the arm's global state, sized by N: on another N only the actor carries over
        runner.load(resume, None if trained_n == num_segments else {"actor": True, "iteration": True})
    if demonstrations:
        from .demonstrations import SegmentIKExpert, dagger

        expert = SegmentIKExpert(env.cfg.arm.segment, env.cfg.max_joint_step, device=device, seed=seed)
        writer = None
        if log_dir is not None:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(log_dir)
        envs = [env, *[LocalSegmentsVecEnv(max(1, num_envs * num_segments // n), num_segments=n, device=device,
                                           seed=seed + 1 + k, coordinator=c, **env_cfg)
                       for k, (n, c) in enumerate((also or {}).items())]]
        result["dagger_losses"] = dagger(runner.alg.actor, envs, expert, demonstrations, DEMO_STEPS,
                                         writer=writer, progress=progress)
        if writer is not None:
            writer.close()
        with torch.no_grad():  # PPO explores around the cloned mean, not with the initial (large) noise
            runner.alg.actor.distribution.std_param.fill_(DEMO_STD)
        result["dagger_wall_time_s"] = time.time() - start
        runner.meta = {**runner.meta, "demonstrations": demonstrations, "ppo_iterations": iterations,
                       "demonstration_arm_steps": demonstrations * DEMO_STEPS * sum(e.num_arms for e in envs),
                       "demonstration_segments": [e.num_segments for e in envs]}
    if iterations:
        runner.learn(iterations)
    wall = time.time() - start
    samples = iterations * TRAIN_CFG["num_steps_per_env"] * env.num_envs
    path = None
    if log_dir is not None:
        path = str(Path(log_dir) / f"model_{runner.current_learning_iteration}.pt")
        if not iterations:
            Path(log_dir).mkdir(parents=True, exist_ok=True)
            runner.save(path)
    return {"checkpoint": path, "wall_time_s": wall, "segment_samples": samples,
            "segment_samples_per_s": samples / wall, "iterations": iterations, **result}


class LocalController:
    """The shared local policy for every ``segment_*`` agent of a ``parallel_env`` of any N.

    ``act(observations)`` returns actions for the segments only: the sub-goals come from whoever plays
    ``coordinator_0`` (add its action to the dict before stepping).
    """

    def __init__(self, checkpoint: str | Path, num_segments: int, device: str = "cpu", kind: str = "local"):
        self.policy, self.meta = policy_from_checkpoint(checkpoint, device, kind, num_segments)
        self.num_segments, self.device = num_segments, device
        self.agents = [segment_agent(i) for i in range(num_segments)]

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(K, D) segment observations -> (K, 6) actions in [-1, 1]."""
        from tensordict import TensorDict

        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        out = self.policy(TensorDict({"policy": x}, batch_size=[x.shape[0]]))
        return out.clamp(-1.0, 1.0).cpu().numpy()

    def check(self, observations: dict) -> np.ndarray:
        """(N, D) segment observations from a PettingZoo dict; a ``ValueError`` names what is missing or wrong."""
        missing = [a for a in self.agents if a not in observations]
        if missing:
            raise ValueError(f"observations: missing {missing} (this controller drives {self.num_segments} "
                             f"segments: {self.agents[0]} .. {self.agents[-1]})")
        if len(observations) > self.num_segments + 1:  # (more segments than it drives: say so, drop none silently)
            extra = [a for a in observations if str(a).startswith("segment_") and a not in self.agents]
            if extra:
                raise ValueError(f"observations: {extra} beyond the {self.num_segments} segments this controller "
                                 f"drives: load it with num_segments={self.num_segments + len(extra)}")
        dim = int(self.meta["obs_dim"])
        try:
            obs = np.array([observations[a] for a in self.agents], dtype=np.float32)
            ok = obs.shape == (self.num_segments, dim) and np.isfinite(obs).all()
        except (TypeError, ValueError):
            ok = False
        if not ok:  # (say which agent's observation is wrong, and how)
            for a in self.agents:
                x = np.asarray(observations[a])
                numeric = x.shape == (dim,) and np.issubdtype(x.dtype, np.number)
                if not numeric or not np.isfinite(x).all():
                    got = "NaN or inf" if numeric else f"{x.dtype} of shape {x.shape}"
                    raise ValueError(f"observations[{a!r}]: expected a finite float array of shape ({dim},), got {got}")
            raise ValueError(f"observations: expected {self.num_segments} finite float arrays of shape ({dim},)")
        return obs

    def act(self, observations: dict) -> dict:
        return dict(zip(self.agents, self.act_batch(self.check(observations)), strict=True))


def evaluate_random_subgoals(checkpoint: str | Path, num_segments: int = 4, num_envs: int = 256, steps: int = 400,
                             seed: int = 12345, device: str = "cpu", tolerance: float = EVAL_TOLERANCE) -> dict:
    """Fraction of random sub-goals reached within ``tolerance`` per segment, on held-out seeds (batched)."""
    policy, meta = policy_from_checkpoint(checkpoint, device)
    env_cfg = {**meta.get("env_cfg", {}), "goal_tolerance": tolerance}
    env = LocalSegmentsVecEnv(num_envs, num_segments=num_segments, device=device, seed=seed, **env_cfg)
    obs = env.get_observations()
    ended, errors = 0, 0.0  # a sub-goal's final error: its distance in the step it was redrawn (or its episode ended)
    with torch.inference_mode():
        for _ in range(steps):
            obs, *_ = env.step(policy(obs).clamp(-1.0, 1.0))
            renewed = env.engine.subgoal_age == 0
            ended += int(renewed.sum())
            errors += float(env.last_subgoal_distance[renewed].sum())
    hits = env.engine.subgoal_hits.sum(0).double()
    misses = env.engine.subgoal_misses.sum(0).double()
    per_segment = (hits / (hits + misses).clamp(min=1)).tolist()
    total = float(hits.sum() / (hits + misses).sum().clamp(min=1))
    return {"task": "local", "num_segments": num_segments, "success_rate": total, "per_segment": per_segment,
            "subgoals": int((hits + misses).sum()), "seed": seed,
            "mean_final_error": errors / max(1, ended)}
