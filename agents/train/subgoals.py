"""Training the learned goal-setter (:mod:`agents.policies.subgoals`) over the frozen shared local policy.

:class:`SubgoalEnv` runs B arms through the coordinator's batched view
(:class:`~segmented_arm_env.decision_env.DecisionVecEnv`) with base-frame sub-goals, as the hierarchical controller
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
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from segmented_arm_env import oracle
from segmented_arm_env.decision_env import DecisionVecEnv
from segmented_arm_env.tasks import task_class

from ..algorithms.dqn import Ring
from ..algorithms.ppo import distribution_of
from ..checkpoints import actor, load_checkpoint, local_part, resolve
from ..curves import summary_writer
from ..experts.avoid import TEACHER, TEACHER_STEP, ClearancePlanner
from ..policies import subgoals as sg
from ..policies.local import local_actions
from . import local as local_recipe

SUCCESS_BONUS = 10.0
COLLISION_PENALTY = 1.0  # per step in contact (the window reward sums it)
NEAR, NEAR_WEIGHT = 0.3, 4.0  # (m) an arm this close to an obstacle: its decision weighs this much more (DAgger)
MARGIN = 0.8  # DQfD's large margin (the DQN head's imitation and demonstration loss)
MARGIN_SLOPE = 2.0  # its growth with the distance between a bin and the expert's (per MAX_STEP)
# the settings the goal-setter trains on: free space, one sphere in the way, four stuck joints (unobserved)
TASKS = {"free": {}, **{name: dict(task_class(name).defaults) for name in ("obstacles", "failures")}}
MIX_NAMES = ("free", "obstacles", "obstacles", "failures")  # one env per entry and arm size (obstacles weigh twice)
MIX = tuple(TASKS[k] for k in MIX_NAMES)


class SubgoalEnv:
    """B arms driven by a frozen local policy, their sub-goals set at each arm's decisions (see the module)."""

    def __init__(self, num_arms: int, num_segments: int, policy, seed: int = 0,
                 teacher_influence: float | None = None, blind_teacher: bool = False, **cfg):
        cfg = {"reward_mode": "progress", "success_bonus": SUCCESS_BONUS, "collision_penalty": COLLISION_PENALTY,
               **cfg, "subgoal_frame": "base"}
        self.view = DecisionVecEnv(num_arms, num_segments, partial(local_actions, policy), seed=seed, **cfg)
        self.cfg = self.view.cfg
        self.b, self.n, self.policy = num_arms, num_segments, policy
        # (the teacher's clearance influence: by default the reference's, 0.125 m per segment; its other settings:
        # avoid.TEACHER)
        self.teacher = ClearancePlanner(self.cfg.arm, max_step=TEACHER_STEP, influence=teacher_influence, **TEACHER)
        self.obstacles = self.cfg.obstacle_slots_exist
        self.blind_teacher = blind_teacher  # (the teacher plans as if there were no obstacles: plain DLS steps)
        self.episodes, self.successes, self.collisions = 0, 0, 0

    @property
    def deciding(self) -> torch.Tensor:
        return self.view.deciding

    def features(self, ids: torch.Tensor | None = None) -> torch.Tensor:
        return sg.field_features(self.view.fields(), ids)

    def teach(self, ids: torch.Tensor) -> torch.Tensor:
        """(k, N, 3) the teacher's displacements for arms ``ids``: its planned tips in their base frames - the tips,
        clipped to the goal-setter's box."""
        f = self.view.fields()
        q, goal = f.q[ids].reshape(len(ids), -1).double().numpy(), f.goal[ids].double().numpy()
        spheres, sees = None, self.obstacles and not self.blind_teacher
        if sees:
            s, p = f.obstacles[ids].double().numpy(), f.present[ids].numpy() > 0.5
        out = np.empty((len(ids), self.n, 3))
        for k in range(len(ids)):
            if sees:
                spheres = s[k][p[k]]
            plan = self.teacher.plan_angles(q[k], goal[k], spheres=spheres)
            out[k] = oracle.targets(self.teacher.kin, plan)[1]
        disp = torch.as_tensor(out, dtype=f.tip_local.dtype) - f.tip_local[ids]
        return disp.clamp(-sg.MAX_STEP, sg.MAX_STEP)

    def step(self, disp: torch.Tensor, final: bool = False):
        """One env step; ``disp`` (B, N, 3): the displacements of the arms deciding now (the others' are ignored).
        Returns the step's outcome and the (B,) done flags (the done arms are reset); with ``final``, the features
        of every arm before the resets are left in :attr:`final` (where a finished episode's last window ended)."""
        self.view.final = sg.field_features if final else None
        _, _, done, extras = self.view.step(self.view.fields().tip_local + disp)
        out = extras["outcome"]
        if final:
            self.final = extras["final_observation"]
        if bool(done.any()):
            self.episodes += int(done.sum())
            self.successes += int(out.success[done].sum())
            if extras["collided"] is not None:
                self.collisions += int(extras["collided"][done].sum())
        return out, done

    def rates(self) -> dict:
        """Success and collision rates of the episodes finished since the last call."""
        n = max(self.episodes, 1)
        out = {"episodes": self.episodes, "success": self.successes / n, "collision": self.collisions / n}
        self.episodes = self.successes = self.collisions = 0
        return out


def _envs(policy, sizes: tuple[int, ...], num_arms: int, seed: int, mix: tuple[dict, ...],
          teacher_influence: float | None = None, blind_teacher: bool = False) -> list[SubgoalEnv]:
    return [SubgoalEnv(num_arms, n, policy, seed + 97 * i + 13 * j, teacher_influence, blind_teacher, **cfg)
            for i, n in enumerate(sizes) for j, cfg in enumerate(mix)]


def _distance(envs: list[SubgoalEnv]) -> float:
    """The mean end-effector distance to the goal over every arm of ``envs`` now."""
    fields = [e.view.fields() for e in envs]
    return float(np.mean([float((f.goal - f.tips[:, -1]).norm(dim=-1).mean()) for f in fields]))


def _log(writer, prefix: str, row: dict, step: int) -> None:
    if writer is not None:
        for k, v in row.items():
            writer.add_scalar(f"{prefix}/{k}", v, step)


def _rates(envs: list[SubgoalEnv], mixes: int) -> dict:
    """``success_{N}_{k}``: the success rate of the episodes each env (N segments, k-th task of the mix) finished
    since the last call."""
    return {f"success_{e.n}_{j % mixes}": e.rates()["success"] for j, e in enumerate(envs)}


@dataclass
class ImitationConfig:
    rounds: int = 30
    steps: int = 60  # env steps per env and round
    num_arms: int = 64
    sizes: tuple[int, ...] = (4, 8)
    updates: int = 200  # gradient steps per round
    batch: int = 256
    learning_rate: float = 1e-3
    final_learning_rate: float | None = None  # cosine decay of the learning rate to this over the rounds (None: fixed)
    buffer: int = 60_000  # decision states kept per env
    teacher_rounds: int = 10  # the teacher's share of the arms decays from 1 to 0 over these rounds (0: none)
    near_weight: float = NEAR_WEIGHT  # the loss weight of decision states near an obstacle
    clearance_weight: float = 0.0  # a loss on sub-goals nearer an obstacle than the teacher's (0: none; DQN: a margin)
    clearance_within: float = float("inf")  # (m) that loss counts where the teacher's sub-goal is this near a surface
    hidden: int = 128
    teacher_influence: float | None = None  # (m) the teacher's clearance influence (None: 0.125 m per segment)
    blind_teacher: bool = False  # the teacher ignores the obstacles (plain DLS steps; the student still sees them)


def _act(net: nn.Module, env: SubgoalEnv, ids: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    disp = torch.zeros(env.b, env.n, 3)
    if len(ids):
        with torch.no_grad():
            disp[ids] = sg.displacement(net, x)
    return disp


@torch.no_grad()
def _soft_update(src: nn.Module, dst: nn.Module, tau: float) -> None:
    for p, tp in zip(src.parameters(), dst.parameters(), strict=True):
        tp.lerp_(p, tau)


def _bins(disp: torch.Tensor) -> torch.Tensor:
    """The nearest bin of every displacement (indices, as floats for the replay)."""
    return (disp[..., None] - sg.BIN_VALUES).abs().argmin(-1).float()


def _margin_loss(q: torch.Tensor, expert: torch.Tensor, margin: float, weights: torch.Tensor | None = None,
                 slope: float = MARGIN_SLOPE, extra: torch.Tensor | None = None) -> torch.Tensor:
    """DQfD's large-margin loss: ``max_a [Q(a) + l(a_E, a)] - Q(a_E)`` per branch, averaged (each arm's sample
    weighted by ``weights`` (B,) when given), with the margin ``l(a_E, a) = margin (a != a_E) + slope |v_a - v_E| /
    MAX_STEP`` growing with how far bin ``a``'s displacement is from the expert's: the bins are ordered, and a
    flat margin (``slope=0``) taught the teacher's bins about half as precisely (RESULTS, session 12). ``extra``
    (like ``q``): more margin for some wrong bins (:func:`_closer_bins`)."""
    expert = expert.long()[..., None]
    gap = (sg.BIN_VALUES - sg.BIN_VALUES[expert]).abs() / sg.MAX_STEP
    bonus = margin * (gap > 0).float() + slope * gap
    if extra is not None:
        bonus = bonus + extra * (gap > 0)
    per = ((q + bonus).amax(-1) - q.gather(-1, expert)[..., 0]).mean((1, 2))
    return per.mean() if weights is None else (weights * per).mean()


def _weights(x: torch.Tensor, weight: float = NEAR_WEIGHT) -> torch.Tensor:
    """(B,) loss weights of decision states (B, N, FEATURES): ``weight`` where the arm passes within NEAR of an
    obstacle (the first segment's first slot holds the obstacle nearest the whole chain), else 1."""
    slot = x[:, 0, sg.SLOTS_AT : sg.SLOTS_AT + sg.SLOT]
    near = (slot[:, -1] > 0.5) & (slot[:, sg.SLOT_CHAIN_GAP] < NEAR)
    return 1.0 + (weight - 1.0) * near.float()


def _cosine(start: float, end: float, r: int, rounds: int) -> float:
    """Round ``r``'s learning rate of a cosine decay from ``start`` (first round) to ``end`` (last round)."""
    return float(end + 0.5 * (start - end) * (1.0 + np.cos(np.pi * r / max(rounds - 1, 1))))


def _gap(x: torch.Tensor):
    """The sphere slots of decision states ``x`` (B, N, FEATURES): ``gap(d)``, the distance of the sub-goals ``tip + d``
    (B, N, ..., 3) to each observed sphere's surface (B, N, ..., S) (the slots hold each centre from the segment's
    tip), and the slots' presence (B, N, S)."""
    slots = x[..., sg.SLOTS_AT:].reshape(*x.shape[:2], sg.OBSTACLE_SLOTS, sg.SLOT)
    centre, radius, present = slots[..., :3], slots[..., 6], slots[..., -1]

    def gap(d: torch.Tensor) -> torch.Tensor:
        lead = (1,) * (d.dim() - 3)  # (d's axes between (B, N) and its last)
        c = centre.reshape(*centre.shape[:2], *lead, *centre.shape[2:])
        return (d[..., None, :] - c).norm(dim=-1) - radius.reshape(*radius.shape[:2], *lead, radius.shape[-1])

    return gap, present


def _closer(x: torch.Tensor, disp: torch.Tensor, label: torch.Tensor, within: float = float("inf")) -> torch.Tensor:
    """(B,) how much nearer to the obstacles the sub-goals ``tip + disp`` are than the teacher's ``tip + label``
    (B, N, 3): the sum over segments of the mean over present slots of ``relu(gap(label) - gap(disp)) / MAX_STEP``
    squared, where ``gap`` is a sub-goal's distance to a sphere's surface and ``gap(label)`` counts as at most
    ``within``: farther out, nearer than the teacher is no fault. Summed, not averaged, over the segments: one
    segment's sub-goal in the sphere is a collision."""
    gap, present = _gap(x)
    worse = (gap(label).clamp(max=within) - gap(disp)).clamp(min=0.0) / sg.MAX_STEP
    return ((present * worse**2).sum(2) / present.sum(2).clamp(min=1.0)).sum(1)


def _closer_bins(x: torch.Tensor, label: torch.Tensor, within: float = float("inf")) -> torch.Tensor:
    """(B, N, 3, len(BINS)) the DQN's clearance margin: how much nearer to the obstacles each branch's bin would put
    its segment's sub-goal than the teacher's (the bin on its axis, the teacher's displacement on the other two), as
    :func:`_closer` measures it but unsquared (in MAX_STEP units, like the graded margin)."""
    gap, present = _gap(x)
    axis = torch.eye(3)[:, None, :]  # (3, 1, 3): branch k moves axis k
    cand = label[:, :, None, None] * (1.0 - axis) + axis * sg.BIN_VALUES[:, None]  # (B, N, 3, K, 3)
    worse = (gap(label).clamp(max=within)[:, :, None, None] - gap(cand)).clamp(min=0.0) / sg.MAX_STEP
    p = present[:, :, None, None]
    return (p * worse).sum(-1) / p.sum(-1).clamp(min=1.0)


def imitate(local: str = "default", seed: int = 0, config: ImitationConfig | None = None,
            log_dir: str | None = "runs/subgoals", progress: bool = True, head: str = "continuous",
            mix: tuple[dict, ...] = MIX, save_every: int | None = None, start: str | Path | None = None) -> dict:
    """DAgger of the teacher into a goal-setter (``head``: continuous, regression on the teacher's displacements;
    dqn, DQfD's large-margin loss on their nearest bins); ``local``: the frozen local policy (``"default"``: the
    shipped hierarchy's). ``save_every``: also write ``subgoals_at_{arm-steps}.pt`` every this many rounds;
    ``start``: go on from this goal-setter checkpoint (its head; a continuous one with ``head="dqn"``: a branching
    network warm-started from it, :func:`~agents.policies.subgoals.branch_from`). Decision states near an
    obstacle weigh ``NEAR_WEIGHT`` times more in the loss (a small imitation error there is a collision).
    Returns the checkpoint path and per-round success rates; TensorBoard's x axis is arm-steps."""
    cfg = config or ImitationConfig()
    if not cfg.clearance_weight >= 0.0 or not cfg.clearance_within > 0.0:
        raise ValueError(f"clearance_weight, clearance_within: expected >= 0 and > 0, got {cfg.clearance_weight!r}, "
                         f"{cfg.clearance_within!r}")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = actor(local_part(local))[0]
    if start is not None:
        net = sg.load_net(torch.load(start, map_location="cpu", weights_only=False), start).train()
        if head == "dqn" and not isinstance(net, sg.BranchQNet):
            net = sg.branch_from(net).train()
        head = "dqn" if isinstance(net, sg.BranchQNet) else "continuous"
    else:
        net = sg.build(head, cfg.hidden)
    optim = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    envs = _envs(policy, cfg.sizes, cfg.num_arms, seed, mix, cfg.teacher_influence, cfg.blind_teacher)
    buffers = [Ring(cfg.buffer, x=(e.n, sg.FEATURES), y=(e.n, 3)) for e in envs]
    writer = summary_writer(log_dir)
    history, began = [], time.time()
    rounds = tqdm(range(cfg.rounds), desc="goal-setter DAgger", disable=not progress)
    for r in rounds:
        share = max(0.0, 1.0 - r / cfg.teacher_rounds) if cfg.teacher_rounds else 0.0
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
        if cfg.final_learning_rate is not None:
            for group in optim.param_groups:
                group["lr"] = _cosine(cfg.learning_rate, cfg.final_learning_rate, r, cfg.rounds)
        losses = []
        for _ in range(cfg.updates):
            loss = 0.0
            for buf in buffers:
                x, y = buf.sample(cfg.batch, gen)
                w = _weights(x, cfg.near_weight)
                if head == "continuous":
                    out = net(x)
                    per = ((out - y / sg.MAX_STEP) ** 2).mean((1, 2))
                    if cfg.clearance_weight:
                        per = per + cfg.clearance_weight * _closer(x, sg.MAX_STEP * out, y, cfg.clearance_within)
                    loss = loss + (w * per).mean()
                else:
                    extra = cfg.clearance_weight * _closer_bins(x, y, cfg.clearance_within) if cfg.clearance_weight \
                        else None
                    loss = loss + _margin_loss(net(x), _bins(y), MARGIN, w, extra=extra)
            optim.zero_grad()
            loss.backward()
            optim.step()
            losses.append(float(loss.detach()) / len(buffers))
        arm_steps = (r + 1) * cfg.steps * sum(e.b for e in envs)
        row = {"round": r, "arm_steps": arm_steps, "teacher_share": share, "loss": float(np.mean(losses)),
               "learning_rate": optim.param_groups[0]["lr"],
               "distance_to_goal": _distance(envs), **_rates(envs, len(mix))}
        history.append(row)
        _log(writer, "subgoals", row, arm_steps)
        rounds.set_postfix(loss=f"{row['loss']:.4f}", **{k[8:]: f"{v:.2f}" for k, v in row.items()
                                                       if k.startswith("success")})

        def info(done: int = arm_steps) -> dict:
            teacher = "blind IK teacher" if cfg.blind_teacher else "clearance IK teacher"
            return {"trained_by": f"imitation (DAgger of the {teacher})", "local_source": str(local),
                    "start": None if start is None else str(start),
                    "sizes": list(cfg.sizes), "mix": [dict(m) for m in mix], "config": asdict(cfg), "seed": seed,
                    "history": history, "wall_time_s": time.time() - began, "arm_steps": done}

        if log_dir is not None and save_every and ((r + 1) % save_every == 0 or r + 1 == cfg.rounds):
            sg.save(Path(log_dir) / f"subgoals_at_{arm_steps}.pt", net, head, local_part(local), info())
    path = None
    if log_dir is not None:
        path = sg.save(Path(log_dir) / f"subgoals_imitation_{head}.pt", net, head, local_part(local), info())
    if writer is not None:
        writer.close()
    return {"checkpoint": str(path) if path else None, "history": history, "wall_time_s": time.time() - began,
            "net": net}


@torch.no_grad()
def evaluate(net: nn.Module, num_segments: int, num_arms: int = 128, seed: int = 12345, local: str = "default",
             policy=None, **cfg) -> dict:
    """Batched check of a goal-setter: every arm plays one episode; success and collision rates."""
    policy = policy if policy is not None else actor(local_part(local))[0]
    env = SubgoalEnv(num_arms, num_segments, policy, seed, **cfg)
    finished = torch.zeros(num_arms, dtype=torch.bool)
    success = torch.zeros(num_arms, dtype=torch.bool)
    collided = torch.zeros(num_arms, dtype=torch.bool)
    error, length = torch.zeros(num_arms), torch.zeros(num_arms)
    t = 0
    while not bool(finished.all()):
        ids = torch.nonzero(env.deciding)[:, 0]
        before = env.view.fields().collided  # (None while nothing is checked)
        hit = before.clone() if before is not None else collided
        out, done = env.step(_act(net, env, ids, env.features(ids) if len(ids) else None))
        t += 1
        new = done & ~finished
        success |= new & out.success
        error = torch.where(new, out.distance.float(), error)
        length = torch.where(new, float(t), length)
        if env.view.fields().collided is not None:
            collided |= new & (hit | out.collision)
        finished |= done
    return {"num_segments": num_segments, "episodes": num_arms, "success_rate": float(success.float().mean()),
            "mean_final_error": float(error.mean()), "mean_steps": float(length.mean()),
            "collision_rate": float(collided.float().mean())}


def continuous_start(start: str | Path, algo: str) -> tuple[dict, nn.Module]:
    """The checkpoint data of goal-setter ``start`` and its network in train mode; a ``ValueError`` unless its head is
    the continuous one (what ``algo`` trains)."""
    data = torch.load(start, map_location="cpu", weights_only=False)
    if data.get("head") != "continuous":
        raise ValueError(f"start: {start} holds a {data.get('head')!r} goal-setter; {algo} trains the continuous head")
    return data, sg.load_net(data, start).train()


def teacher_copy(net: nn.Module) -> nn.Module:
    return copy.deepcopy(net).requires_grad_(False)


class Critic(nn.Module):
    """Q(s, a) of a whole arm from its segments: each segment's features and displacement encoded by one shared
    network, pooled (mean and max) over the arm, then a value head: one critic for every N. With ``action_dim=0``,
    V(s) (PPO's critic: ``forward(x)``)."""

    def __init__(self, hidden: int = 128, action_dim: int = 3):
        super().__init__()
        self.encode = nn.Sequential(nn.Linear(sg.FEATURES + action_dim, hidden), nn.ELU(), nn.Linear(hidden, hidden),
                                    nn.ELU())
        self.out = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ELU(), nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor, a: torch.Tensor | None = None) -> torch.Tensor:
        h = self.encode(x if a is None else torch.cat([x, a], dim=-1))
        return self.out(torch.cat([h.mean(1), h.amax(1)], dim=-1))[:, 0]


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


class Windows:
    """An env's open transitions: one per arm, opened at its decision (named fields of given shapes), closed with
    its window."""

    def __init__(self, num_arms: int, **shapes: tuple[int, ...]):
        self.fields = {k: torch.zeros(num_arms, *shape) for k, shape in shapes.items()}
        self.open = torch.zeros(num_arms, dtype=torch.bool)

    def start(self, ids: torch.Tensor, **values: torch.Tensor) -> None:
        for k, v in values.items():
            self.fields[k][ids] = v
        self.open[ids] = True

    def close(self, closing: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The arms whose open window ``closing`` (B,) closes, and their fields (copies); those windows are closed."""
        ids = torch.nonzero(closing & self.open)[:, 0]
        self.open[ids] = False
        return ids, {k: v[ids].clone() for k, v in self.fields.items()}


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
    data = torch.load(start, map_location="cpu", weights_only=False)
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
    path = None
    if log_dir is not None:
        path = sg.save(Path(log_dir) / f"subgoals_{head}.pt", net.eval(), head, local_part(local), info())
    if writer is not None:
        writer.close()
    return {"checkpoint": str(path) if path else None, "history": history, "wall_time_s": time.time() - start_time,
            "net": net.eval()}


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
        net = sg.load_net(torch.load(ckpt, map_location="cpu", weights_only=False), ckpt)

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
