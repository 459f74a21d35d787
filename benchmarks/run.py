"""The performance benchmarks, one entry point: ``python benchmarks/run.py NAME [ARGS ...]``.

    python benchmarks/run.py --help              # the benchmarks, one line each
    python benchmarks/run.py NAME --help         # a benchmark's own flags
    python benchmarks/run.py env_step --quick    # e.g.

NAME is one of the scripts beside this file (``benchmarks/NAME.py``), run as if called directly with ARGS.
What each measured and the command behind every figure: ``benchmarks/RESULTS.md``. One-off studies are in
``benchmarks/studies/`` (one line each in its ``README.md``) and run by their own path.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = {
    "env_step": "single-env step (PettingZoo, kinematic and MuJoCo) vs the bare Pinocchio FK / mj_step",
    "vec_step": "batched engine: LocalSegmentsVecEnv.step vs the batched FK alone; PPO training throughput",
    "train_throughput": "local PPO training throughput: the default update (2 x 8) vs the old one (5 x 4)",
    "hazard_step": "step cost with 4 obstacles or 4 stuck joints vs free space (single env and batched views)",
    "reset_cost": "step time of the rsl-rl views when some arms reset every step",
    "geometry_compile": "probe: the batched link-obstacle clearances eager vs torch.compile",
    "pixel_step": "the pixels observation: the Gymnasium step with three camera images vs the state step and renders",
}


def usage() -> str:
    width = max(map(len, BENCHMARKS))
    lines = [f"  {name:<{width}}  {what}" for name, what in BENCHMARKS.items()]
    return ("usage: python benchmarks/run.py NAME [ARGS ...]   (python benchmarks/run.py NAME --help: its flags)\n\n"
            "benchmarks:\n" + "\n".join(lines))


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    name, *rest = argv
    if name not in BENCHMARKS:
        print(f"run.py: unknown benchmark {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    path = HERE / f"{name}.py"
    sys.argv = [f"run.py {name}", *rest]
    exec(compile(path.read_text(), str(path), "exec"), {"__name__": "__main__", "__file__": str(path)})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
