"""The ``segarm`` command: its parser, and ``main``; every subcommand runs from its own module here."""

from __future__ import annotations

import argparse
import importlib
import sys

from .options import NON_NEGATIVE, POSITIVE
from .recipes import add_train_parser

# agents.experiments.paper.METHODS, named here so that --help imports no torch (a test holds the two equal)
PAPER_METHODS = ("reward-only-dqn", "reward-only-apg", "hierarchical", "flat-dagger", "line", "flat-ppo", "flat-dqn",
                 "mappo", "ippo")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="segarm", description="Hyper-redundant segmented arm: envs, agents, benchmarks.")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="rollouts of the shipped hierarchical policy: success table and a GIF")
    d.add_argument("--controller", choices=["hierarchical", "scripted", "avoid"], default="hierarchical",
                   help="hierarchical: the shipped learned goal-setter + local policy; scripted: the classical IK "
                        "reference; avoid: its obstacle-aware variant")
    d.add_argument("--num-segments", type=POSITIVE, default=4)
    d.add_argument("--backend", choices=["kinematic", "mujoco"], default="kinematic")
    d.add_argument("--episodes", type=POSITIVE, default=5)
    d.add_argument("--seed", type=NON_NEGATIVE, default=0)
    d.add_argument("--gif", default="demo.gif", help="output GIF/MP4 path ('' to skip)")
    d.add_argument("--num-obstacles", type=NON_NEGATIVE, default=0,
                   help="random spheres in the way of every episode (observed by the learned hierarchy; the scripted "
                        "reference is blind to them, the avoid reference reads them from the scene)")
    add_train_parser(sub)
    e = sub.add_parser("evaluate", help="evaluate a checkpoint ('default' = shipped) on held-out seeds")
    # 'default' means the shipped local policy for --task local/hold, the shipped hierarchy for --task reach
    e.add_argument("checkpoint", help="a checkpoint file, 'default' for the one shipped in the package, or "
                                      "'scripted' / 'avoid' (--task reach, obstacles, failures) for the classical IK "
                                      "reference and its obstacle-aware variant, 'teacher' / 'blind-teacher' for the "
                                      "learned goal-setter's DAgger teacher (obstacle-aware or blind) over the shipped "
                                      "local policy (or --local)")
    e.add_argument("--task", choices=["local", "reach", "hold", "obstacles", "failures"], default="local",
                   help="local: random sub-goals per segment; hold: move the last sub-goal, hold the others; "
                        "reach: global goals; a hierarchical checkpoint ('default' included), a flat or a MAPPO / IPPO "
                        "one plays every agent (flat, MAPPO / IPPO: on their training episode length), "
                        "a local one runs under the IK-oracle coordinator; obstacles: reach past --num-obstacles "
                        "spheres in the way (observed by a learned goal-setter, blind otherwise; success = no "
                        "collision; adds collision_rate and observes_obstacles); failures: "
                        "reach with --joint-failures stuck joints (unobserved)")
    e.add_argument("--num-obstacles", type=POSITIVE, default=1, help="obstacles: random spheres per episode")
    e.add_argument("--joint-failures", type=POSITIVE, default=4, help="failures: stuck joints per episode")
    e.add_argument("--num-segments", type=POSITIVE, default=4)
    e.add_argument("--episodes", type=POSITIVE, default=100)
    e.add_argument("--seed", type=NON_NEGATIVE, default=1000)
    e.add_argument("--backend", choices=["kinematic", "mujoco"], default="kinematic",
                   help="the env's physics (the shipped policies were trained on the kinematic backend)")
    e.add_argument("--vec-steps", type=NON_NEGATIVE, default=0,
                   help="also evaluate this many batched steps (local task)")
    e.add_argument("--local", default=None, metavar="CKPT",
                   help="reach, obstacles, failures: this local-policy checkpoint drives the segments of the "
                        "hierarchical one in place of the local policy it embeds")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--out", default=None, metavar="DIR",
                   help="also write the episodes (evaluate.csv), the result (evaluate.md) and a plot of the final "
                        "errors (evaluate.png) here (default: runs/evaluate/CHECKPOINT_TASK_nN_seedS; '' for none); "
                        "the JSON adds their paths as 'files'")
    r = sub.add_parser("render", help="a GIF/MP4 of one reach episode (goal and sub-goal markers drawn)")
    r.add_argument("checkpoint", nargs="?", default="default",
                   help="'default' (the shipped hierarchy), 'scripted' (the classical IK reference), or a "
                        "hierarchical, flat, MAPPO / IPPO or local checkpoint file (a local one under the IK-oracle "
                        "coordinator)")
    r.add_argument("--num-segments", type=POSITIVE, default=4)
    r.add_argument("--backend", choices=["kinematic", "mujoco"], default="kinematic")
    r.add_argument("--seed", type=NON_NEGATIVE, default=0, help="the episode's seed (goal and start pose)")
    r.add_argument("--out", default="rollout.gif", help="output path: .gif, or .mp4 (needs imageio-ffmpeg)")
    r.add_argument("--fps", type=POSITIVE, default=25)
    r.add_argument("--width", type=POSITIVE, default=480)
    r.add_argument("--height", type=POSITIVE, default=480)
    x = sub.add_parser("experiment", help="reproduce a claim; writes CSV, PNG and a markdown table")
    x.add_argument("which", choices=["paper", "extend"],
                   help="paper: hierarchy vs flat PPO, flat DQN, MAPPO and IPPO on 12/24/48 DOF (Fig. 5, Fig. 6, "
                        "Table I); "
                        "extend: the 4-segment local policy, unchanged, on longer arms (one learned goal-setter, "
                        "trained on at most 8 segments)")
    x.add_argument("--segments", type=POSITIVE, nargs="+", default=None,
                   help="arm sizes (paper: 2 4 8; extend: 4 5 6 8 12 16)")
    x.add_argument("--seeds", type=NON_NEGATIVE, nargs="+", default=[0, 1, 2], help="paper: training seeds")
    x.add_argument("--arm-steps", type=POSITIVE, default=1_000_000,
                   help="paper: training budget per run (arm-steps; phase 2 for the hierarchy)")
    x.add_argument("--methods", nargs="+", choices=PAPER_METHODS, default=list(PAPER_METHODS),
                   help="paper: the methods to run (the hierarchies, reward-only and taught, line, flat DAgger, the "
                        "flat baselines, the multi-agent ones)")
    x.add_argument("--equal-wall", action="store_true",
                   help="paper: also run each other method for the hierarchy's wall-clock time (rows method@wall)")
    x.add_argument("--phase2-only", action="store_true",
                   help="paper: do not add the local policies' pre-training cost to the budget of the methods without "
                        "one")
    x.add_argument("--merge", nargs="+", metavar="DIR", default=None,
                   help="paper: train nothing; combine these earlier output folders into --out's tables and figures "
                        "(a later folder's runs replace an earlier one's of the same method, DOF and seed)")
    x.add_argument("--local", default="default", help="the frozen local policy checkpoint")
    x.add_argument("--env-steps", type=NON_NEGATIVE, default=0,
                   help="extend: RL steps after the goal-setter's imitation (batched; default 0: none; adds rows "
                        "learned-rl)")
    x.add_argument("--rounds", type=POSITIVE, default=20, help="extend: the goal-setter's DAgger rounds")
    x.add_argument("--train-on", type=POSITIVE, nargs="+", default=[4, 8],
                   help="extend: the arm sizes the goal-setter trains on (at most 8 in the recorded run)")
    x.add_argument("--episodes", type=POSITIVE, default=256, help="held-out evaluation episodes per run")
    x.add_argument("--seed", type=NON_NEGATIVE, default=0, help="extend: training seed")
    x.add_argument("--out", default=None, help="output folder (default runs/paper, runs/extend)")
    x.add_argument("--threads", type=POSITIVE, default=2, help="torch CPU threads")
    x.add_argument("--agnostic-on", type=NON_NEGATIVE, default=0,
                   help="extend: also train the previous hierarchy's N-agnostic DQN over IK plans on this many "
                        "segments (0: skip it, the default)")
    x.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    b = sub.add_parser("bench", help="env step vs the bare Pinocchio / MuJoCo call; batched engine throughput")
    b.add_argument("--json", action="store_true", help="print one JSON object {env_step: [...], vec_step: [...]}")
    b.add_argument("--quick", action="store_true", help="fewer rounds (smoke run)")
    b.add_argument("--out", default="runs/bench", metavar="DIR",
                   help="also write the tables as CSV and markdown (bench.md) and a plot (bench.png) here ('' for "
                        "none); the JSON adds their paths as 'files'")
    m = sub.add_parser("models", help="the checkpoints this package ships and names: a table (or --json)")
    m.add_argument("--json", action="store_true", help="print the records as one JSON list")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = importlib.import_module(f"{__name__}.{args.command}")
    try:
        return command.run(args)
    except ValueError as exc:  # bad input (a checkpoint, a size, a path): said in one line, exit status 2
        print(f"segarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
