"""``segarm bench``: the env benchmarks (``segmented_arm_env.bench``) and the PPO training throughput."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import torch

from segmented_arm_env.bench import env_step_markdown, run_env_step, run_vec_step, vec_step_markdown

from ..algorithms.ppo import TRAIN_CFG
from ..curves import write_rows
from ..train.local import train


def bench_training(iterations: int = 10, num_envs: int = 256, num_segments: int = 4, seed: int = 0) -> dict:
    """Segment-samples/s of PPO in ``segarm train local``'s configuration (rsl-rl collection + update, no logs)."""
    with contextlib.redirect_stdout(io.StringIO()):  # (rsl-rl prints its models)
        out = train(num_envs, num_segments, iterations, seed, log_dir=None, progress=False)
    return {"num_arms": num_envs, "num_segments": num_segments, "iterations": iterations,
            "rows": num_envs * num_segments, "steps_per_iteration": TRAIN_CFG["num_steps_per_env"],
            "wall_time_s": round(out["wall_time_s"], 2),
            "segment_samples_per_s": round(out["segment_samples_per_s"])}


def write_bench(env_rows: list[dict], vec_rows: list[dict], training: dict, out: str | Path) -> dict[str, str]:
    """``out``/env_step.csv, vec_step.csv, training.csv, bench.md (the three tables) and bench.png (env step vs the
    bare call; the batched engine's segment-steps/s). Returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: write_rows(out / f"{name}.csv", rows)
             for name, rows in (("env_step", env_rows), ("vec_step", vec_rows), ("training", [training]))}
    paths["md"] = out / "bench.md"
    paths["md"].write_text(f"{env_step_markdown(env_rows)}\n\n{vec_step_markdown(vec_rows)}\n\n{training_line(training)}\n")
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    labels = [f"{r['backend']}\nN={r['num_segments']}" for r in env_rows]
    x = range(len(env_rows))
    a.bar([i - 0.2 for i in x], [r["env_step_us"] for r in env_rows], 0.4, label="env step")
    a.bar([i + 0.2 for i in x], [r["bare_us"] for r in env_rows], 0.4, label="bare call")
    a.set_xticks(list(x), labels, fontsize=8)
    a.set_yscale("log")
    a.set_ylabel("us per step")
    a.legend()
    b.bar(range(len(vec_rows)), [r["segment_steps_per_s"] for r in vec_rows])
    b.set_xticks(range(len(vec_rows)), [f"{r['num_arms']}x{r['num_segments']}" for r in vec_rows], fontsize=8)
    b.set_ylabel(f"segment-steps/s ({vec_rows[0]['device']})")
    b.set_xlabel("arms x segments")
    for ax in (a, b):
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    paths["png"] = out / "bench.png"
    fig.savefig(paths["png"], dpi=100)
    plt.close(fig)
    return {name: str(path) for name, path in paths.items()}


def training_line(training: dict) -> str:
    return (f"PPO training (segarm train local, {training['rows']} rows, {training['iterations']} iterations): "
            f"{training['segment_samples_per_s'] / 1e3:.1f}k segment-samples/s")


def run(args) -> int:
    torch.set_num_threads(1)
    env_rows = run_env_step(steps=60, rounds=3) if args.quick else run_env_step()
    vec_rows = run_vec_step(arms=(256,), segments=(4,)) if args.quick else run_vec_step()
    training = bench_training(iterations=1 if args.quick else 10)
    files = write_bench(env_rows, vec_rows, training, args.out) if args.out else None
    if args.json:
        print(json.dumps({"env_step": env_rows, "vec_step": vec_rows, "training": training,
                          **({"files": files} if files else {})}))
    else:
        print(env_step_markdown(env_rows), vec_step_markdown(vec_rows), "", training_line(training), sep="\n\n")
    return 0
