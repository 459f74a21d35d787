"""Learning curves of local-policy runs on the real protocols: every K-th checkpoint of each run directory evaluated
with ``--task local`` and ``--task hold`` (PettingZoo env, the protocols of ``segarm evaluate``).

    python benchmarks/studies/local_curve.py RUN_DIR [RUN_DIR ...] [--labels A B] [--every 50] [--num-segments 8]
        [--episodes 200] [--seed 777] [--reference default CKPT ...] [--out benchmarks/NAME]

Writes ``OUT.csv`` (run, iteration, local, hold) and ``OUT.png`` (the two curves per run, the references' scores
as dashed lines, the issue's targets 97 / 95% dotted).
"""

import argparse
import csv
import re
from pathlib import Path

import torch

from agents.evaluation.protocols import hold_and_move_last, local_subgoals
from agents.policies.local import LocalController


def scores(checkpoint: str, n: int, episodes: int, seed: int) -> tuple[float, float]:
    controller = LocalController(checkpoint, n)
    local = local_subgoals(controller, n, episodes, seed, progress=False)["success_rate"]
    return local, hold_and_move_last(controller, n, episodes, seed, progress=False)["success_rate"]


def checkpoints(run: Path, every: int) -> list[tuple[int, Path]]:
    found = sorted((int(re.fullmatch(r"model_(\d+)\.pt", p.name)[1]), p) for p in run.glob("model_*.pt"))
    last = found[-1][0] if found else None
    return [(i, p) for i, p in found if i % every == 0 or i == last]


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--labels", nargs="+", default=None)
    p.add_argument("--every", type=int, default=50)
    p.add_argument("--num-segments", type=int, default=8)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=777)
    p.add_argument("--reference", nargs="*", default=["default"])
    p.add_argument("--out", default="benchmarks/local_curve")
    args = p.parse_args()
    torch.set_num_threads(1)
    labels = args.labels or [r.name for r in args.runs]
    rows = []
    for label, run in zip(labels, args.runs, strict=True):
        for it, path in checkpoints(run, args.every):
            rows.append((label, it, *scores(str(path), args.num_segments, args.episodes, args.seed)))
            print(*rows[-1], flush=True)
    refs = [(r, *scores(r, args.num_segments, args.episodes, args.seed)) for r in args.reference]
    out = Path(args.out)
    with out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "iteration", "local", "hold"])
        w.writerows(rows + [(r, "", lo, ho) for r, lo, ho in refs])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, col, name, target in ((axes[0], 2, "--task local", 0.97), (axes[1], 3, "--task hold", 0.95)):
        for label in dict.fromkeys(labels):  # (a label given to several runs: one curve through them, in order)
            pts = [(r[1], r[col]) for r in rows if r[0] == label]
            ax.plot(*zip(*pts, strict=True), marker=".", label=label)
        for (ref, *vals), style in zip(refs, ("--", "-."), strict=False):
            name_ = "default (the DAgger clone)" if ref == "default" else ref
            ax.axhline(vals[col - 2], ls=style, color="grey", label=name_)
        ax.axhline(target, ls=":", color="black", label=f"target {target:.0%}")
        ax.set(title=f"{name}, N = {args.num_segments}, {args.episodes} episodes, seed {args.seed}",
               xlabel="PPO iteration", ylabel="success",
               ylim=(min(0.8, 0.05 * int(20 * min(r[col] for r in rows))), 1.0))
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=100)
    print(f"wrote {out.with_suffix('.csv')} and {out.with_suffix('.png')}")
