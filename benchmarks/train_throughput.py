"""PPO training throughput of the local policy: the old rsl-rl update (5 epochs x 4 mini-batches) against the new
default (``agents.train.local.LOCAL_PPO``), back to back in one process, and the bare engine step for the ratio.

    python benchmarks/run.py train_throughput [--arms 256] [--segments 4] [--iterations 4] [--rounds 3] [--threads 2]
                                          [--engine-arms 4096] [--json]

Both runners are built first (``segarm train local``'s env and networks, seed 0, no logs), warmed by one
iteration each, then timed in alternating rounds of ``--iterations`` single iterations (so that a change of the
machine's load hits both alike); the medians over all timed iterations give segment-samples/s (rows x steps per
iteration / seconds per iteration), with rsl-rl's own split into collection and update. The engine rate is
``LocalSegmentsVecEnv.step`` alone (random actions, the same arms, and 4096 arms) in the same process.
Record results in RESULTS.md.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import time

import torch

from agents.train.local import LEGACY_PPO, LOCAL_PPO, make_runner
from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

CONFIGS = {"old (5 epochs x 4 mini-batches)": LEGACY_PPO, "new (LOCAL_PPO)": LOCAL_PPO}


def _timed_runner(num_arms: int, num_segments: int, ppo: dict):
    with contextlib.redirect_stdout(io.StringIO()):  # (rsl-rl prints its models)
        runner, env = make_runner(num_arms, num_segments, seed=0, log_dir=None, ppo=ppo)
    split = []
    log = runner.logger.log

    def record(**kw):  # rsl-rl's own timers of each iteration
        split.append((kw["collect_time"], kw["learn_time"]))
        return log(**kw)

    runner.logger.log = record
    return runner, env, split


def engine_rate(num_arms: int, num_segments: int, steps: int = 50) -> float:
    """Segment-steps/s of ``LocalSegmentsVecEnv.step`` alone (random actions in [-1, 1]; median step)."""
    env = LocalSegmentsVecEnv(num_arms, num_segments=num_segments, seed=0, goal_tolerance=0.03)
    actions = torch.rand(env.num_envs, 6, generator=torch.Generator().manual_seed(0)) * 2 - 1
    times = []
    with torch.inference_mode():
        for _ in range(steps + 5):
            t = time.perf_counter()
            env.step(actions)
            times.append(time.perf_counter() - t)
    return env.num_envs / statistics.median(times[5:])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arms", type=int, default=256)
    p.add_argument("--segments", type=int, default=4)
    p.add_argument("--iterations", type=int, default=4, help="timed iterations per config and round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (segarm train's default: 2)")
    p.add_argument("--engine-arms", type=int, default=4096, help="the bare engine also at this many arms")
    p.add_argument("--also", nargs="*", default=[], metavar="EPOCHSxMINIBATCHES",
                   help="more update configs to time beside the two, e.g. 2x8 3x8")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    configs = dict(CONFIGS)
    for text in args.also:
        epochs, mini_batches = (int(v) for v in text.split("x"))
        configs[text] = {"algorithm": {"num_learning_epochs": epochs, "num_mini_batches": mini_batches}}
    runs = {name: _timed_runner(args.arms, args.segments, ppo) for name, ppo in configs.items()}
    times = {name: [] for name in runs}
    with contextlib.redirect_stdout(io.StringIO()):
        for runner, _, split in runs.values():
            runner.learn(1)  # warm-up
            split.clear()
        for _ in range(args.rounds):
            for name, (runner, _, _) in runs.items():
                for _ in range(args.iterations):
                    t = time.perf_counter()
                    runner.learn(1)
                    times[name].append(time.perf_counter() - t)
    rows = []
    for name, (runner, env, split) in runs.items():
        per_it = runner.cfg["num_steps_per_env"] * env.num_envs
        alg = runner.cfg["algorithm"]
        rows.append({"config": name, "epochs": alg["num_learning_epochs"], "mini_batches": alg["num_mini_batches"],
                     "rows": env.num_envs, "samples_per_iteration": per_it,
                     "s_per_iteration": round(statistics.median(times[name]), 4),
                     "collect_s": round(statistics.median(c for c, _ in split), 4),
                     "update_s": round(statistics.median(u for _, u in split), 4),
                     "segment_samples_per_s": round(per_it / statistics.median(times[name])),
                     "range": [round(per_it / max(times[name])), round(per_it / min(times[name]))]})
    sizes = dict.fromkeys((args.arms, args.engine_arms))
    engine = {f"{b}x{args.segments}": round(engine_rate(b, args.segments)) for b in sizes}
    out = {"threads": args.threads, "timed_iterations": args.rounds * args.iterations, "training": rows,
           "engine_segment_steps_per_s": engine,
           "speedup": round(rows[1]["segment_samples_per_s"] / rows[0]["segment_samples_per_s"], 2)}
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print("| config | epochs x mini-batches | s / iteration | collection s | update s | segment-samples/s (range) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['config']} | {r['epochs']} x {r['mini_batches']} | {r['s_per_iteration']:.3f} | "
              f"{r['collect_s']:.3f} | {r['update_s']:.3f} | {r['segment_samples_per_s']:,} "
              f"({r['range'][0]:,}-{r['range'][1]:,}) |")
    print(f"\nnew / old: {out['speedup']}x; bare engine step (LocalSegmentsVecEnv.step): "
          + ", ".join(f"{k}: {v / 1e6:.2f}M segment-steps/s" for k, v in engine.items())
          + f"; training / engine at {args.arms}x{args.segments}: "
          + f"{rows[1]['segment_samples_per_s'] / engine[f'{args.arms}x{args.segments}']:.3f} (new), "
          + f"{rows[0]['segment_samples_per_s'] / engine[f'{args.arms}x{args.segments}']:.3f} (old)")


if __name__ == "__main__":
    main()
