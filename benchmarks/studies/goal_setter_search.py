"""Two more ways to improve the goal-setter by RL from its rewards alone, with no teacher (neither ships).

    python benchmarks/studies/goal_setter_search.py --method best-of-k --copies 8 --iterations 5 --out runs/search_k8
    python benchmarks/studies/goal_setter_search.py --method rollout --copies 8 --horizon 60 --iterations 3 \
        --out runs/rollout

Both start from a goal-setter checkpoint (default: the imitation of the blind IK teacher, made by the
``segarm train goal-setter ... --blind-teacher`` command of docs/history.md) over ``local_ppo_demo.pt``, and
alternate search and regression onto what the search found (expert iteration), on 4 and 8 segments in free space,
one sphere on the path (twice; a collision ends the episode) and four stuck joints (``--sizes``). The batched env is
deterministic, so a copy of it (``copy.deepcopy``) replays the same episodes.

- ``best-of-k``: every arm plays one episode in ``--copies`` copies of the same env: the network's own sub-goals in
  the first, with Gaussian noise (per decision, and a bias fixed for the episode) in the others. Each arm's fastest
  successful copy is kept as a demonstration (self-imitation of the best of K; ``--rescue-weight``: the weight of a
  kept copy that is not the network's own).
- ``rollout``: rollout policy improvement (one step of approximate policy iteration). Every ``--every`` env steps, the
  arms deciding take ``--copies`` candidate displacements (the network's own and noisy ones, ``--sigma``) in copies
  of the env, the network plays on ``--horizon`` steps, and a candidate whose score (10 on success, -5 on a collision,
  -10 x the distance left) beats the network's by ``--margin`` becomes that decision's label. Free space and stuck
  joints keep the network's own sub-goals as labels.

Every ``--check-every`` iterations the batched check (one sphere, each size, 256 arms, seed 12345) prints its
success and collision rates; ``--out``: the checkpoint after every iteration.
"""

from __future__ import annotations

import argparse
import copy
import json
import time

import torch

from agents.algorithms.dqn import Ring
from agents.checkpoints import actor, local_part, read
from agents.policies import goal_setter as sg
from agents.train import goal_setter_dagger as S

OBSTACLES = {**S.TASKS["obstacles"], "terminate_on_collision": True}
MIX = (S.TASKS["free"], OBSTACLES, OBSTACLES, S.TASKS["failures"])
NOISE = ((0.05, 0.0), (0.1, 0.1), (0.2, 0.0), (0.1, 0.2))  # best-of-k copies 1, 2, ...: (sigma, bias), cycled


def own(net, env, ids) -> torch.Tensor:
    """(B, N, 3) the network's displacements for the arms ``ids`` (zero for the others)."""
    return S._act(net, env, ids, env.features(ids) if len(ids) else None)


@torch.no_grad()
def best_of_k(net, make, args, gen, buf) -> dict:
    """Each arm's fastest successful copy of its episode (see the module) into ``buf``."""
    runs = []
    for k in range(args.copies):
        sigma, bias = NOISE[(k - 1) % len(NOISE)] if k else (0.0, 0.0)
        env = make()
        off = bias * torch.randn(env.b, env.n, 3, generator=gen)
        done_ = torch.zeros(env.b, dtype=torch.bool)
        success, length, xs, acts, owner, t = torch.zeros(env.b, dtype=torch.bool), torch.zeros(env.b), [], [], [], 0
        while not bool(done_.all()):
            ids = torch.nonzero(env.deciding & ~done_)[:, 0]
            disp = torch.zeros(env.b, env.n, 3)
            if len(ids):
                x = env.features(ids)
                a = net(x) + off[ids]
                if sigma:
                    a = a + sigma * torch.randn(a.shape, generator=gen)
                a = a.clamp(-1, 1)
                disp[ids] = sg.MAX_STEP * a
                xs.append(x), acts.append(a), owner.append(ids)
            out, done = env.step(disp)
            t += 1
            new = done & ~done_
            success |= new & out.success
            length = torch.where(new, float(t), length)
            done_ |= done
        runs.append((success, length, torch.cat(xs), torch.cat(acts), torch.cat(owner)))
    best_len, best = torch.full((len(runs[0][0]),), float("inf")), torch.full((len(runs[0][0]),), -1)
    for k, (success, length, *_) in enumerate(runs):
        better = success & (length < best_len)
        best_len, best = torch.where(better, length, best_len), torch.where(better, k, best)
    for k, (*_, x, a, owner) in enumerate(runs):
        keep = best[owner] == k
        if keep.any():
            buf.add(x[keep], a[keep], torch.full((int(keep.sum()),), 1.0 if k == 0 else args.rescue_weight))
    return {"greedy": float(runs[0][0].float().mean()), "best": float((best >= 0).float().mean())}


@torch.no_grad()
def score(net, env, ids, cand, horizon: int) -> torch.Tensor:
    """(B,) every arm's score ``horizon`` steps after the arms ``ids`` take ``cand`` (the network after): 10 on
    success, -5 on a collision, minus 10 x the distance to the goal where its episode ended or at the horizon."""
    disp = torch.zeros(env.b, env.n, 3)
    disp[ids] = sg.MAX_STEP * cand
    result, alive = torch.zeros(env.b), torch.ones(env.b, dtype=torch.bool)
    for h in range(horizon):
        out, done = env.step(disp)
        end = alive & (done | (h == horizon - 1))
        value = 10.0 * out.success.float() - 5.0 * out.collision.float() - 10.0 * out.distance.float()
        result = torch.where(end, value, result)
        alive &= ~done
        if not alive[ids].any():
            break
        disp = own(net, env, torch.nonzero(env.deciding)[:, 0])
    f = env.view.fields()
    return torch.where(alive, -10.0 * (f.goal - f.tips[:, -1]).norm(dim=-1).float(), result)


@torch.no_grad()
def rollout(net, make, args, gen, buf, improve: bool) -> dict:
    """One episode per arm under the network; labels every ``args.every`` steps (see the module) into ``buf``."""
    env = make()
    done_, success = torch.zeros(env.b, dtype=torch.bool), torch.zeros(env.b, dtype=torch.bool)
    t, labels, changed = 0, 0, 0
    while not bool(done_.all()):
        ids = torch.nonzero(env.deciding & ~done_)[:, 0]
        if len(ids) and t % args.every == 0:
            x = env.features(ids)
            mu = net(x)  # (tanh: within [-1, 1])
            y = mu
            if improve:
                cands = [mu] + [(mu + args.sigma * torch.randn(mu.shape, generator=gen)).clamp(-1, 1)
                                for _ in range(args.copies - 1)]
                scores = torch.stack([score(net, copy.deepcopy(env, memo={id(env.policy): env.policy}), ids, c,
                                            args.horizon)[ids] for c in cands])
                pick = torch.where(scores.max(0).values > scores[0] + args.margin, scores.argmax(0), 0)
                y = torch.stack(cands)[pick, torch.arange(len(ids))]
                labels, changed = labels + len(ids), changed + int((pick > 0).sum())
            buf.add(x, y, torch.ones(len(ids)))
        out, done = env.step(own(net, env, ids))
        t += 1
        success |= done & ~done_ & out.success
        done_ |= done
    return {"greedy": float(success.float().mean()), **({"changed": changed / max(labels, 1)} if improve else {})}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--method", choices=["best-of-k", "rollout"], required=True)
    p.add_argument("--start", default="runs/sg_blind/subgoals_imitation_continuous.pt")
    p.add_argument("--local", default="agents/shipped/local_ppo_demo.pt")
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--sizes", type=int, nargs="+", default=[4, 8])
    p.add_argument("--copies", type=int, default=8)
    p.add_argument("--arms", type=int, default=None, help="arms per env (best-of-k 128, rollout 64)")
    p.add_argument("--updates", type=int, default=300, help="regression steps per iteration")
    p.add_argument("--rescue-weight", type=float, default=1.0)
    p.add_argument("--horizon", type=int, default=60)
    p.add_argument("--every", type=int, default=4)
    p.add_argument("--sigma", type=float, default=0.4)
    p.add_argument("--margin", type=float, default=2.0)
    p.add_argument("--seed", type=int, default=None, help="episodes' seed base (best-of-k 100000, rollout 200000)")
    p.add_argument("--check-every", type=int, default=None, help="default: best-of-k 5, rollout 3")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    search = args.method == "best-of-k"
    arms = args.arms or (128 if search else 64)
    base = args.seed if args.seed is not None else (100_000 if search else 200_000)
    check = args.check_every or (5 if search else 3)
    torch.set_num_threads(1)
    data = read(args.start)
    net = sg.load_net(data, args.start).train()
    policy = actor(local_part(args.local))[0]
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    bufs = {(n, j): Ring(150_000 if search else 40_000, x=(n, sg.FEATURES), y=(n, 3), w=())
            for n in args.sizes for j in range(len(MIX))}
    optim = torch.optim.Adam(net.parameters(), lr=3e-4)
    log = []
    for it in range(args.iterations):
        began, row = time.time(), {"iteration": it}
        net.eval()
        for n in args.sizes:
            for j, cfg in enumerate(MIX):
                def make(n=n, cfg=cfg, seed=base + 1000 * it + 10 * n + j):
                    return S.GoalSetterEnv(arms, n, policy, seed, **cfg)

                found = (best_of_k(net, make, args, gen, bufs[(n, j)]) if search else
                         rollout(net, make, args, gen, bufs[(n, j)], improve=bool(cfg.get("num_obstacles"))))
                row.update({f"{k}_{n}_{j}": v for k, v in found.items()})
        net.train()
        ready, loss = [buf for buf in bufs.values() if buf.len >= 128], torch.tensor(float("nan"))
        for _ in range(args.updates if ready else 0):
            loss = 0.0
            for buf in ready:
                x, y, w = buf.sample(256, gen)
                loss = loss + (S._weights(x) * w * ((net(x) - y) ** 2).mean((1, 2))).mean()
            optim.zero_grad()
            loss.backward()
            optim.step()
        row.update(loss=float(loss.detach()), wall_s=time.time() - began)
        log.append(row)
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
        net.eval()
        if args.out:
            info = {**data["info"], "trained_by": f"RL ({args.method} search, expert iteration) from {args.start}",
                    "search": vars(args), "search_log": log}
            sg.save(f"{args.out}/subgoals_{args.method}.pt", net, "continuous", local_part(args.local), info)
        if (it + 1) % check == 0:
            for n in args.sizes:
                r = S.evaluate(net, n, num_arms=256, seed=12345, local=args.local, **S.TASKS["obstacles"])
                print(json.dumps({"check": it, "num_segments": n, "success": r["success_rate"],
                                  "collision": r["collision_rate"]}), flush=True)


if __name__ == "__main__":
    main()
