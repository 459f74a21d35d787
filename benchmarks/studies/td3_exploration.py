"""Fixed vs adaptive exploration of flat TD3 (or DDPG) at 12 DOF: learning curves, and the greedy actors at the end.

    python benchmarks/studies/td3_exploration.py [--env-steps 4000] [--seeds 0 1] [--arms 64] [--algo td3]
        [--num-segments 2] [--control-eps 0.7] [--eval-arms 256] [--out benchmarks/td3_exploration]

Each run is ``agents.train.td3.train`` on the flat baselines' env (400 steps per episode, the progress reward), one
torch thread. ``fixed``: Gaussian action noise alone; ``adaptive``: also a uniformly random action per arm with
probability eps = 1/max(1, Q(s, pi(s))) (the humanoid study's rule, agents/algorithms/td3.py); ``fixed eps E``
(``--control-eps E``, 0: none): the fixed noise and a random action with the constant probability E, a control that
takes as many random actions as the adaptive rule does on average (0.67-0.70 over 4000 env steps here) without
following Q. The modes of one seed share the actor's initialisation and the env's goals. Writes
``OUT/learning_curve.csv`` (a row per run and logged window of 100 env steps: the training episodes' success and
return, the eps given, Q(s, pi(s)), the critic's loss), ``OUT/final.csv`` (per run: the greedy actor on
``--eval-arms`` held-out arms, seed + 10000: success and final distance) and ``OUT/learning_curve.png`` (success,
return, eps and Q against arm-steps; thin: each seed, thick: their mean).
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from agents.algorithms.td3 import config
from agents.curves import write_rows
from agents.evaluation import evaluate_batched
from agents.train.td3 import train

PANELS = (("success_rate", "training episodes' success"), ("mean_return", "training episodes' return"),
          ("epsilon", "eps (mean over arms)"), ("q", "Q(s, pi(s)) (mean over arms)"))


def modes(control_eps: float) -> list[tuple[str, str, float]]:
    """(label, exploration, fixed_epsilon) of each mode."""
    return [("fixed", "fixed", 0.0), ("adaptive", "adaptive", 0.0),
            *([(f"fixed eps {control_eps:g}", "fixed", control_eps)] if control_eps else [])]


def run(args, label: str, exploration: str, eps: float, seed: int) -> tuple[list[dict], dict]:
    with tempfile.TemporaryDirectory() as log_dir:
        result = train(args.num_segments, args.algo, exploration, seed, args.env_steps, args.arms, log_dir,
                       progress=False, config=config(args.algo, fixed_epsilon=eps))
        ev = evaluate_batched(result["checkpoint"], args.eval_arms, seed + 10_000, args.num_segments)
    rows = [{"exploration": label, "seed": seed, **row} for row in result["history"]]
    final = {"exploration": label, "seed": seed, "arm_steps": rows[-1]["arm_steps"],
             "greedy_success": ev["success_rate"], "greedy_final_error": ev["mean_final_error"],
             "train_success_last_20pct": float(np.nanmean([r["success_rate"] for r in rows[-max(1, len(rows) // 5):]])),
             "wall_time_s": result["wall_time_s"]}
    return rows, final


def plot(rows: list[dict], labels: list[str], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(4 * len(PANELS), 3.4))
    for ax, (key, label) in zip(axes, PANELS, strict=True):
        for mode, color in zip(labels, ("tab:blue", "tab:orange", "tab:green"), strict=False):
            runs = [[r for r in rows if r["exploration"] == mode and r["seed"] == s]
                    for s in dict.fromkeys(r["seed"] for r in rows)]
            runs = [r for r in runs if r]
            x = [r["arm_steps"] for r in runs[0]]
            ys = np.array([[r[key] for r in run] for run in runs], dtype=float)
            for y in ys:
                ax.plot(x, y, color=color, alpha=0.3, lw=0.8)
            ax.plot(x, np.nanmean(ys, 0), color=color, lw=2, label=mode)
        ax.set(title=label, xlabel="arm-steps")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env-steps", type=int, default=4000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--arms", type=int, default=64)
    p.add_argument("--algo", choices=["td3", "ddpg"], default="td3")
    p.add_argument("--num-segments", type=int, default=2)
    p.add_argument("--control-eps", type=float, default=0.7)
    p.add_argument("--eval-arms", type=int, default=256)
    p.add_argument("--out", default="benchmarks/td3_exploration")
    args = p.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, finals, t0 = [], [], time.time()
    labels = [label for label, *_ in modes(args.control_eps)]
    for seed in args.seeds:
        for label, exploration, eps in modes(args.control_eps):
            history, final = run(args, label, exploration, eps, seed)
            rows += history
            finals.append(final)
            print(f"{label:>12} seed {seed}: greedy success {100 * final['greedy_success']:.1f}%, final error "
                  f"{final['greedy_final_error']:.3f} m, training success (last 20%) "
                  f"{100 * final['train_success_last_20pct']:.1f}%, eps {history[-1]['epsilon']:.3f}, "
                  f"Q {history[-1]['q']:.2f}, {final['wall_time_s']:.0f} s", flush=True)
    for label in labels:
        mine = [f for f in finals if f["exploration"] == label]
        print(f"{label:>12} mean over {len(mine)} seeds: greedy success "
              f"{100 * np.mean([f['greedy_success'] for f in mine]):.1f}%, final error "
              f"{np.mean([f['greedy_final_error'] for f in mine]):.3f} m, training success (last 20%) "
              f"{100 * np.mean([f['train_success_last_20pct'] for f in mine]):.1f}%")
    write_rows(out / "learning_curve.csv", rows)
    write_rows(out / "final.csv", finals)
    plot(rows, labels, out / "learning_curve.png",
         f"flat {args.algo.upper()}, {6 * args.num_segments} DOF, {args.arms} arms, seeds {args.seeds}")
    print(f"wrote {out}/learning_curve.csv, final.csv, learning_curve.png ({time.time() - t0:.0f} s)")
