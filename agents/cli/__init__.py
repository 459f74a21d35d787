"""The ``segarm`` command: its parser, and ``main``; every subcommand runs from its own module here."""

from __future__ import annotations

import argparse
import importlib
import sys


def _integer(minimum: int):
    """An argparse type: an integer >= ``minimum`` (argparse names the option in its error)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


POSITIVE, NON_NEGATIVE = _integer(1), _integer(0)
# agents.experiments.paper.METHODS, named here so that --help imports no torch (a test holds the two equal)
PAPER_METHODS = ("hierarchical", "flat-ppo", "flat-dqn", "mappo", "ippo")


def _setting(text: str) -> tuple[str, object]:
    """An argparse type: ``KEY=VALUE``, the value a Python literal (``0.02``, ``20``, ``True``) or else a string."""
    import ast

    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value


_setting.__name__ = "KEY=VALUE"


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
    t = sub.add_parser("train", help="train a policy (rsl-rl PPO; TensorBoard logs, checkpoints, learning curve)")
    t.add_argument("what", choices=["local", "subgoals", "coordinator", "hierarchical", "flat", "mappo", "ippo"],
                   help="local: the shared segment policy on random sub-goals (rsl-rl PPO); subgoals: the learned "
                        "goal-setter (one network for every N) over the frozen local policy, DAgger of the IK "
                        "teacher, optionally then RL; coordinator: the DQN over IK plans (the previous hierarchy); "
                        "hierarchical: that, then the local policy fine-tuned under the coordinator's plans; flat: "
                        "one PPO policy over all 6N joints; mappo, ippo: one shared segment policy (rsl-rl PPO, its "
                        "segment's features in its base frame) on the global reach reward, no sub-goals, no "
                        "coordinator, with a centralised critic (the arm's state too) or each segment's own")
    t.add_argument("--algo", choices=["ppo", "dqn", "td3", "apg"], default=None,
                   help="flat: rsl-rl PPO (default, --iterations) or DQN over discretised joint steps (--env-steps);"
                        " coordinator: DQN (default, --env-steps) or the continuous PPO variant (--iterations); "
                        "subgoals: td3 (default: continuous displacements, TD3 + BC), ppo (the continuous head, "
                        "on-policy, anchored to its start), apg (the continuous head, analytic policy gradients "
                        "through the kinematic arm: rollouts of 80 env steps) or dqn (a branch per segment and axis "
                        "over discrete displacements, double DQN + DQfD margin)")
    t.add_argument("--start", default=None,
                   help="subgoals: go on from this goal-setter checkpoint (DAgger, or RL alone with --iterations 0; "
                        "a continuous one with --algo dqn: a branching network warm-started from it)")
    t.add_argument("--save-every", type=POSITIVE, default=None, metavar="K",
                   help="subgoals: also write subgoals_at_{arm-steps}.pt every K DAgger rounds (every K env steps "
                        "of RL)")
    t.add_argument("--sizes", type=POSITIVE, nargs="+", default=[4, 8],
                   help="subgoals: the arm sizes it trains on at once (default 4 8)")
    t.add_argument("--mix", nargs="+", choices=["free", "obstacles", "failures"],
                   default=["free", "obstacles", "obstacles", "failures"],
                   help="subgoals: one env per entry and size: free space, one sphere in the way, four stuck joints")
    t.add_argument("--teacher-rounds", type=NON_NEGATIVE, default=10,
                   help="subgoals: DAgger rounds over which the teacher's share of the arms decays to 0 (0: none)")
    t.add_argument("--learning-rate", type=float, default=1e-3, help="subgoals: DAgger's Adam learning rate")
    t.add_argument("--final-learning-rate", type=float, default=None, metavar="LR",
                   help="subgoals: decay DAgger's learning rate to this over the rounds (cosine; default: fixed)")
    t.add_argument("--updates", type=POSITIVE, default=200, help="subgoals: DAgger's gradient steps per round")
    t.add_argument("--teacher-influence", type=float, default=None, metavar="M",
                   help="subgoals: the teacher's clearance influence (m; default 0.125 per segment)")
    t.add_argument("--blind-teacher", action="store_true",
                   help="subgoals: the DAgger teacher ignores the obstacles (plain DLS steps toward the goal; the "
                        "student still observes them): an imitation start that RL must teach to avoid them")
    t.add_argument("--near-weight", type=float, default=4.0,
                   help="subgoals: DAgger's loss weight of decisions within 0.3 m of an obstacle (1: none)")
    t.add_argument("--clearance-weight", type=float, default=0.0,
                   help="subgoals: DAgger's loss weight on sub-goals nearer an obstacle than the teacher's (0: none; "
                        "the DQN head: more margin for the bins that would be nearer)")
    t.add_argument("--barrier-weight", type=float, default=1.0, metavar="W",
                   help="subgoals --algo apg: the weight of the clearance barrier in its cost (default 1)")
    t.add_argument("--horizon", type=POSITIVE, default=80, metavar="T",
                   help="subgoals --algo apg: env steps per differentiable rollout (default 80; 200: whole episodes)")
    t.add_argument("--clearance-within", type=float, default=float("inf"), metavar="M",
                   help="subgoals: the clearance loss counts where the teacher's sub-goal is within M of a surface "
                        "(default inf: everywhere)")
    t.add_argument("--num-envs", type=POSITIVE, default=None,
                   help="arms simulated at once (local 256, coordinator 128, flat, mappo, ippo 512)")
    t.add_argument("--num-segments", type=POSITIVE, default=4)
    t.add_argument("--iterations", type=NON_NEGATIVE, default=None,
                   help="PPO iterations (local, flat, mappo, ippo, coordinator --algo ppo: default 700; each is 32 "
                        "steps of --num-envs arms; hierarchical: PPO in phase 2b, default 0); subgoals: DAgger rounds "
                        "(default 30)")
    t.add_argument("--coordinator", default=None,
                   help="hierarchical: skip phase 2a and fine-tune under this coordinator ('default': the shipped one)")
    t.add_argument("--env-steps", type=NON_NEGATIVE, default=None,
                   help="DQN (coordinator, flat dqn: default 6000), subgoals RL after the imitation (default 0: "
                        "none): batched env steps")
    t.add_argument("--local", default="default",
                   help="coordinator, subgoals: the frozen local policy checkpoint (subgoals with --iterations 0 and "
                        "no --env-steps: the --start goal-setter is written over this local policy, no training)")
    t.add_argument("--agnostic", action="store_true",
                   help="coordinator: N-agnostic input (goal - end effector, end effector, goal): runs on any N")
    t.add_argument("--eps-schedule", choices=["linear", "exponential"], default="linear",
                   help="coordinator: epsilon decay")
    t.add_argument("--subgoal-frame", choices=["base", "world"], default="base",
                   help="coordinator, hierarchical: sub-goals each in its segment's base frame (default) or in the "
                        "world frame")
    t.add_argument("--demonstrations", type=NON_NEGATIVE, default=0,
                   help="DAgger rounds from the IK expert (agents/experts/ik.py); local: before PPO; "
                        "hierarchical: phase 2b, on the states the hierarchy visits (default 6)")
    t.add_argument("--finetune-segments", type=POSITIVE, nargs="+", default=None,
                   help="hierarchical with an N-agnostic coordinator: phase 2b on arms of these sizes at once "
                        "(default: --num-segments)")
    t.add_argument("--seed", type=NON_NEGATIVE, default=0)
    t.add_argument("--log-dir", default=None, help="default: runs/local, runs/coordinator_n{N}, runs/{mappo,ippo}_n{N}")
    t.add_argument("--resume", default=None, help="checkpoint to continue from")
    t.add_argument("--device", default="cpu")
    t.add_argument("--threads", type=NON_NEGATIVE, default=0,
                   help="torch CPU threads (default 0: the cores the last minute's load average leaves free, >= 1)")
    t.add_argument("--env", type=_setting, nargs="+", default=[], metavar="KEY=VALUE",
                   help="local: env settings for training (segmented_arm_env.EnvConfig fields, e.g. hold_penalty=2 "
                        "subgoal_hold=20 goal_tolerance=0.02; defaults: goal_tolerance=0.03, the local task's own)")
    t.add_argument("--ppo", type=_setting, nargs="+", default=[], metavar="KEY=VALUE",
                   help="local: rsl-rl PPO settings (algorithm keys, e.g. num_learning_epochs=5 num_mini_batches=4 "
                        "entropy_coef=0; default: 2 epochs x 8 mini-batches over TRAIN_CFG, agents/train/local.py)")
    t.add_argument("--hold-subgoals", type=float, default=None, metavar="P",
                   help="local: sub-goals like the hold task instead of the random ones (world frame, replanned at "
                        "each decision, --env subgoal_period=K): every segment keeps its tip where it is with "
                        "probability P, else gets a random reachable point (in the base frame with --env "
                        "subgoal_frame=base)")
    t.add_argument("--replay-hard", type=float, default=None, metavar="P",
                   help="local, with --hold-subgoals: prioritised goal replay; each missed random sub-goal (base "
                        "frame, tip still beyond goal_tolerance at the next decision) enters a FIFO buffer of 4096, "
                        "and each random sub-goal is drawn from it with probability P instead of fresh "
                        "(agents/train/local.py HardReplay)")
    t.add_argument("--hold-top", action="store_true",
                   help="local, with --hold-subgoals: the hold task's sub-goals (every segment but the last keeps "
                        "its tip, the last gets a random point)")
    t.add_argument("--demo-loss", type=float, default=0.0, metavar="LR",
                   help="local: PPO with the IK expert's behaviour-cloning term beside it (seed 003's demonstration "
                        "loss, on the states the policy visits), Adam at this learning rate (default 0: none)")
    t.add_argument("--demo-decay", type=float, default=0.99, metavar="D",
                   help="local, with --demo-loss: its learning rate is multiplied by D after each iteration (off "
                        "below 1e-6: PPO alone from then on)")
    t.add_argument("--distribution", choices=["gaussian", "beta"], default="gaussian",
                   help="local: the actor's action distribution (rsl-rl's); beta keeps samples and mean inside the "
                        "action bounds [-1, 1], where the env's clip would hide a Gaussian's excess (default gaussian)")
    t.add_argument("--ship", action="store_true",
                   help="copy the final checkpoint into the package as 'default' (coordinator, hierarchical: for "
                        "this --num-segments, or for every N with an N-agnostic coordinator; flat: PPO, for its N; "
                        "mappo, ippo: as the 'marl' default, any N)")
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
                   help="paper: the methods to run (the hierarchy, the flat baselines, the multi-agent ones)")
    x.add_argument("--equal-wall", action="store_true",
                   help="paper: also run each other method for the hierarchy's wall-clock time (rows method@wall)")
    x.add_argument("--phase2-only", action="store_true",
                   help="paper: do not add the local policy's pre-training cost to the flat methods' budget")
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
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = importlib.import_module(f"{__name__}.{args.command}")
    try:
        return command.run(args)
    except ValueError as exc:  # bad input (a checkpoint, a size, a path): said in one line, exit status 2
        print(f"segarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
