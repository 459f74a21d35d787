"""More segments without retraining: the local policy trained on 4 segments, unchanged, on longer arms.

For every N the DQN coordinator is retrained (its input is N x 3 tips + goal) over the frozen local policy, and
one N-agnostic DQN (trained once, on 8 segments) is evaluated on every N;
the scripted references are measured alongside: the IK-oracle coordinator (full solution, and a 0.3 rad step
toward it) and the geometric one (FABRIK on the tip points, no arm model beyond the segment span).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from segmented_arm_env.bench import markdown_table
from segmented_arm_env.config import make_config

from ..algorithms.dqn import DQNConfig
from ..checkpoints import policy_from_checkpoint
from ..evaluation.batched import evaluate_batched, reach_rollout
from ..experts.fabrik import GeometricCoordinator
from ..experts.ik import IKPlanner
from ..train.coordinator import train

COLUMNS = ["num_segments", "coordinator", "success_rate", "mean_final_error", "mean_steps", "train_wall_s"]


def run(segments=(4, 5, 6, 8, 12, 16), local: str = "default", env_steps: int = 6000, num_arms: int = 256,
        seed: int = 0, out: str | Path = "runs/extend", progress: bool = True, subgoal_frame: str = "base",
        agnostic_on: int = 8) -> list[dict]:
    """Train a coordinator per N, evaluate it and the IK references on held-out seeds; write the results.

    ``subgoal_frame``: how every coordinator hands out its sub-goals (``"base"``: each in its segment's own base
    frame, held there; ``"world"``: world-frame points). ``agnostic_on``: also train one N-agnostic coordinator
    on this N and evaluate it on every N (row ``dqn-agnostic``; 0: skip)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policy = policy_from_checkpoint(local)[0]

    def dqn_config() -> DQNConfig:
        return DQNConfig(num_arms=min(num_arms, 128), env_steps=env_steps, eps_decay=max(1, env_steps // 2),
                         learning_starts=min(1000, env_steps * 4))

    agnostic = None
    if agnostic_on:
        agnostic = train(agnostic_on, local, seed, dqn_config(), log_dir=str(out / "coordinator_any"),
                         progress=progress, agnostic=True, subgoal_frame=subgoal_frame)
    rows = []
    for n in segments:
        trained = train(n, local, seed, dqn_config(), log_dir=str(out / f"coordinator_n{n}"), progress=progress,
                        subgoal_frame=subgoal_frame)
        result = evaluate_batched(trained["checkpoint"], num_arms, seed + 10_000, num_segments=n)
        rows.append(_row(n, "dqn", result, trained["wall_time_s"], trained["checkpoint"]))
        if agnostic is not None:
            result = evaluate_batched(agnostic["checkpoint"], num_arms, seed + 10_000, num_segments=n)
            rows.append(_row(n, "dqn-agnostic", result, agnostic["wall_time_s"], agnostic["checkpoint"]))
        arm = make_config(num_segments=n).arm
        for name, planner in (("ik-oracle", IKPlanner(arm)), ("ik-oracle-step-0.3", IKPlanner(arm, 0.3)),
                              ("geometric-fabrik", GeometricCoordinator(arm))):
            frame = subgoal_frame if isinstance(planner, IKPlanner) else "world"  # FABRIK plans points only
            result = reach_rollout(planner, policy, n, num_arms, seed + 10_000, subgoal_frame=frame)
            rows.append(_row(n, name, result, 0.0, ""))
        if progress:
            print(json.dumps(rows[-5:]))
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
