"""Analytic policy gradients of the continuous goal-setter through the differentiable kinematic arm (first-order RL).

On the kinematic backend one step of an arm is a differentiable function of its sub-goals: the frozen local policy (a
network) acts on its segments' observations, the joints move by ``maths.joint_targets``, forward kinematics
(:meth:`~segmented_arm_env.torch_kinematics.TorchArmFK.differentiable`) gives the tips and links, and
``geometry.link_obstacle_clearance`` their clearances. So the return of an episode is differentiable in the
goal-setter's parameters, and gradient ascent on it learns from rewards with no teacher (analytic policy gradients,
as in RL through differentiable simulators). Each iteration draws fresh episodes from the batched envs (their resets:
goals, spheres on the path, stuck joints), and :func:`rollout` replays the engine's step on them with autograd: the
local policy acts on the sub-goals of the step before, the goal-setter decides every ``subgoal_period`` steps or once
every sub-goal is reached, its sub-goals are held in the base frames, clipped to the reach box, and stuck joints keep
the angle they failed at (a test holds the replay equal to the engine). The reward is a smooth stand-in for the
coordinator's (its success bonus and collision flag have no gradient): the task's progress potential
(``tasks.base.progress_potential``) of every step until success, so reaching sooner pays, and a barrier on each
link's clearance to the spheres in place of the collision penalty.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from segmented_arm_env import maths
from segmented_arm_env.engine.record import record_layout
from segmented_arm_env.robot import geometry
from segmented_arm_env.robot.torch_kinematics import TorchArmFK
from segmented_arm_env.tasks import base as terms

from ..checkpoints import actor, local_part
from ..curves import summary_writer
from ..policies import goal_setter as sg
from ..policies.local import local_actions
from .goal_setter_dagger import MIX, GoalSetterEnv, _envs, _log, continuous_start, finish

_FAR = (100.0, 100.0, 100.0, 0.0)  # where absent spheres are put: no 0 / 0 in the clearance's gradients


@dataclass
class APGConfig:
    iterations: int = 50
    horizon: int = 80  # env steps per rollout (backpropagated through whole)
    num_arms: int = 48  # arms per env (one env per size and mix entry); fresh episodes every iteration
    sizes: tuple[int, ...] = (4, 8)
    learning_rate: float = 3e-5  # (1e-4 learns faster, then falls back: docs/history.md)
    clearance_weight: float = 1.0  # the barrier's weight: sum over links and spheres of (1 - clearance / margin)^2
    clearance_margin: float = 0.2  # (m) where the barrier starts
    max_grad_norm: float = 1.0
    hidden: int = 128  # the goal-setter's width, with no start


def rollout(env: GoalSetterEnv, net: nn.Module, horizon: int, cfg: APGConfig, offsets: torch.Tensor | None = None,
            record: bool = False) -> dict:
    """``horizon`` differentiable steps of the episodes ``env`` holds now (left unchanged), under the goal-setter
    ``net``: every arm's cost (B,) (the progress potential summed over its steps until success, plus the clearance
    barrier, both over ``horizon``), whether it reached the goal clean and whether it collided, its joint angles
    after each step (horizon, B, 6N) and its end effector's last distance to the goal (B,). ``offsets`` (horizon, B,
    N, 3): added to the goal-setter's pre-``tanh`` outputs at each step (a trajectory optimisation's variables);
    ``record``: also every step's decisions, as (features, displacements, which arms decided) where any did."""
    e, f = env.view.engine, env.view.fields()
    hz = e.hazards  # (the obstacle and failure state)
    if hz.static_checks:  # (the batched engine is kinematic: every step differentiable)
        raise ValueError("rollout: the analytic rollout models spheres only (no floor, no self-collision)")
    b, n, c = env.b, env.n, e.cfg
    fk = TorchArmFK(c.arm, dtype=f.q.dtype)
    layout = record_layout(n, c.neighbor_depth)
    table = torch.as_tensor(layout.segment.reshape(-1))
    q, goal = f.q.reshape(b, 6 * n).clone(), f.goal.clone()
    spheres = present = seen = None
    if f.obstacles is not None:
        seen, present = f.present.clone(), f.present > 0.5
        spheres = torch.where(present[..., None], f.obstacles, f.obstacles.new_tensor(_FAR))
    failed = pending = None
    if hz.any_failed or hz.failures_pending:  # (stuck joints: held at the angle they failed at, as the engine does)
        failed, frozen = hz.health.reshape(b, -1) < 0.5, hz.frozen.reshape(b, -1).clone()
        pending, fail_at, steps = hz.fail_pending.reshape(b, -1).clone(), hz.fail_at.clone(), e.steps.clone()
    bases, tips, tip_local, points = fk.differentiable(q)
    sub = tip_local.detach()  # (a reset holds the pose until the coordinator speaks)
    decide, since = torch.ones(b, dtype=torch.bool), torch.zeros(b, dtype=torch.long)
    alive, clean = torch.ones(b), torch.ones(b, dtype=torch.bool)
    progress = barrier = q.new_zeros(b)
    success = torch.zeros(b, dtype=torch.bool)
    angles, decisions = [], []
    for t in range(horizon):
        rec = layout.empty(torch, b, q.dtype, q.device)
        for name, value in (("q", q), ("tip_local", tip_local), ("subgoal_local", sub), ("error", sub - tip_local)):
            rec[:, layout.slices[name]] = value.reshape(b, -1)
        action = local_actions(env.policy, rec[:, table].reshape(b, n, -1)).reshape(b, 6 * n)
        if bool(decide.any()):  # (the features are observations: no gradient through them)
            x = sg.features(q.detach().reshape(b, n, 6), tips.detach(), bases.detach(), goal, spheres, seen)
            y = net(x) if offsets is None else torch.tanh(net.logits(x) + offsets[t])
            if record:
                decisions.append((x, y.detach(), decide.clone()))
            new = (tip_local + sg.MAX_STEP * y).clamp(-e.segment_reach, e.segment_reach)
            sub = torch.where(decide[:, None, None], new, sub)
            since = since * ~decide
        if pending is not None:  # (hazards.activate: the joints whose step has come fail at their present angle)
            due = pending & (fail_at == steps + t + 1)[:, None]
            frozen, failed, pending = torch.where(due, q, frozen), failed | due, pending & ~due
        q = maths.joint_targets(torch, q, action, *e.limits, c.max_joint_step, c.action_mode)
        if failed is not None:
            q = torch.where(failed, frozen, q)
        bases, tips, tip_local, points = fk.differentiable(q)
        angles.append(q.detach())
        since = since + 1
        distance = (tips[:, -1] - goal).norm(dim=-1)
        progress = progress + alive * terms.progress_potential(distance, c.goal_tolerance)
        if spheres is not None:
            gap = geometry.link_obstacle_clearance(points, hz.link_radius, spheres, present)  # (B, L, M)
            barrier = barrier + alive * ((1.0 - gap / cfg.clearance_margin).clamp(min=0.0) ** 2).sum((1, 2))
            clean &= ~(gap.detach() < 0.0).any(-1).any(-1) | success
        with torch.no_grad():
            success |= (distance < c.goal_tolerance) & clean
            alive = (~success).to(alive.dtype)
            decide = (since >= c.subgoal_period) | ((sub - tip_local).norm(dim=-1) < c.goal_tolerance).all(-1)
    cost = (progress + cfg.clearance_weight * barrier) / horizon
    return {"cost": cost, "success": success, "collided": ~clean, "angles": torch.stack(angles),
            "decisions": decisions, "distance": distance.detach()}


def train(start: str | Path | None, local: str = "default", seed: int = 0, config: APGConfig | None = None,
          log_dir: str | None = "runs/subgoals_apg", progress: bool = True, mix: tuple[dict, ...] = MIX,
          save_every: int | None = None, reward_only: bool = False) -> dict:
    """Analytic policy gradients of the continuous goal-setter of checkpoint ``start`` over the frozen local policy
    ``local`` (see the module). ``start=None``: a fresh network, learning from rewards alone (it records teacher
    none, as it does from a start that had none; ``reward_only``: a start with a teacher is a ``ValueError``).
    ``save_every``: also write ``subgoals_at_{arm-steps}.pt`` every this many iterations and at the end. Returns the
    checkpoint path, the per-iteration history and the wall time."""
    cfg = config or APGConfig()
    if cfg.iterations < 1 or cfg.horizon < 1 or not cfg.clearance_margin > 0.0 or not cfg.clearance_weight >= 0.0:
        raise ValueError(f"iterations, horizon, clearance_margin, clearance_weight: expected >= 1, >= 1, > 0, >= 0, "
                         f"got {cfg.iterations}, {cfg.horizon}, {cfg.clearance_margin}, {cfg.clearance_weight}")
    torch.manual_seed(seed)
    if start is None:  # (a random start: the goal-setter learns from rewards alone)
        data, net = {"info": {"teacher": "none"}}, sg.GoalSetterNet(cfg.hidden).train()
    else:
        data, net = continuous_start(start, "APG")
    taught = data["info"].get("teacher")  # ("none": a random start, or one that learned from rewards alone)
    if reward_only and taught != "none":
        raise ValueError(f"start: {start} is not a reward-only goal-setter (its teacher is {taught or 'not none'})")
    origin = start or "a random start"
    policy = actor(local_part(local))[0].requires_grad_(False)
    optim = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    envs = _envs(policy, cfg.sizes, cfg.num_arms, seed, mix)
    before = int(data["info"].get("arm_steps", 0))
    writer = summary_writer(log_dir)
    history, began = [], time.time()
    iterations = tqdm(range(cfg.iterations), desc="goal-setter APG", disable=not progress)
    for it in iterations:
        results = [rollout(env, net, cfg.horizon, cfg) for env in envs]
        loss = sum(r["cost"].mean() for r in results)
        optim.zero_grad()
        loss.backward()
        grad = float(nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm))
        optim.step()
        for env in envs:  # fresh episodes for the next iteration
            env.view.reset()
        arm_steps = before + (it + 1) * cfg.horizon * sum(env.b for env in envs)
        row = {"iteration": it, "arm_steps": arm_steps, "loss": float(loss.detach()) / len(envs), "grad_norm": grad,
               "distance_to_goal": float(torch.cat([r["distance"] for r in results]).mean()),
               **{f"success_{env.n}_{j % len(mix)}": float(r["success"].float().mean())
                  for j, (env, r) in enumerate(zip(envs, results, strict=True))},
               **{f"collision_{env.n}_{j % len(mix)}": float(r["collided"].float().mean())
                  for j, (env, r) in enumerate(zip(envs, results, strict=True)) if env.obstacles}}
        history.append(row)
        _log(writer, "subgoals", row, arm_steps)
        iterations.set_postfix({k[8:]: f"{v:.2f}" for k, v in row.items() if k.startswith("success")})

        def info(done: int = arm_steps) -> dict:
            return {"trained_by": f"RL (analytic policy gradients through the kinematic arm) from {origin}",
                    **({"teacher": "none"} if taught == "none" else {}),
                    "local_source": str(local), **({"start": str(start)} if start else {}), "sizes": list(cfg.sizes),
                    "mix": [dict(m) for m in mix], "config": asdict(cfg), "seed": seed, "history": history,
                    "wall_time_s": time.time() - began, "arm_steps": done}

        if log_dir is not None and save_every and ((it + 1) % save_every == 0 or it + 1 == cfg.iterations):
            sg.save(Path(log_dir) / f"subgoals_at_{arm_steps}.pt", net.eval(), "continuous", local_part(local), info())
            net.train()
    return finish(net, "continuous", local, info(), log_dir, "subgoals_apg.pt", writer, began)
