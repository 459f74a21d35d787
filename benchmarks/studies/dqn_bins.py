"""Does the DQN goal-setter's discrete action set limit it? The goal-setter's teacher acting through its
displacements rounded to the nearest bin, beside the teacher itself, on the batched engine (same local policy).

    python benchmarks/studies/dqn_bins.py [--arms 64] [--seed 777] [--bins -0.25,-0.08,...]
        [--cases 4:free 8:obstacles ...]
    python benchmarks/studies/dqn_bins.py --losses [--fit-steps 1500]

``--bins`` (m, per axis; default the package's ``agents.policies.goal_setter.BINS``). Prints one success rate per case
and mode (``teacher``: its continuous displacements; ``binned``: the nearest bin of each). ``--losses``: how
precisely each imitation loss teaches the branching Q head the teacher's bins, offline: decision states of
teacher-driven arms (N = 4 and 8, free and one sphere, 240 steps of 64 arms each), 85% to fit a head warm-started
from the shipped network (``branch_from``), 15% held out; per loss and case, the held-out exact and within-one-bin
rates and the mean |displacement error| (m).
"""

import argparse

import torch

from agents.checkpoints import actor, load_checkpoint, local_part
from agents.policies import goal_setter as sg
from agents.train import goal_setter_dagger as train


def run(n: int, task: str, arms: int, seed: int, bins: torch.Tensor | None, policy) -> float:
    """Success rate of one episode per arm with the teacher's displacements (rounded to ``bins`` if given)."""
    env = train.GoalSetterEnv(arms, n, policy, seed, **train.TASKS[task])
    finished = torch.zeros(arms, dtype=torch.bool)
    success = torch.zeros(arms, dtype=torch.bool)
    while not bool(finished.all()):
        ids = torch.nonzero(env.deciding)[:, 0]
        disp = torch.zeros(arms, n, 3)
        if len(ids):
            y = env.teach(ids)
            disp[ids] = y if bins is None else bins[(y[..., None] - bins).abs().argmin(-1)]
        out, done = env.step(disp)
        success |= done & ~finished & out.success
        finished |= done
    return float(success.float().mean())


def losses(fit_steps: int, policy) -> None:
    torch.manual_seed(0)
    cases = [(n, task) for n in (4, 8) for task in ("free", "obstacles")]
    data = []
    for n, task in cases:
        env, xs, ys = train.GoalSetterEnv(64, n, policy, 31 + n, **train.TASKS[task]), [], []
        for _ in range(240):
            ids = torch.nonzero(env.deciding)[:, 0]
            disp = torch.zeros(64, n, 3)
            if len(ids):
                x, y = env.features(ids), env.teach(ids)
                xs.append(x), ys.append(y)
                disp[ids] = y
            env.step(disp)
        x, y = torch.cat(xs), torch.cat(ys)
        cut = int(0.85 * len(x))
        data.append((x[:cut], y[:cut], x[cut:], y[cut:]))
    start = sg.load_net(load_checkpoint("default", "hierarchical"), "default")
    gen = torch.Generator().manual_seed(0)
    fits = {"flat margin": lambda q, e: train._margin_loss(q, e, train.MARGIN, slope=0.0),
            "cross-entropy": lambda q, e: torch.nn.functional.cross_entropy(q.reshape(-1, q.shape[-1]),
                                                                            e.long().reshape(-1)),
            "graded margin": lambda q, e: train._margin_loss(q, e, train.MARGIN)}
    for name, loss_fn in fits.items():
        net = sg.branch_from(start).train()
        optim = torch.optim.Adam(net.parameters(), lr=5e-4)
        for _ in range(fit_steps):
            loss = 0.0
            for x, y, _, _ in data:
                idx = torch.randint(len(x), (256,), generator=gen)
                loss = loss + loss_fn(net(x[idx]), train._bins(y[idx]))
            optim.zero_grad()
            loss.backward()
            optim.step()
        rows = []
        with torch.no_grad():
            for (n, task), (_, _, x, y) in zip(cases, data, strict=True):
                expert, a = train._bins(y).long(), net.eval()(x).argmax(-1)
                error = float((sg.BIN_VALUES[a] - y).abs().mean())
                rows.append(f"N={n} {task}: exact {100 * float((a == expert).float().mean()):.0f}%, within one "
                            f"{100 * float(((a - expert).abs() <= 1).float().mean()):.0f}%, error {error:.3f} m")
        print(f"{name}: " + " | ".join(rows), flush=True)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", type=int, default=64)
    p.add_argument("--seed", type=int, default=777)
    p.add_argument("--bins", default=",".join(str(b) for b in sg.BINS))
    p.add_argument("--cases", nargs="+", default=["4:free", "8:free", "4:obstacles", "8:obstacles"])
    p.add_argument("--losses", action="store_true", help="compare the imitation losses offline instead")
    p.add_argument("--fit-steps", type=int, default=1500)
    args = p.parse_args()
    torch.set_num_threads(1)
    bins = torch.tensor([float(v) for v in args.bins.split(",")])
    policy = actor(local_part("default"))[0]
    if args.losses:
        losses(args.fit_steps, policy)
        raise SystemExit
    print(f"bins {args.bins}")
    for case in args.cases:
        n, task = case.split(":")
        rates = {mode: run(int(n), task, args.arms, args.seed, b, policy) for mode, b in (("teacher", None),
                                                                                           ("binned", bins))}
        print(f"N={n} {task}: teacher {100 * rates['teacher']:.1f}%, binned {100 * rates['binned']:.1f}%", flush=True)
