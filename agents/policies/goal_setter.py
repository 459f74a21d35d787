"""The learned goal-setter: one network sets the sub-goal of every segment of an arm of any N.

Each decision, every segment's sub-goal is its current tip moved by a bounded displacement, in its own base frame
(where the local policy reaches targets): ``subgoal_i = tip_i + d_i``, ``|d_i| <= MAX_STEP`` per axis. The
displacements are the output of a network with one head shared by every segment (SMP/DeepSets style): each
segment's features (:func:`features`: its angles, its tip, the end effector, the goal and the nearest obstacles,
all in its own base frame) are encoded, pooled over the arm (mean and max: the same network for every N), and the
head maps a segment's code and the pooled context to its displacement. Two heads exist:

- :class:`GoalSetterNet`, continuous: ``d_i = MAX_STEP * tanh(.)`` (imitation: what ships; optionally TD3 + BC);
- :class:`BranchQNet`, the paper's DQN: one branch per segment and axis choosing the displacement from
  :data:`BINS` (action branching, heads shared across segments).

The features need each segment's base frame: forward kinematics of the observed angles (no inverse kinematics, no
Jacobian, no planner runs while the controller acts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from segmented_arm_env.config import make_config
from segmented_arm_env.robot.torch_kinematics import TorchArmFK

from ..checkpoints import GOAL_SETTER, is_goal_setter, load_checkpoint, local_part, write
from .fields import OBSTACLE_SLOT, SEGMENT_FIELDS, coordinator_fields, coordinator_obs_size

MAX_STEP = 0.25  # (m) the largest sub-goal displacement per axis and decision, in the segment's base frame
# the DQN's displacements per axis (m): a ladder from 0.01 m (a segment near its sub-goal holds still) to MAX_STEP.
# The teacher acting through its nearest bins reaches 100 / 98% (N = 8, free / one sphere); through the earlier 7
# bins (0, +-0.025, +-0.08, +-0.25) 61 / 47% (docs/history.md)
BINS = (-0.25, -0.12, -0.06, -0.03, -0.01, 0.0, 0.01, 0.03, 0.06, 0.12, 0.25)
OBSTACLE_SLOTS = 2  # obstacles each segment sees, nearest to it and the segments after it first
FOLLOWING = 7  # segments after this one that a segment tells apart (more look the same: a long arm generalises)
SLOT = 11  # per obstacle: centre from the tip (3) and from the end effector (3), radius, the gaps to its own link,
# to it and the links after, to the end effector's straight path to the goal, presence
SLOT_CHAIN_GAP = 8  # where a slot holds the gap to this segment and the ones after it
SLOTS_AT = 6 + 3 + 4 + 4 + 7 + 2  # where the obstacle slots start
FEATURES = SLOTS_AT + SLOT * OBSTACLE_SLOTS


def _polar(v: torch.Tensor) -> torch.Tensor:
    """A vector (..., 3) as its direction and log(1 + length) (..., 4): bounded for any arm length."""
    length = v.norm(dim=-1, keepdim=True)
    return torch.cat([v / length.clamp(min=1e-6), torch.log1p(length)], dim=-1)


def features(q: torch.Tensor, tips: torch.Tensor, bases: torch.Tensor, goal: torch.Tensor,
             spheres: torch.Tensor | None = None, present: torch.Tensor | None = None) -> torch.Tensor:
    """(B, N, FEATURES) per-segment inputs, each in its segment's base frame.

    ``q`` (B, N, 6) angles, ``tips`` (B, N, 3) world tips, ``bases`` (B, N, >=3, 4) every segment's base frame
    ``[R | t]``, ``goal`` (B, 3); ``spheres`` (B, M, 4) obstacles (x, y, z, r) with ``present`` (B, M) flags.
    Segment i sees: its angles, its tip, the end effector and the goal (direction, log distance), the goal - end
    effector error (direction, log distance, and clipped to +-0.5 m for precision near the goal), how many
    segments follow it (1 / (1 + min(k, FOLLOWING))) and whether it is the last, and the ``OBSTACLE_SLOTS``
    obstacles nearest to it and the segments after it (centre relative to its tip and to the end effector, radius,
    the gap from its surface to this segment's base-tip line, to the nearest of this and the following lines and to
    the end effector's straight path to the goal, presence).
    """
    b, n = q.shape[:2]
    rot, origin = bases[..., :3, :3], bases[..., :3, 3]

    def local(p: torch.Tensor) -> torch.Tensor:  # world points (B, N, 3) or (B, 3) -> each segment's base frame
        rel = (p if p.dim() == 3 else p[:, None]) - origin
        return (rel[..., None, :] @ rot)[..., 0, :]

    tip = local(tips)
    ee, g = local(tips[:, -1]), local(goal)
    err = g - ee
    after = torch.arange(n - 1, -1, -1, device=q.device, dtype=q.dtype)
    order = torch.stack([1.0 / (1.0 + after.clamp(max=FOLLOWING)), (after == 0).to(q.dtype)], dim=-1).expand(b, n, 2)
    parts = [q, tip, _polar(ee), _polar(g), _polar(err), err.clamp(-0.5, 0.5), order]
    slots = torch.zeros(b, n, OBSTACLE_SLOTS, SLOT, dtype=q.dtype, device=q.device)
    if spheres is not None and spheres.shape[1]:
        centre, radius = spheres[:, None, :, :3], spheres[:, None, :, 3]  # (B, 1, M, 3), (B, 1, M)
        a, ab = origin[:, :, None], (tips - origin)[:, :, None]  # each segment's base -> tip line, world frame
        t = (((centre - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp(min=1e-9)).clamp(0.0, 1.0)
        own = (a + t[..., None] * ab - centre).norm(dim=-1) - radius  # (B, N, M): its line to the surface
        far = torch.full_like(own, 1e3)
        own = torch.where(present[:, None] > 0.5, own, far)
        below = own.flip(1).cummin(1).values.flip(1)  # the nearest approach of it and every segment after it
        k = min(OBSTACLE_SLOTS, spheres.shape[1])
        near = below.topk(k, dim=-1, largest=False).indices
        there = (below.gather(-1, near) < 1e3).to(q.dtype)[..., None]
        local_centre = (centre - origin[:, :, None]) @ rot  # R^T (c - t): in each segment's base frame
        # the straight path of the end effector to the goal: how far it passes from each surface
        e, eg = tips[:, -1, None, None], (goal - tips[:, -1])[:, None, None]
        u = (((centre - e) * eg).sum(-1) / (eg * eg).sum(-1).clamp(min=1e-9)).clamp(0.0, 1.0)
        path = ((e + u[..., None] * eg - centre).norm(dim=-1) - radius).expand(b, n, -1)
        parts_slot = [local_centre - tip[:, :, None], local_centre - ee[:, :, None],
                      radius.expand(b, n, -1)[..., None], own[..., None], below[..., None], path[..., None]]
        parts_slot[3:] = [g.clamp(max=5.0) for g in parts_slot[3:]]  # (the gaps; out of place: differentiable)
        table = torch.cat(parts_slot, dim=-1)
        pick = table.gather(2, near[..., None].expand(-1, -1, -1, table.shape[-1]))
        slots[:, :, :k] = there * torch.cat([pick, torch.ones_like(pick[..., :1])], dim=-1)
    return torch.cat([*parts, slots.reshape(b, n, -1)], dim=-1).float()


def field_features(f, ids: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`features` of a batched view's arms (those ``ids``, or all) from its ``fields()``, obstacles included
    where it has obstacle slots."""
    pick = (lambda t: t) if ids is None else (lambda t: t[ids])
    spheres = present = None
    if f.obstacles is not None:
        spheres, present = pick(f.obstacles), pick(f.present)
    return features(pick(f.q), pick(f.tips), pick(f.bases), pick(f.goal), spheres, present)


def observed_features(fk: TorchArmFK, q: torch.Tensor, goal: torch.Tensor, spheres: torch.Tensor | None = None,
                      present: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`features` of one arm from what a PettingZoo agent observes: its angles (N, 6), the goal (3,) and the
    obstacles (M, 4) with presence flags (M,); the base frames by forward kinematics of the angles. Returns the
    features (1, N, FEATURES) and the chain's frames (1, N + 1, 4, 4): the base, then every tip."""
    n = q.shape[0]
    chain = fk.chain_frames(q.reshape(1, 6 * n))
    x = features(q[None], chain[:, 1:, :3, 3], chain[:, :-1], goal[None],
                 None if spheres is None else spheres[None], None if present is None else present[None])
    return x, chain


class _Pooled(nn.Module):
    """Per-segment encoder, mean/max pooling over the arm's segments, and a shared per-segment head."""

    def __init__(self, out: int, hidden: int = 128):
        super().__init__()
        self.encode = nn.Sequential(nn.Linear(FEATURES, hidden), nn.ELU(), nn.Linear(hidden, hidden), nn.ELU())
        self.head = nn.Sequential(nn.Linear(3 * hidden, hidden), nn.ELU(), nn.Linear(hidden, hidden), nn.ELU(),
                                  nn.Linear(hidden, out))

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        h = self.encode(x)
        context = torch.cat([h.mean(1), h.amax(1)], dim=-1)[:, None].expand(-1, x.shape[1], -1)
        return torch.cat([h, context], dim=-1)


class GoalSetterNet(_Pooled):
    """Continuous displacements: (B, N, FEATURES) -> (B, N, 3) in [-1, 1] (times :data:`MAX_STEP`)."""

    def __init__(self, hidden: int = 128):
        super().__init__(3, hidden)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """The displacements before their ``tanh``."""
        return self.head(self.trunk(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.logits(x))


class BranchQNet(_Pooled):
    """Branching Q-network: (B, N, FEATURES) -> (B, N, 3, len(BINS)) Q-values, one branch per segment and axis
    (dueling: a shared state value plus each branch's advantages)."""

    def __init__(self, hidden: int = 128):
        super().__init__(3 * len(BINS), hidden)
        self.value = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ELU(), nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.trunk(x)
        adv = self.head(z).reshape(*x.shape[:2], 3, len(BINS))
        value = self.value(z[:, 0, z.shape[-1] // 3:])[:, :, None, None]  # (from the pooled context)
        return value + adv - adv.mean(-1, keepdim=True)


BIN_VALUES = torch.tensor(BINS)


def branch_from(net: GoalSetterNet) -> BranchQNet:
    """A branching Q-network warm-started from a continuous goal-setter: its encoder and its head's hidden layers
    copied, the Q outputs and the dueling value fresh."""
    dqn = BranchQNet(net.encode[0].out_features)
    dqn.encode.load_state_dict(net.encode.state_dict())
    dqn.head[:-1].load_state_dict(net.head[:-1].state_dict())
    return dqn


def displacement(net: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """(B, N, 3) greedy displacements (m) of either head."""
    if isinstance(net, BranchQNet):
        return BIN_VALUES.to(x.device)[net(x).argmax(-1)]
    return MAX_STEP * net(x)


def build(head: str, hidden: int = 128) -> nn.Module:
    if head not in ("continuous", "dqn"):
        raise ValueError(f"head: expected 'continuous' or 'dqn', got {head!r}")
    return GoalSetterNet(hidden) if head == "continuous" else BranchQNet(hidden)


def with_local(checkpoint: str | Path, local: str | Path, folder: str | Path) -> Path:
    """The goal-setter of ``checkpoint`` over the local policy of ``local`` (a local checkpoint, or the one another
    hierarchical checkpoint embeds), written to ``folder/subgoals_{head}.pt``; its ``info`` records where that policy
    came from."""
    data = load_checkpoint(checkpoint, "hierarchical")
    if not is_goal_setter(data):
        raise ValueError(f"checkpoint {checkpoint}: not a learned goal-setter (kind {data.get('kind')!r})")
    part = local_part(local)
    return write(Path(folder) / f"subgoals_{data['head']}.pt",
                 {**data, "info": {**data.get("info", {}), "local_from": str(local)},
                  "local": {"actor_state_dict": part["actor_state_dict"], "infos": part["infos"]}})


def save(path: str | Path, net: nn.Module, head: str, local: dict, info: dict) -> Path:
    """A self-contained hierarchical checkpoint: the goal-setter and the local policy (rsl-rl actor) it drives."""
    return write(path, {"kind": GOAL_SETTER, "head": head, "state_dict": net.state_dict(),
                        "hidden": net.encode[0].out_features, "features": FEATURES, "bins": list(BINS),
                        "max_step": MAX_STEP, "info": info,
                        "local": {"actor_state_dict": local["actor_state_dict"], "infos": local["infos"]}})


def load_net(data: dict, source: str | Path) -> nn.Module:
    dqn_bins = data.get("head") == "dqn" and data.get("bins") != list(BINS)  # (the continuous head has none)
    if data.get("features") != FEATURES or dqn_bins or data.get("max_step") != MAX_STEP:
        raise ValueError(f"checkpoint {source}: a goal-setter of another version (features {data.get('features')}, "
                         f"bins {data.get('bins')}); retrain it (segarm train goal-setter)")
    net = build(data["head"], int(data["hidden"]))
    try:
        net.load_state_dict(data["state_dict"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {source}: goal-setter weights do not match ({exc})") from exc
    return net.eval()


class LearnedGoalSetter:
    """The trained goal-setter as the coordinator of a ``parallel_env``: ``plan`` (of
    :class:`~agents.policies.hierarchical.HierarchicalController`) maps the segments' and the coordinator's
    observations to every segment's sub-goal, in the world frame and in its own base frame."""

    def __init__(self, net: nn.Module, num_segments: int):
        self.net, self.n = net, num_segments
        self.arm = make_config(num_segments=num_segments).arm
        self.fk = TorchArmFK(self.arm, dtype=torch.float64)
        self.fields = coordinator_fields(num_segments)
        self.size = coordinator_obs_size(num_segments)

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = torch.as_tensor(segments[:, SEGMENT_FIELDS["q"]], dtype=torch.float64)
        goal = torch.as_tensor(coordinator_obs[self.fields["goal"]], dtype=torch.float64)
        slots = torch.as_tensor(np.asarray(coordinator_obs[self.size:], dtype=float).reshape(-1, OBSTACLE_SLOT))
        x, chain = observed_features(self.fk, q, goal, slots[:, 1:], slots[:, 0])
        bases, tips = chain[:, :-1], chain[:, 1:, :3, 3]
        tip_local = ((tips - bases[..., :3, 3])[..., None, :] @ bases[..., :3, :3])[..., 0, :]
        base = (tip_local + displacement(self.net, x).double())[0]
        world = (bases[0, :, :3, :3] @ base[:, :, None])[..., 0] + bases[0, :, :3, 3]
        return world.numpy().astype(np.float32), base.numpy().astype(np.float32)

