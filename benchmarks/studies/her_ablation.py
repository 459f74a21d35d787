"""The Fetch study's ablation on the binary-reward reach: TD3 plain, +HER, +HER+demos, +HER+demos+curiosity.

    python benchmarks/studies/her_ablation.py [--num-segments 1 2] [--seeds 0 1 2] [--variants plain her ...]
        [--arm-steps 1000000] [--arms 32] [--updates 1] [--demonstrations 100] [--curiosity 100]
        [--eval-arms 256] [--out benchmarks/her_ablation]
    python benchmarks/studies/her_ablation.py --merge DIR [DIR ...] --out benchmarks/her_ablation

Each run is ``agents.train.td3.train(reward="sparse", ...)`` (agents/algorithms/her.py: 50-step episodes, 0 within
5 cm of the goal else -1; the settings ``agents.train.td3.GOAL_CONFIG``), one torch thread. ``plain``: the binary
reward alone; ``her``: HER's future strategy with k = 4; ``her+demos``: also ``--demonstrations`` episodes of the
classical IK reference (the teacher) with the behaviour-cloning loss and the Q-filter; ``her+demos+curiosity``:
also the forward model's bonus of weight ``--curiosity``. The greedy actor is then evaluated on ``--eval-arms``
held-out reach episodes (seed + 10000, 50 steps, success: within 5 cm at some step). Writes
``OUT/learning_curve.csv`` (a row per run and 250 env steps), ``OUT/final.csv`` (per run), ``OUT/table.md``
(success % mean +- sd over the seeds, per variant and N; "V, K updates": variant V with ``--updates K``) and
``OUT/learning_curve.png`` (training success and Q against arm-steps; thin: each seed, thick: their mean).
``--merge`` combines the csv files of earlier runs (e.g. run in parallel, one variant each) and writes the table and
the plot alone.
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from agents.curves import read_rows, write_rows
from agents.evaluation import evaluate_batched
from agents.train.td3 import train

VARIANTS = ("plain", "her", "her+demos", "her+demos+curiosity")
CURVE_EVERY = 250  # env steps between the learning curve's rows


def label(variant: str, updates: int) -> str:
    """A run's row label: the variant, and its gradient steps per env step where not 1."""
    return variant if updates == 1 else f"{variant}, {updates} updates"


def options(variant: str, args) -> dict:
    return {"her": 4 if "her" in variant else 0,
            "demonstrations": args.demonstrations if "demos" in variant else 0,
            "curiosity": args.curiosity if "curiosity" in variant else 0.0}


def run(args, n: int, variant: str, seed: int) -> tuple[list[dict], dict]:
    with tempfile.TemporaryDirectory() as log_dir:
        result = train(n, "td3", "fixed", seed, args.arm_steps // args.arms, args.arms, log_dir, progress=False,
                       updates=args.updates, reward="sparse", **options(variant, args))
        ev = evaluate_batched(result["checkpoint"], args.eval_arms, seed + 10_000, n)
    name = label(variant, args.updates)
    rows = [{"variant": name, "num_segments": n, "seed": seed, **row} for row in result["history"]]
    final = {"variant": name, "num_segments": n, "seed": seed, "arm_steps": rows[-1]["arm_steps"],
             "greedy_success": ev["success_rate"], "greedy_final_error": ev["mean_final_error"],
             "wall_time_s": result["wall_time_s"]}
    return rows, final


def order(row: dict) -> tuple[int, str]:
    """Rows in VARIANTS' order, each variant's runs with more updates after it."""
    base = row["variant"].split(",")[0]
    return VARIANTS.index(base) if base in VARIANTS else len(VARIANTS), row["variant"]


def table(finals: list[dict]) -> str:
    sizes = sorted({int(f["num_segments"]) for f in finals})
    lines = ["| variant | " + " | ".join(f"N = {n} ({6 * n} DOF)" for n in sizes) + " |",
             "|---|" + "---|" * len(sizes)]
    for variant in dict.fromkeys(f["variant"] for f in sorted(finals, key=order)):
        cells = []
        for n in sizes:
            s = [100 * f["greedy_success"] for f in finals if f["variant"] == variant and int(f["num_segments"]) == n]
            cells.append(f"{np.mean(s):.1f} +- {np.std(s):.1f} ({len(s)} seed{'s' * (len(s) > 1)})" if s else "not run")
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = sorted({int(r["num_segments"]) for r in rows})
    fig, axes = plt.subplots(len(sizes), 2, figsize=(10, 3.4 * len(sizes)), squeeze=False)
    for row_axes, n in zip(axes, sizes, strict=True):
        for ax, (key, label) in zip(row_axes, (("success_rate", "training episodes' success"),
                                               ("q", "Q(s, pi(s))")), strict=True):
            names = dict.fromkeys(r["variant"] for r in sorted(rows, key=order))
            for variant, color in zip(names, ("tab:gray", "tab:blue", "tab:orange", "tab:green", "tab:red",
                                              "tab:purple"), strict=False):
                runs = [[r for r in rows if r["variant"] == variant and int(r["num_segments"]) == n
                         and r["seed"] == s] for s in dict.fromkeys(r["seed"] for r in rows)]
                runs = [r for r in runs if r]
                if not runs:
                    continue
                k = min(len(r) for r in runs)
                x = [r["arm_steps"] for r in runs[0][:k]]
                ys = np.array([[r[key] for r in run[:k]] for run in runs], dtype=float)
                for y in ys:
                    ax.plot(x, y, color=color, alpha=0.3, lw=0.8)
                ax.plot(x, np.nanmean(ys, 0), color=color, lw=2, label=variant)
            ax.set(title=f"{label}, {6 * n} DOF", xlabel="arm-steps")
            ax.grid(alpha=0.3)
        row_axes[0].legend()
    fig.suptitle("TD3 on the binary-reward reach: HER, demonstrations (IK reference), curiosity")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def write(out: Path, rows: list[dict], finals: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = [r for r in rows if int(r["env_steps"]) % CURVE_EVERY == 0]  # (every fifth 50-step episode's row)
    write_rows(out / "learning_curve.csv", rows)
    write_rows(out / "final.csv", finals)
    (out / "table.md").write_text(table(finals))
    plot(rows, out / "learning_curve.png")
    print(table(finals) + f"wrote {out}/learning_curve.csv, final.csv, table.md, learning_curve.png")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-segments", type=int, nargs="+", default=[1, 2])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    p.add_argument("--arm-steps", type=int, default=1_000_000)
    p.add_argument("--arms", type=int, default=32)
    p.add_argument("--updates", type=int, default=1, help="gradient steps per env step")
    p.add_argument("--demonstrations", type=int, default=100)
    p.add_argument("--curiosity", type=float, default=100.0)
    p.add_argument("--eval-arms", type=int, default=256)
    p.add_argument("--merge", nargs="+", type=Path, help="combine these runs' csv files (no training)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/her_ablation"))
    args = p.parse_args()
    if args.merge:
        write(args.out, sum((read_rows(d / "learning_curve.csv") for d in args.merge), []),
              sum((read_rows(d / "final.csv") for d in args.merge), []))
        raise SystemExit(0)
    torch.set_num_threads(1)
    rows, finals, t0 = [], [], time.time()
    for n in args.num_segments:
        for seed in args.seeds:
            for variant in args.variants:
                history, final = run(args, n, variant, seed)
                rows += history
                finals.append(final)
                print(f"N = {n} {variant:>20} seed {seed}: greedy success {100 * final['greedy_success']:.1f}%, "
                      f"final error {final['greedy_final_error']:.3f} m, {final['wall_time_s']:.0f} s", flush=True)
                write(args.out, rows, finals)  # (after every run: an interrupted study keeps what it finished)
    print(f"{time.time() - t0:.0f} s")
