"""Phase 1: one shared local policy for every segment, trained with rsl-rl PPO on random sub-goals.

Every segment of every arm is one row of ``LocalSegmentsVecEnv``; one policy over all rows *is* the
shared-parameter local controller. Optionally the IK expert is first cloned into it by DAgger.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch

from segmented_arm_env import maths
from segmented_arm_env.engine import record
from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

from ..algorithms.dagger import DemonstrationLoss, dagger
from ..algorithms.dqn import Ring
from ..algorithms.ppo import DISTRIBUTIONS, SegarmRunner, distribution_of, ppo_config
from ..checkpoints import load_checkpoint
from ..curves import summary_writer
from ..experts.ik import SegmentIKExpert

TRAIN_TOLERANCE = 0.03
TRAIN_ACTION_PENALTY = 0.0
DEMO_STD = 0.05  # action noise PPO starts from after cloning the IK expert
DEMO_HOLD = 20  # DAgger: a reached random sub-goal is redrawn after this many more steps within tolerance
DEMO_STEPS = 48  # DAgger: env steps per round
# PPO of the local policy: rsl-rl's TRAIN_CFG with 2 passes over each rollout (5 before) in 8 mini-batches each (4
# before): the update was ~85% of an iteration on the 2-core machine, and 16 smaller steps kept most of the learning
# per sample that 2 x 2 lost (benchmarks/RESULTS.md, "Local PPO training throughput"). LEGACY_PPO: the update
# before (TRAIN_CFG's own 5 epochs x 4 mini-batches), for benchmarks/train_throughput.py.
LOCAL_PPO = {"algorithm": {"num_learning_epochs": 2, "num_mini_batches": 8}}
LEGACY_PPO = {"algorithm": {"num_learning_epochs": 5, "num_mini_batches": 4}}
# checkpoint infos that say how the actor was taught: kept through a resumed run
TEACHING = ("demonstrations", "demonstration_arm_steps", "demonstration_segments", "demonstration_loss")


def hold_or_reach(hold: float, seed: int = 0, device: str = "cpu", top: bool = False):
    """A training coordinator (``view -> (B, N, 3)`` world-frame sub-goals) like the ``hold`` evaluation: at each
    decision every segment keeps its tip where it is with probability ``hold`` (zero error: learn to stand still
    there), else gets a random reachable point of its own (a random configuration of the segment, from its base).
    In an env of ``subgoal_frame="base"`` the same sub-goals in each segment's base frame (held there: standing
    still at zero error without the world-frame coupling of the segments below). ``top``: the hold task itself,
    every segment but the last keeps its tip, the last always gets a random point (``hold`` unused): the segments
    learn to hold world points while those below them move."""
    if not 0.0 <= hold <= 1.0:
        raise ValueError(f"hold: expected a probability in [0, 1], got {hold!r}")
    generator = torch.Generator(device=device).manual_seed(seed)

    def coordinator(env) -> torch.Tensor:
        f = env.fields()
        b, n = f.tips.shape[:2]
        local = env.random_subgoals(b * n).reshape(b, n, 3)
        keep = torch.rand((b, n, 1), generator=generator, device=local.device) < hold
        if top:
            keep = torch.ones_like(keep)
            keep[:, -1] = False
        if env.cfg.subgoal_frame == "base":
            return torch.where(keep, f.tip_local, local)
        return torch.where(keep, f.tips, maths.to_world(f.bases, local))

    # (what the checkpoint's infos record)
    coordinator.description = f"hold_or_reach(hold={hold}{', top=True' if top else ''})"
    return coordinator


class HardReplay:
    """A training coordinator: :func:`hold_or_reach`'s sub-goals, with the missed random ones replayed (prioritised
    goal replay). At each decision of an arm, each of its segments whose last random sub-goal (fresh or replayed) was
    in force for at least ``min_age`` steps and missed (its tip farther than the env's ``goal_tolerance`` after the
    last step, ``env.last_subgoal_distance``) adds that sub-goal, in its base frame, to a FIFO buffer of
    ``capacity``; each new random sub-goal is then drawn from that buffer with probability ``replay`` instead of
    fresh. Hold sub-goals (probability ``hold``) are as in :func:`hold_or_reach`. ``min_age`` (default
    ``subgoal_period // 2``) keeps sub-goals cut short by an early decision or an episode's end out of the buffer."""

    def __init__(self, hold: float, replay: float, seed: int = 0, device: str = "cpu", capacity: int = 4096,
                 min_age: int | None = None):
        for name, p in (("hold", hold), ("replay", replay)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {p!r}")
        self.hold, self.replay, self.capacity, self.min_age = hold, replay, capacity, min_age
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self.buffer = Ring(capacity, device, goal=(3,))
        self.added = self.replayed = 0  # (counts, for tests and logs)
        self._issued = self._random = self._at = None  # per (B, N): last sub-goals (base frame), random?, issued at
        self.description = f"hard_replay(hold={hold}, replay={replay}, capacity={capacity})"

    @property
    def size(self) -> int:
        """Sub-goals in the buffer."""
        return self.buffer.len

    def push(self, goals: torch.Tensor) -> None:
        """Add (k, 3) base-frame sub-goals to the buffer (oldest overwritten first)."""
        self.added += goals.shape[0]
        self.buffer.add(goals)

    def __call__(self, env) -> torch.Tensor:
        f, e = env.fields(), env.engine
        b, n = f.tips.shape[:2]
        deciding = f.deciding.bool().reshape(b, 1).expand(b, n)
        steps = e.steps.reshape(b, 1).expand(b, n)
        if self._issued is None:
            self._issued = torch.zeros((b, n, 3), dtype=f.tip_local.dtype, device=f.tip_local.device)
            self._random = torch.zeros((b, n), dtype=torch.bool, device=f.tip_local.device)
            self._at = torch.zeros((b, n), dtype=steps.dtype, device=steps.device)
        distance = getattr(env, "last_subgoal_distance", None)
        if distance is not None:  # (steps 0: the arm was reset after its last step, at max_cycles)
            age = torch.where(steps == 0, env.cfg.max_cycles, steps) - self._at
            min_age = env.cfg.subgoal_period // 2 if self.min_age is None else self.min_age
            missed = deciding & self._random & (age >= min_age) & (distance > env.cfg.goal_tolerance)
            if bool(missed.any()):
                self.push(self._issued[missed])
        local = env.random_subgoals(b * n).reshape(b, n, 3)
        if self.size:
            use = torch.rand((b, n), generator=self.generator, device=local.device) < self.replay
            pick = self.buffer.sample(b * n, self.generator)[0].reshape(b, n, 3)
            local = torch.where(use.unsqueeze(-1), pick.to(local), local)
            self.replayed += int((use & deciding).sum())
        keep = torch.rand((b, n, 1), generator=self.generator, device=local.device) < self.hold
        goals_local = torch.where(keep, f.tip_local, local)
        self._issued = torch.where(deciding.unsqueeze(-1), goals_local, self._issued)
        self._random = torch.where(deciding, ~keep[..., 0], self._random)
        self._at = torch.where(deciding, steps, self._at)
        if env.cfg.subgoal_frame == "base":
            return goals_local
        return torch.where(keep, f.tips, maths.to_world(f.bases, local))


def local_ppo_config(seed: int, ppo: dict | None = None, distribution: str = "gaussian") -> dict:
    """The local policy's rsl-rl config: :data:`LOCAL_PPO` over ``TRAIN_CFG``, then ``ppo`` (``{"algorithm": {...}}``
    for PPO's own keys, top-level keys such as ``num_steps_per_env`` beside it), with the actor's action
    ``distribution`` (``"gaussian"`` or ``"beta"``, :data:`~agents.algorithms.ppo.DISTRIBUTIONS`)."""
    over = {**LOCAL_PPO, **(ppo or {})}
    algorithm = {**LOCAL_PPO["algorithm"], **over.pop("algorithm", {})}
    return ppo_config(seed=seed, algorithm=algorithm, distribution=distribution, **over)


def make_runner(num_envs: int, num_segments: int, seed: int, log_dir: str | None, device: str = "cpu",
                coordinator=None, ppo: dict | None = None, distribution: str = "gaussian",
                **env_cfg) -> tuple[SegarmRunner, LocalSegmentsVecEnv]:
    torch.manual_seed(seed)
    env = LocalSegmentsVecEnv(num_envs, num_segments=num_segments, device=device, seed=seed,
                              coordinator=coordinator, **env_cfg)
    cfg = local_ppo_config(seed, ppo, distribution)
    meta = {"kind": "local", "num_segments_trained": num_segments, "num_envs": num_envs, "env_cfg": env_cfg,
            "subgoals": "random" if coordinator is None else getattr(coordinator, "description", "coordinator"),
            "actor_cfg": cfg["actor"], "obs_dim": int(env.get_observations()["policy"].shape[-1]),
            "segment_obs": record.SEGMENT_LAYOUT,
            "ppo": {"algorithm": cfg["algorithm"], "num_steps_per_env": cfg["num_steps_per_env"]}}
    return SegarmRunner(env, cfg, log_dir, device, meta), env


def train(num_envs: int = 256, num_segments: int = 4, iterations: int = 700, seed: int = 0,
          log_dir: str | None = "runs/local", resume: str | None = None, device: str = "cpu", coordinator=None,
          demonstrations: int = 0, progress: bool = True, also: dict | None = None, ppo: dict | None = None,
          critic_warmup: int = 0, freeze_normalizer: bool = False, demo_loss: float = 0.0, demo_decay: float = 0.99,
          distribution: str = "gaussian", **env_cfg) -> dict:
    """Train (or resume) the shared local policy; returns the final checkpoint path, wall time and throughput.

    ``demonstrations``: first clone the IK expert into the actor (fresh, or the ``resume``d one) for this many
    DAgger rounds (:func:`~agents.algorithms.dagger.dagger`), then run ``iterations`` of PPO (0: the cloned policy
    as it is).
    Training uses a tighter tolerance (``TRAIN_TOLERANCE``) than the 0.05 the policy is evaluated at: the reward
    pays for being inside the ball, so the policy settles just inside its edge; training on a smaller ball puts
    that edge well inside the evaluation one. ``also`` (N -> coordinator callable): DAgger on arms of these sizes
    too, under their coordinators, with as many segment rows each as the main env. ``ppo``: rsl-rl config overrides
    (:func:`local_ppo_config`). Fine-tuning a trained actor (phase 2): ``critic_warmup`` iterations of PPO with the
    actor frozen first (a critic fresh for this N, or for these sub-goals, would steer the first updates at random),
    ``freeze_normalizer`` keeps the actor's observation normalisation as it was trained. ``demo_loss`` (a learning
    rate, 0: none): PPO with the IK expert's behaviour-cloning term beside it, decaying by ``demo_decay`` per
    iteration (:class:`~agents.algorithms.dagger.DemonstrationLoss`). ``distribution``: the actor's, ``"gaussian"``
    or ``"beta"`` (bounded to [-1, 1]; a resumed checkpoint must have the same).
    """
    env_cfg.setdefault("goal_tolerance", TRAIN_TOLERANCE)
    env_cfg.setdefault("action_penalty", TRAIN_ACTION_PENALTY)
    if demonstrations:
        env_cfg.setdefault("subgoal_hold", DEMO_HOLD)  # more states on a reached sub-goal: learn to hold still
    runner, env = make_runner(num_envs, num_segments, seed, log_dir, device, coordinator, ppo, distribution, **env_cfg)
    start = time.time()
    result = {}
    if resume:
        before = load_checkpoint(resume)["infos"]  # (a clear error if bad)
        had = distribution_of(before)
        if had != distribution:
            raise ValueError(f"distribution: {resume} holds an actor with rsl-rl's "
                             f"{DISTRIBUTIONS[had]['class_name']}, not the {distribution!r} asked for "
                             f"(--distribution {had})")
        trained_n = before.get("num_segments_trained")
        # the critic sees the arm's global state, sized by N: on another N only the actor carries over
        runner.load(resume, None if trained_n == num_segments else {"actor": True, "iteration": True})
        # what taught the actor before stays on record (a resumed run's own settings win)
        runner.meta = {**{k: before[k] for k in TEACHING if k in before}, **runner.meta, "resumed_from": str(resume)}
    if demonstrations or demo_loss:  # (the teacher of DAgger and of the demonstration term)
        expert = SegmentIKExpert(env.cfg.arm.segment, env.cfg.max_joint_step, device=device, seed=seed)
    if demonstrations:
        writer = summary_writer(log_dir)
        envs = [env, *[LocalSegmentsVecEnv(max(1, num_envs * num_segments // n), num_segments=n, device=device,
                                           seed=seed + 1 + k, coordinator=c, **env_cfg)
                       for k, (n, c) in enumerate((also or {}).items())]]
        result["dagger_losses"] = dagger(runner.alg.actor, envs, expert, demonstrations, DEMO_STEPS,
                                         writer=writer, progress=progress)
        if writer is not None:
            writer.close()
        if hasattr(runner.alg.actor.distribution, "std_param"):  # (Gaussian)
            with torch.no_grad():  # PPO explores around the cloned mean, not with the initial (large) noise
                runner.alg.actor.distribution.std_param.fill_(DEMO_STD)
        result["dagger_wall_time_s"] = time.time() - start
        runner.meta = {**runner.meta, "demonstrations": demonstrations, "ppo_iterations": iterations,
                       "demonstration_arm_steps": demonstrations * DEMO_STEPS * sum(e.num_arms for e in envs),
                       "demonstration_segments": [e.num_segments for e in envs]}
    if demo_loss:
        term = DemonstrationLoss(runner.alg, expert, demo_loss, demo_decay, seed=seed)
        runner.meta = {**runner.meta, "demonstration_loss": {"learning_rate": demo_loss, "decay": demo_decay,
                                                             "from_iteration": runner.iterations_done}}
    if freeze_normalizer:
        runner.alg.actor.update_normalization = lambda obs: None
    if critic_warmup:  # (an optimizer of the critic alone: Adam moves every weight it holds by ~lr per step)
        alg, lr = runner.alg, runner.cfg["algorithm"]["learning_rate"]
        optimizer, alg.optimizer = alg.optimizer, torch.optim.Adam(alg.critic.parameters(), lr=lr)
        runner.learn(critic_warmup)
        alg.optimizer = optimizer
        for group in optimizer.param_groups:  # (an adaptive schedule raised it while the KL stayed 0)
            group["lr"] = alg.learning_rate = lr
    if iterations:
        runner.learn(iterations)
    if demo_loss:
        result["demonstration_updates"] = term.updates  # (PPO iterations with the term still on)
    wall = time.time() - start
    samples = iterations * runner.cfg["num_steps_per_env"] * env.num_envs
    path = None
    if log_dir is not None:
        path = str(Path(log_dir) / f"model_{runner.current_learning_iteration}.pt")
        if not iterations:
            Path(log_dir).mkdir(parents=True, exist_ok=True)
            runner.save(path)
    return {"checkpoint": path, "wall_time_s": wall, "segment_samples": samples,
            "segment_samples_per_s": samples / wall, "iterations": iterations, **result}
