"""Is the goal-setter's plateau the reward landscape or the network? Per-episode trajectory optimisation, then its fit.

    python benchmarks/studies/goal_setter_trajopt.py --checkpoint CKPT

``CKPT``: a goal-setter checkpoint (the finding in docs/history.md used the APG goal-setter trained from the
blind teacher's imitation, whose commands are there).

On the batched episodes of ``--seeds`` (``--arms`` each, ``--segments``, one sphere on the path), and of one free-space
set, every arm gets its own offsets to the goal-setter's pre-``tanh`` sub-goal outputs, one per env step, optimised
by Adam (``--steps``) on the analytic policy gradients' cost (``agents.train.goal_setter_apg.rollout``: the progress
potential plus the clearance barrier, 80 steps); each arm keeps the offsets that scored best on its real outcome (a
clean success, then no collision, then the cost). That is the landscape: how far the same network's sub-goals,
changed per episode, get. Then the network is regressed (``--updates`` Adam steps) onto the optimised sub-goals at
the optimised rollouts' decisions, and replayed on the same episodes (the fit) and on the batched check (one
sphere, 256 arms, seed 12345: whether it transfers). Prints one JSON line per stage.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from agents.checkpoints import actor, local_part
from agents.train import goal_setter_apg as A
from agents.train import goal_setter_dagger as S

LOCAL = "agents/shipped/local_ppo_demo.pt"


def rates(r: dict) -> tuple[float, float]:
    return round(float(r["success"].float().mean()) * 100, 1), round(float(r["collided"].float().mean()) * 100, 1)


def optimise(env: S.GoalSetterEnv, net, steps: int, lr: float, cfg: A.APGConfig) -> tuple[dict, torch.Tensor,
                                                                                          torch.Tensor]:
    """Per-arm offsets optimised on ``env``'s episodes (see the module): the rates before and after, and the
    optimised rollout's decision features and sub-goal displacements."""
    offsets = torch.zeros(cfg.horizon, env.b, env.n, 3, requires_grad=True)
    adam = torch.optim.Adam([offsets], lr=lr)
    best, kept = None, offsets.detach().clone()
    for _ in range(steps):
        r = A.rollout(env, net, cfg.horizon, cfg, offsets=offsets)
        score = 10.0 * (r["success"].float() - r["collided"].float()) - r["cost"].detach()
        if best is None:
            best, before = score, rates(r)
        better = score > best
        best = torch.where(better, score, best)
        kept[:, better] = offsets.detach()[:, better]
        adam.zero_grad()
        r["cost"].sum().backward()
        adam.step()
    with torch.no_grad():
        r = A.rollout(env, net, cfg.horizon, cfg, offsets=kept, record=True)
    x = torch.cat([x[m] for x, _, m in r["decisions"]])
    y = torch.cat([y[m] for _, y, m in r["decisions"]])
    return {"before": before, "optimised": rates(r)}, x, y


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="a goal-setter checkpoint")
    p.add_argument("--segments", type=int, default=4)
    p.add_argument("--arms", type=int, default=256)
    p.add_argument("--seeds", type=int, nargs="+", default=[101, 102])
    p.add_argument("--steps", type=int, default=30, help="Adam steps on each episode set's offsets")
    p.add_argument("--offset-lr", type=float, default=0.01)
    p.add_argument("--updates", type=int, default=3000, help="regression steps of the network (batch 512)")
    p.add_argument("--lr", type=float, default=3e-4)
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    began = time.time()
    _, net = S.continuous_start(args.checkpoint, "the trajectory optimisation")
    policy = actor(local_part(LOCAL))[0].requires_grad_(False)
    cfg = A.APGConfig()

    def episodes(seed: int, task: dict, arms: int) -> S.GoalSetterEnv:
        return S.GoalSetterEnv(arms, args.segments, policy, seed, **task)

    sets = [(seed, S.TASKS["obstacles"], args.arms) for seed in args.seeds] + [(103, {}, args.arms // 2)]
    net.requires_grad_(False)
    xs, ys = [], []
    for seed, task, arms in sets:
        row, x, y = optimise(episodes(seed, task, arms), net, args.steps, args.offset_lr, cfg)
        xs.append(x)
        ys.append(y)
        print(json.dumps({"stage": "optimise", "seed": seed, "sphere": bool(task), **row,
                          "s": round(time.time() - began)}), flush=True)
    x, y = torch.cat(xs), torch.cat(ys)
    replay = {}
    with torch.no_grad():
        change = float(((y - net(x)) ** 2).mean().sqrt())
        for seed, task, arms in sets[:-1]:
            replay[seed] = rates(A.rollout(episodes(seed, task, arms), net, 120, cfg))
    check = S.evaluate(net, args.segments, num_arms=256, seed=12345, local=LOCAL, **S.TASKS["obstacles"])
    print(json.dumps({"stage": "before fit", "decisions": len(x), "target_rms_change": round(change, 4),
                      "replay": replay, "check": [round(check[k] * 100, 1) for k in ("success_rate",
                                                                                      "collision_rate")]}), flush=True)
    net.requires_grad_(True)
    adam = torch.optim.Adam(net.parameters(), lr=args.lr)
    for _ in range(args.updates):
        i = torch.randint(len(x), (512,))
        loss = ((net(x[i]) - y[i]) ** 2).mean()
        adam.zero_grad()
        loss.backward()
        adam.step()
    net.eval()
    with torch.no_grad():
        residual = float(((y - net(x)) ** 2).mean().sqrt())
        for seed, task, arms in sets[:-1]:
            replay[seed] = rates(A.rollout(episodes(seed, task, arms), net, 120, cfg))
    check = S.evaluate(net, args.segments, num_arms=256, seed=12345, local=LOCAL, **S.TASKS["obstacles"])
    print(json.dumps({"stage": "after fit", "target_rms_residual": round(residual, 4), "replay": replay,
                      "check": [round(check[k] * 100, 1) for k in ("success_rate", "collision_rate")],
                      "s": round(time.time() - began)}), flush=True)


if __name__ == "__main__":
    main()
