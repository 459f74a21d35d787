"""More segments without retraining: the local policy trained on 4 segments, unchanged, on longer arms.

One learned goal-setter (:mod:`agents.train.goal_setter_dagger`: DAgger of the IK teacher, then RL by
:mod:`agents.train.goal_setter_rl`) is trained once, on arms of at most 8 segments, over the frozen local policy, and
evaluated on every N; the scripted references are measured alongside: the IK-oracle coordinator (full solution, and a
0.3 rad step toward it) and the geometric one (FABRIK on the tip points, no arm model beyond the segment span).
Optionally (``agnostic_on``) the previous hierarchy's N-agnostic DQN over IK plans too.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from segmented_arm_env.bench import markdown_table
from segmented_arm_env.config import make_config

from ..algorithms.dqn import DQNConfig
from ..checkpoints import policy_from_checkpoint, resolve
from ..evaluation.batched import evaluate_batched, reach_rollout
from ..experts.fabrik import GeometricGoalSetter
from ..experts.ik import IKPlanner
from ..train import goal_setter_dagger, goal_setter_rl, ik_step_dqn

COLUMNS = ["num_segments", "coordinator", "success_rate", "mean_final_error", "mean_steps", "train_wall_s"]


def run(segments=(4, 5, 6, 8, 12, 16), local: str = "default", env_steps: int = 0, num_arms: int = 256,
        seed: int = 0, out: str | Path = "runs/extend", progress: bool = True, train_on: tuple[int, ...] = (4, 8),
        rounds: int = 20, agnostic_on: int = 0) -> list[dict]:
    """Train the goal-setter once (``rounds`` DAgger rounds: row ``learned``; then ``env_steps`` RL steps, if any:
    row ``learned-rl``; on arms of ``train_on`` segments), evaluate it and the IK references on every N on held-out
    seeds; write the results. ``local``: the
    frozen local policy checkpoint (``"default"``: the shipped phase-1 one, trained on 4 segments)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    local = str(resolve(local, "local"))
    policy = policy_from_checkpoint(local)[0]
    free = ({},)
    config = goal_setter_dagger.ImitationConfig(rounds=rounds, sizes=tuple(train_on))
    imitation = goal_setter_dagger.imitate(local, seed, config, str(out / "subgoals"), progress, mix=free)
    learned = [("learned", imitation)]
    if env_steps:
        rl = goal_setter_rl.reinforce(imitation["checkpoint"], local, seed, goal_setter_rl.RLConfig(
            env_steps=env_steps, sizes=tuple(train_on)), str(out / "subgoals"), progress, mix=free)
        rl["wall_time_s"] += imitation["wall_time_s"]
        learned.append(("learned-rl", rl))
    agnostic = None
    if agnostic_on:
        cfg = DQNConfig(num_arms=min(num_arms, 128), env_steps=6000, eps_decay=3000, learning_starts=1000)
        agnostic = ik_step_dqn.train(agnostic_on, local, seed, cfg, log_dir=str(out / "coordinator_any"),
                                     progress=progress, agnostic=True)
    rows = []
    for n in segments:
        for name, trained in learned:
            result = goal_setter_dagger.evaluate(trained["net"], n, num_arms, seed + 10_000, policy=policy)
            rows.append(_row(n, name, result, trained["wall_time_s"], trained["checkpoint"]))
        if agnostic is not None:
            result = evaluate_batched(agnostic["checkpoint"], num_arms, seed + 10_000, num_segments=n)
            rows.append(_row(n, "dqn-ik-agnostic", result, agnostic["wall_time_s"], agnostic["checkpoint"]))
        arm = make_config(num_segments=n).arm
        for name, planner in (("ik-oracle", IKPlanner(arm)), ("ik-oracle-step-0.3", IKPlanner(arm, 0.3)),
                              ("geometric-fabrik", GeometricGoalSetter(arm))):
            frame = "base" if isinstance(planner, IKPlanner) else "world"  # FABRIK plans points only
            result = reach_rollout(planner, policy, n, num_arms, seed + 10_000, subgoal_frame=frame)
            rows.append(_row(n, name, result, 0.0, ""))
        if progress:
            print(json.dumps(rows[-len(learned) - 3:]))
    write(rows, out)
    return rows


def _row(n: int, name: str, result: dict, wall: float, checkpoint: str) -> dict:
    return {"num_segments": n, "coordinator": name, "success_rate": result["success_rate"],
            "mean_final_error": result["mean_final_error"], "mean_steps": result["mean_steps"],
            "train_wall_s": round(wall, 1), "checkpoint": checkpoint}


def write(rows: list[dict], out: Path) -> None:
    """extend.csv, extend.png (success vs N per coordinator) and extend.md."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with (out / "extend.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*COLUMNS, "checkpoint"])
        w.writeheader()
        w.writerows(rows)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name in dict.fromkeys(r["coordinator"] for r in rows):
        pts = [(r["num_segments"], r["success_rate"]) for r in rows if r["coordinator"] == name]
        ax.plot(*zip(*pts, strict=True), marker="o", label=name)
    ax.set_xlabel("segments (local policy trained on 4, unchanged)")
    ax.set_ylabel("reach success")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "extend.png", dpi=100)
    plt.close(fig)
    table = markdown_table(COLUMNS, [[r["num_segments"], r["coordinator"], f"{100 * r['success_rate']:.1f}%",
                                      f"{r['mean_final_error']:.3f}", f"{r['mean_steps']:.0f}", r["train_wall_s"]]
                                     for r in rows])
    (out / "extend.md").write_text(table + "\n")


__all__ = ["run", "write"]
