"""Phase 2a: the global goal-setter as a DQN (as in the paper) over the frozen shared local policy.

Every ``subgoal_period`` steps (or once all sub-goals are reached) the coordinator of each arm picks one of a
small discrete set of sub-goal plans; the local policy drives every segment toward its tip target in between.
Action ``k`` moves the whole chain a joint-space step of ``STEPS[k]`` rad toward the Pinocchio DLS-IK solution
for the goal (``inf``: the full solution), and hands every segment the tip of that configuration: the DQN learns
how far to commit at each decision. (There is no "hold" action: with a local policy that stands still on its
sub-goal it is a no-op whose next state is its own, and the DQN got stuck on it.) Input: the sparsified global state
(N x 3 tips + goal, scaled by the arm's reach), as in the paper. Double DQN, target network, replay,
linear or exponential epsilon decay; trained on the batched engine, one transition per arm and decision.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from segmented_arm_env.config import make_config
from segmented_arm_env.vec_env import TorchArm

from .checkpoints import load_checkpoint, policy_from_checkpoint, resolve
from .dqn import DQNConfig, Replay, epsilon, q_network, update
from .hierarchy import local_actions
from .planning import IKPlanner

STEPS = (0.1, 0.2, 0.4, 0.8, math.inf)  # the discrete action set: rad toward the IK solution
SUCCESS_BONUS = 20.0
# sub-goals go to each segment in its own base frame of the plan (measured far better than world-frame points on
# long arms, benchmarks/RESULTS.md); the controllers carry them so in an env of either frame
SUBGOAL_FRAME = "base"


def features(tips: torch.Tensor, goal: torch.Tensor, reach: float) -> torch.Tensor:
    """(B, 3N + 3) DQN input: every tip, then the goal, world frame, divided by the arm's reach."""
    return torch.cat([tips.reshape(tips.shape[0], -1), goal], dim=-1).float() / reach


def agnostic_features(tips: torch.Tensor, goal: torch.Tensor, reach: float) -> torch.Tensor:
    """(B, 10) input of the N-agnostic coordinator: goal - end effector, end effector, goal, their distance."""
    ee = tips[:, -1]
    gap = goal - ee
    return torch.cat([gap, ee, goal, gap.norm(dim=-1, keepdim=True)], dim=-1).float() / reach


def obs_size(num_segments: int, agnostic: bool) -> int:
    return 10 if agnostic else 3 * num_segments + 3


class PlanActions:
    """Discrete coordinator action (B,) -> world-frame sub-goals for the deciding arms of an engine."""

    def __init__(self, arm):
        self.ik, self.steps = IKPlanner(arm), torch.tensor(STEPS, dtype=torch.float64)

    def __call__(self, engine, actions: torch.Tensor) -> torch.Tensor:
        return self.ik(engine, self.steps[actions.cpu()])


def train(num_segments: int = 4, local_checkpoint: str = "default", seed: int = 0, config: DQNConfig | None = None,
          log_dir: str | None = "runs/coordinator", resume: str | None = None, progress: bool = True,
          save_every: int | None = None, agnostic: bool = False, **env_cfg) -> dict:
    """Train the DQN coordinator with the local policy frozen; returns the checkpoint path and statistics.

    ``resume`` restores the Q-network, the optimiser and the step count (so epsilon goes on decaying), not the
    replay buffer. ``save_every``: also write a checkpoint every this many env steps (learning curves).
    ``agnostic``: the input does not depend on N (:func:`agnostic_features`), so the checkpoint coordinates an
    arm of any N.
    """
    cfg = config or DQNConfig()
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = policy_from_checkpoint(local_checkpoint)[0]
    # window reward = distance gained, and a bonus on success worth about a whole episode's progress: the
    # coordinator must prefer plans that end at the goal over plans that only get close fast
    env_cfg = {"reward_mode": "progress", "success_bonus": SUCCESS_BONUS, "subgoal_frame": SUBGOAL_FRAME, **env_cfg}
    ecfg = make_config(num_segments=num_segments, subgoal_source="coordinator", coordinator_action="continuous",
                       **env_cfg)
    engine = TorchArm(ecfg, cfg.num_arms, seed=seed).engine
    reach, plans = float(ecfg.arm.reach), PlanActions(ecfg.arm)
    obs_dim, feats = obs_size(num_segments, agnostic), agnostic_features if agnostic else features
    qnet = q_network(obs_dim, cfg.hidden, len(STEPS))
    optim = torch.optim.Adam(qnet.parameters(), lr=cfg.learning_rate)
    start_step = 0
    if resume:
        data = load_checkpoint(resume, "coordinator")
        qnet.load_state_dict(data["q_state_dict"])
        optim.load_state_dict(data["optimizer"])
        start_step = int(data["env_steps"])
    target = copy.deepcopy(qnet)
    replay = Replay(cfg.buffer_size, obs_dim)
    writer = None
    if log_dir is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir)
    b = cfg.num_arms
    state = feats(engine.tips, engine.goal, reach)
    action = torch.zeros(b, dtype=torch.long)
    pending = torch.zeros(b, dtype=torch.bool)
    successes, episodes, losses, t0 = [], 0, [], time.time()
    end = start_step + cfg.env_steps
    for step in tqdm(range(start_step, end), disable=not progress, desc="coordinator DQN"):
        if bool(engine.decision.any()):  # choose for the deciding arms (eps-greedy), keep the others
            eps = epsilon(cfg, step)
            with torch.no_grad():
                greedy = qnet(state).argmax(-1)
            explore = torch.rand(b, generator=gen) < eps
            choice = torch.where(explore, torch.randint(len(STEPS), (b,), generator=gen), greedy)
            action = torch.where(engine.decision, choice, action)
            pending |= engine.decision
            coord = plans(engine, action)
        else:
            coord = None
        with torch.no_grad():  # (not inference_mode: the engine's state is written in place after resets)
            out = engine.step(local_actions(policy, engine), coord)
        done = out.terminated | out.truncated
        closing = pending & (engine.decision | done)
        next_state = feats(engine.tips, engine.goal, reach)
        if bool(closing.any()):
            ids = torch.nonzero(closing)[:, 0]
            replay.add(state[ids], action[ids], out.coordinator_reward[ids].float(), next_state[ids],
                       out.terminated[ids].float())
            pending &= ~closing
        if bool(done.any()):
            ids = torch.nonzero(done)[:, 0]
            successes += out.success[ids].tolist()
            episodes += len(ids)
            engine.reset(ids)
            next_state = feats(engine.tips, engine.goal, reach)
        state = next_state
        if len(replay) >= cfg.learning_starts:
            losses.append(update(qnet, target, optim, replay.sample(cfg.batch_size, gen), cfg))
        if (step + 1) % cfg.target_update == 0:
            target.load_state_dict(qnet.state_dict())
        if log_dir is not None and save_every and (step + 1) % save_every == 0 and step + 1 < end:
            save(Path(log_dir) / f"coordinator_{step + 1}.pt", qnet, optim, step + 1, cfg, num_segments,
                 local_checkpoint, env_cfg, agnostic)
        if writer is not None and (step + 1) % 50 == 0:
            recent = successes[-200:]
            writer.add_scalar("coordinator/epsilon", epsilon(cfg, step), step + 1)
            if recent:
                writer.add_scalar("coordinator/episode_success", float(np.mean(recent)), step + 1)
            if losses:
                writer.add_scalar("coordinator/loss", float(np.mean(losses[-50:])), step + 1)
            writer.add_scalar("coordinator/distance_to_goal", float(out.distance.mean()), step + 1)
    wall = time.time() - t0
    result = {"env_steps": end, "arm_steps": cfg.env_steps * b, "episodes": episodes, "wall_time_s": wall,
              "train_success_last_200": float(np.mean(successes[-200:])) if successes else 0.0,
              "final_loss": float(np.mean(losses[-50:])) if losses else float("nan"), "checkpoint": None}
    if log_dir is not None:
        writer.close()
        path = Path(log_dir) / f"coordinator_{end}.pt"
        save(path, qnet, optim, end, cfg, num_segments, local_checkpoint, env_cfg, agnostic)
        result["checkpoint"] = str(path)
    return result


def save(path: str | Path, qnet, optim, env_steps: int, cfg: DQNConfig, num_segments: int,
         local_checkpoint: str, env_cfg: dict, agnostic: bool = False) -> None:
    """A self-contained hierarchical checkpoint: the Q-network and the local policy it was trained over."""
    local = load_checkpoint(local_checkpoint)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"kind": "coordinator", "q_state_dict": qnet.state_dict(), "optimizer": optim.state_dict(),
                "env_steps": env_steps, "dqn_config": asdict(cfg), "num_segments": num_segments,
                "steps_table": list(STEPS), "env_cfg": env_cfg, "local_source": str(local_checkpoint),
                "agnostic": agnostic,
                "local": {"actor_state_dict": local["actor_state_dict"], "infos": local["infos"]}}, path)


def dqn_config(data: dict) -> DQNConfig:
    """The DQNConfig stored in a checkpoint."""
    return DQNConfig(**{**data["dqn_config"], "hidden": tuple(data["dqn_config"]["hidden"])})


class DQNCoordinator:
    """Greedy DQN coordinator from a checkpoint: ``act(tips (B, N, 3), goal (B, 3)) -> action index (B,)``.

    An N-agnostic checkpoint (trained with ``agnostic=True``) coordinates any N; the others only theirs.
    """

    def __init__(self, checkpoint: str | Path, num_segments: int = 4):
        data = load_checkpoint(checkpoint, "coordinator", num_segments)
        if [float(x) for x in data.get("steps_table", ())] != list(STEPS):
            raise ValueError(f"checkpoint {resolve(checkpoint, 'coordinator', num_segments)}: trained for the plan "
                             f"steps {data.get('steps_table')}, this version plans {list(STEPS)}; retrain it")
        self.agnostic = bool(data.get("agnostic", False))
        self.num_segments = num_segments if self.agnostic else int(data["num_segments"])
        self.features = agnostic_features if self.agnostic else features
        self.qnet = q_network(obs_size(self.num_segments, self.agnostic), dqn_config(data).hidden, len(STEPS))
        try:
            self.qnet.load_state_dict(data["q_state_dict"])
        except RuntimeError as exc:
            raise ValueError(f"checkpoint {checkpoint}: Q-network weights do not match ({exc})") from exc
        self.qnet.eval()
        self.data = data

    @torch.no_grad()
    def act(self, tips: torch.Tensor, goal: torch.Tensor, reach: float) -> torch.Tensor:
        if not self.agnostic and tips.shape[1] != self.num_segments:
            raise ValueError(f"num_segments: this coordinator was trained for {self.num_segments} segments, "
                             f"got an arm of {tips.shape[1]}")
        return self.qnet(self.features(tips, goal, reach)).argmax(-1)


def evaluate_batched(checkpoint: str | Path, num_arms: int = 256, seed: int = 0, num_segments: int = 4,
                     **env_cfg) -> dict:
    """Greedy reach success of a coordinator checkpoint over its own local policy, on the batched engine."""
    from .hierarchy import reach_rollout

    coord = DQNCoordinator(checkpoint, num_segments)
    n = coord.num_segments
    policy = policy_from_checkpoint(checkpoint, kind="hierarchical", num_segments=n)[0]
    arm = make_config(num_segments=n).arm
    plans, reach = PlanActions(arm), float(arm.reach)
    env_cfg.setdefault("subgoal_frame", coord.data["env_cfg"].get("subgoal_frame", "world"))  # as trained
    result = reach_rollout(lambda e: plans(e, coord.act(e.tips, e.goal, reach)), policy, n, num_arms, seed,
                           **env_cfg)
    return {**result, "coordinator": "dqn"}


class HierarchicalController:
    """DQN coordinator + shared local policy for every agent of a ``parallel_env`` (``agents.load(kind=...)``).

    Reads everything from the observations: the coordinator's (tips, goal, acting flag) and each segment's joint
    angles (its first 6 entries), which the IK distributor needs. A new plan is made whenever the env says the
    coordinator acts; in between the last plan is repeated (the env ignores it anyway).

    A coordinator trained with ``subgoal_frame="base"`` hands each segment its target in that segment's own base
    frame, where the local policy was trained to reach it. In an env of the default ``subgoal_frame="world"``
    the controller carries those targets to its local policy itself (a :class:`~agents.hierarchy.Relay`: it plays
    both levels, and re-plans by the base-frame rule, every ``subgoal_period`` steps or once all are within
    ``goal_tolerance``: give it the env's values if they are not the defaults), sending the env the plan's
    world-frame tips as ``coordinator_0``'s action; pass ``subgoal_frame="base"`` for an env built so, and the
    plan goes through the env.
    """

    def __init__(self, checkpoint: str | Path, num_segments: int, device: str = "cpu", subgoal_frame: str = "world",
                 subgoal_period: int = 10, goal_tolerance: float = 0.05):
        from segmented_arm_env.multiagent import segment_agent

        from .hierarchy import Relay
        from .local import LocalController

        if subgoal_frame not in ("world", "base"):
            raise ValueError(f"subgoal_frame: expected 'world' or 'base', got {subgoal_frame!r}")
        self.coordinator = DQNCoordinator(checkpoint, num_segments)
        if self.coordinator.num_segments != num_segments:
            raise ValueError(f"num_segments: checkpoint {checkpoint} coordinates {self.coordinator.num_segments} "
                             f"segments, got {num_segments}")
        self.local = LocalController(checkpoint, num_segments, device, kind="hierarchical")
        arm = make_config(num_segments=num_segments).arm
        self.ik, self.reach, self.n = IKPlanner(arm), float(arm.reach), num_segments
        self.agents = [segment_agent(i) for i in range(num_segments)]
        self.plan_frame = self.coordinator.data["env_cfg"].get("subgoal_frame", "world")
        self.env_frame = subgoal_frame
        relay = self.plan_frame == "base" and subgoal_frame == "world"
        self.relay = Relay(subgoal_period, goal_tolerance) if relay else None
        self._action: np.ndarray | None = None

    def reset(self) -> None:
        self._action = None
        if self.relay is not None:
            self.relay.reset()

    def act(self, observations: dict) -> dict:
        from segmented_arm_env.multiagent import COORDINATOR

        segments = self.local.check(observations)
        if COORDINATOR not in observations:
            raise ValueError(f"observations: missing {COORDINATOR!r}")
        obs, n = np.asarray(observations[COORDINATOR]), self.n
        if obs.shape != (6 * n + 8,):
            raise ValueError(f"observations[{COORDINATOR!r}]: expected shape ({6 * n + 8},), got {obs.shape}")
        if self.relay is not None:
            segments, due = self.relay.step(segments)
        else:
            due = self._action is None or obs[6 * n + 6] > 0.5
        actions = dict(zip(self.agents, self.local.act_batch(segments), strict=True))
        if due:
            tips = torch.as_tensor(obs[: 3 * n], dtype=torch.float64).reshape(1, n, 3)
            goal = torch.as_tensor(obs[3 * n + 3 : 3 * n + 6], dtype=torch.float64)
            k = int(self.coordinator.act(tips, goal[None], self.reach)[0])
            q = self.ik.plan_angles(segments[:, :6].reshape(-1).astype(float), goal.numpy(), STEPS[k])
            world, base = self.ik.targets(q)
            through_env = self.plan_frame == "base" and self.env_frame == "base"
            self._action = (base if through_env else world).astype(np.float32)
            if self.relay is not None:
                self.relay.plan(base)
        actions[COORDINATOR] = self._action
        return actions


def finetune_local(checkpoint: str | Path, iterations: int = 0, num_envs: int = 64, seed: int = 0,
                   log_dir: str = "runs/hierarchical", explore: float = 0.0,
                   num_segments: int | Sequence[int] | None = None, local_checkpoint: str | None = None,
                   demonstrations: int = 6) -> dict:
    """Phase 2b: the local policy trained on under this coordinator's sub-goal plans (coordinator frozen).

    ``demonstrations`` DAgger rounds: the hierarchy drives, the IK expert labels every segment state it visits
    (measured, it helps: 16 segments 82% -> 98%), then ``iterations`` of PPO (measured, it hurts). Starts from the
    local policy the coordinator was trained over (``local_checkpoint``, or the source recorded in
    ``checkpoint``); ``explore`` is the chance that a deciding arm takes a random plan, so the local policy also
    meets the plans the coordinator might try (0.1 measured worse than 0 for DAgger: 94.5% vs 97.7% at 16
    segments). An N-agnostic coordinator is fine-tuned on ``num_segments``: one N, or several (DAgger on all of
    them at once, as many segment rows each; ``num_envs`` arms of the first).
    Returns the new local checkpoint and a hierarchical checkpoint pairing it with the coordinator.
    """
    from . import local

    sizes = [num_segments] if num_segments is None or isinstance(num_segments, int) else list(num_segments)
    data = load_checkpoint(checkpoint, "coordinator", sizes[0] or 4)
    agnostic = bool(data.get("agnostic", False))
    if not agnostic:
        if len(sizes) > 1:
            raise ValueError(f"num_segments: a coordinator trained for N={data['num_segments']} fine-tunes on that N "
                             f"only, got {sizes}; train one with --agnostic for several")
        sizes = [int(data["num_segments"])]
    gen = torch.Generator().manual_seed(seed)
    log = Path(log_dir)
    start = resolve(local_checkpoint or data.get("local_source", "default"))  # full rsl-rl checkpoint

    def coordinator_for(n: int):
        coord = DQNCoordinator(checkpoint, n)
        arm = make_config(num_segments=n).arm
        plans, reach = PlanActions(arm), float(arm.reach)

        def coordinator(engine) -> torch.Tensor:
            a = coord.act(engine.tips, engine.goal, reach)
            rand = torch.randint(len(STEPS), a.shape, generator=gen)
            return plans(engine, torch.where(torch.rand(a.shape, generator=gen) < explore, rand, a))

        return coord, coordinator

    n = sizes[0]
    coord, coordinator = coordinator_for(n)
    result = local.train(num_envs=num_envs, num_segments=n, iterations=iterations, seed=seed,
                         log_dir=str(log / "local"), resume=str(start), coordinator=coordinator,
                         demonstrations=demonstrations, terminate_on_success=True,
                         subgoal_frame=data["env_cfg"].get("subgoal_frame", "world"),
                         also={m: coordinator_for(m)[1] for m in sizes[1:]})
    path = log / f"hierarchical_n{n}.pt"
    qnet = coord.qnet
    optim = torch.optim.Adam(qnet.parameters())
    optim.load_state_dict(data["optimizer"])
    save(path, qnet, optim, int(data["env_steps"]), dqn_config(data), int(data["num_segments"]),
         result["checkpoint"], data["env_cfg"], agnostic)
    return {**result, "hierarchical_checkpoint": str(path)}
