"""Training the learned goal-setter (:mod:`agents.policies.goal_setter`) over the frozen shared local policy.

:class:`GoalSetterEnv` runs B arms through the coordinator's batched view
(:class:`~segmented_arm_env.decision_env.DecisionVecEnv`) with base-frame sub-goals, as the hierarchical controller
hands them out: at every step, the arms whose window closed (``subgoal_period`` steps, or every sub-goal reached)
get new sub-goals, their tips moved by the goal-setter's displacements. One transition per arm and decision
window (a semi-MDP): the features at the decision, the displacements, the window's reward (progress toward the goal,
a bonus on success, a penalty on collision), the features at the next decision.

- :func:`imitate`: DAgger of the obstacle-aware IK teacher (:class:`~agents.experts.avoid.ClearancePlanner`, a
  bounded step of whole-chain DLS IK with a clearance term); the teacher labels every decision state the student
  visits, and acts in a share of the arms that decays to zero.
- :func:`evaluate`: the batched check of a goal-setter (one episode per arm).

The RL recipes build on these envs: :mod:`.goal_setter_rl` (TD3 + BC, double DQN + DQfD, phase 2),
:mod:`.goal_setter_ppo` (PPO) and :mod:`.goal_setter_apg` (analytic policy gradients). :class:`Critic` and
:class:`Windows` are shared by the first two.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from segmented_arm_env.engine import oracle
from segmented_arm_env.tasks import task_class
from segmented_arm_env.views.decision_env import DecisionVecEnv

from ..algorithms.dqn import Ring
from ..checkpoints import actor, local_part, read, resolve
from ..curves import summary_writer
from ..experts.avoid import TEACHER, TEACHER_STEP, ClearancePlanner
from ..policies import goal_setter as sg
from ..policies.local import local_actions

SUCCESS_BONUS = 10.0
COLLISION_PENALTY = 1.0  # per step in contact (the window reward sums it)
NEAR, NEAR_WEIGHT = 0.3, 4.0  # (m) an arm this close to an obstacle: its decision weighs this much more (DAgger)
MARGIN = 0.8  # DQfD's large margin (the DQN head's imitation and demonstration loss)
MARGIN_SLOPE = 2.0  # its growth with the distance between a bin and the expert's (per MAX_STEP)
# the settings the goal-setter trains on: free space, one sphere in the way (obstacles2 / obstacles3: two / three
# spheres), four stuck joints (unobserved)
TASKS = {"free": {}, **{name: dict(task_class(name).defaults) for name in ("obstacles", "failures")}}
TASKS |= {f"obstacles{k}": {**TASKS["obstacles"], "num_obstacles": k} for k in (2, 3)}
MIX_NAMES = ("free", "obstacles", "obstacles", "failures")  # one env per entry and arm size (obstacles weigh twice)
MIX = tuple(TASKS[k] for k in MIX_NAMES)


class GoalSetterEnv:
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

    def step(self, disp: torch.Tensor, final=False):
        """One env step; ``disp`` (B, N, 3): the displacements of the arms deciding now (the others' are ignored).
        Returns the step's outcome and the (B,) done flags (the done arms are reset); with ``final``, the features
        of every arm before the resets (or what the callable ``final(fields)`` makes of them) are left in
        :attr:`final` (where a finished episode's last window ended)."""
        self.view.final = (final if callable(final) else sg.field_features) if final else None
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
          teacher_influence: float | None = None, blind_teacher: bool = False) -> list[GoalSetterEnv]:
    return [GoalSetterEnv(num_arms, n, policy, seed + 97 * i + 13 * j, teacher_influence, blind_teacher, **cfg)
            for i, n in enumerate(sizes) for j, cfg in enumerate(mix)]


def _distance(envs: list[GoalSetterEnv]) -> float:
    """The mean end-effector distance to the goal over every arm of ``envs`` now."""
    fields = [e.view.fields() for e in envs]
    return float(np.mean([float((f.goal - f.tips[:, -1]).norm(dim=-1).mean()) for f in fields]))


def _log(writer, prefix: str, row: dict, step: int) -> None:
    if writer is not None:
        for k, v in row.items():
            writer.add_scalar(f"{prefix}/{k}", v, step)


def _rates(envs: list[GoalSetterEnv], mixes: int) -> dict:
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


def _act(net: nn.Module, env: GoalSetterEnv, ids: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    disp = torch.zeros(env.b, env.n, 3)
    if len(ids):
        with torch.no_grad():
            disp[ids] = sg.displacement(net, x)
    return disp


def _bins(disp: torch.Tensor) -> torch.Tensor:
    """The nearest bin of every displacement (indices, as floats for the replay)."""
    return (disp[..., None] - sg.BIN_VALUES).abs().argmin(-1).float()


def _margin_loss(q: torch.Tensor, expert: torch.Tensor, margin: float, weights: torch.Tensor | None = None,
                 slope: float = MARGIN_SLOPE, extra: torch.Tensor | None = None) -> torch.Tensor:
    """DQfD's large-margin loss: ``max_a [Q(a) + l(a_E, a)] - Q(a_E)`` per branch, averaged (each arm's sample
    weighted by ``weights`` (B,) when given), with the margin ``l(a_E, a) = margin (a != a_E) + slope |v_a - v_E| /
    MAX_STEP`` growing with how far bin ``a``'s displacement is from the expert's: the bins are ordered, and a
    flat margin (``slope=0``) taught the teacher's bins about half as precisely (docs/history.md). ``extra``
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
    network warm-started from it, :func:`~agents.policies.goal_setter.branch_from`). Decision states near an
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
        net = sg.load_net(read(start), start).train()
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
    return finish(net, head, local, info(), log_dir, f"subgoals_imitation_{head}.pt", writer, began)


def finish(net: nn.Module, head: str, local, info: dict, log_dir: str | None, name: str, writer, began: float) -> dict:
    """A recipe's end: the goal-setter (in eval mode) saved as ``log_dir / name`` with ``info`` (nothing is saved with
    ``log_dir=None``), the TensorBoard writer closed. Returns the checkpoint path, the history and the wall time."""
    path = sg.save(Path(log_dir) / name, net.eval(), head, local_part(local), info) if log_dir is not None else None
    if writer is not None:
        writer.close()
    return {"checkpoint": str(path) if path else None, "history": info["history"], "wall_time_s": time.time() - began,
            "net": net}


@torch.no_grad()
def evaluate(net: nn.Module, num_segments: int, num_arms: int = 128, seed: int = 12345, local: str = "default",
             policy=None, **cfg) -> dict:
    """Batched check of a goal-setter: every arm plays one episode; success and collision rates."""
    policy = policy if policy is not None else actor(local_part(local))[0]
    env = GoalSetterEnv(num_arms, num_segments, policy, seed, **cfg)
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
    """The checkpoint data of goal-setter ``start`` (a file or a shipped model's name) and its network in train mode;
    a ``ValueError`` unless its head is the continuous one (what ``algo`` trains)."""
    data = read(resolve(start, "hierarchical"))
    if data.get("head") != "continuous":
        raise ValueError(f"start: {start} holds a {data.get('head')!r} goal-setter; {algo} trains the continuous head")
    return data, sg.load_net(data, start).train()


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
