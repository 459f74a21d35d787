"""The references on obstacles and joint failures: the shipped hierarchy and the scripted IK reference as they are
(blind to obstacles and failures) and the obstacle-aware scripted reference, on the same held-out episodes.

    python benchmarks/studies/hazard_references.py [--segments 4 8 16] [--episodes 500] [--seed 5000] [--out DIR]
        [--controllers default scripted avoid]

Each row is ``segarm evaluate {default,scripted,avoid} --task obstacles --num-obstacles K`` or ``--task failures
--joint-failures K`` (K = 1, 3 obstacles; 2, 6 stuck joints); the obstacle-free IK reach success under each
obstacle scene (can the classical reference reach the goal at all without collision?) is the ``avoid`` row.
Writes ``hazards.csv`` and ``hazards.md`` to ``--out`` (default ``benchmarks/hazards``).
"""

import argparse
import csv
import time
from pathlib import Path

from agents.evaluation.protocols import hazard_reach, reach_controller
from segmented_arm_env.bench import markdown_table

CONTROLLERS = ("default", "scripted", "avoid")
SCENES = (("obstacles", {"num_obstacles": 1}), ("obstacles", {"num_obstacles": 3}),
          ("failures", {"joint_failures": 2}), ("failures", {"joint_failures": 6}))

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, nargs="+", default=[4, 8, 16])
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=5000)
    p.add_argument("--out", default="benchmarks/hazards")
    p.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in args.segments:
        for task, hazard in SCENES:
            for checkpoint in args.controllers:
                make, env_cfg, info = reach_controller(checkpoint, n)
                t0 = time.time()
                r = hazard_reach(make, n, args.episodes, task, args.seed, progress=False, **hazard, **env_cfg)
                rows.append({"num_segments": n, "task": task, **hazard, "controller": checkpoint,
                             "success_rate": r["success_rate"], "collision_rate": r.get("collision_rate", ""),
                             "mean_final_error": r["mean_final_error"], "episodes": r["episodes"],
                             "seed": args.seed, "wall_s": round(time.time() - t0, 1)})
                print(rows[-1], flush=True)
                with (out / "hazards.csv").open("w", newline="") as f:
                    w = csv.DictWriter(f, fieldnames=list({k: None for r in rows for k in r}))
                    w.writeheader()
                    w.writerows(rows)
    table = markdown_table(
        ["N", "task", "obstacles / stuck joints", "controller", "success", "collisions", "episodes"],
        [[r["num_segments"], r["task"], r.get("num_obstacles", r.get("joint_failures")), r["controller"],
          f"{100 * r['success_rate']:.1f}%", "" if r["collision_rate"] == "" else f"{100 * r['collision_rate']:.1f}%",
          r["episodes"]] for r in rows])
    command = (f"python benchmarks/studies/hazard_references.py --segments {' '.join(map(str, args.segments))} "
               f"--episodes {args.episodes} --seed {args.seed}"
               + ("" if args.controllers == list(CONTROLLERS) else f" --controllers {' '.join(args.controllers)}"))
    (out / "hazards.md").write_text(f"{command}\n\n{table}\n")
    print(table)
