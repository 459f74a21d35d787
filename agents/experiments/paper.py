"""The paper's experiment: the hierarchies (a goal-setter over the shared local policy) vs flat learning, and the
multi-agent baselines beside them, each row saying what taught it.

12-, 24- and 48-DOF arms (2, 4, 8 segments), several seeds, an equal budget of arm-steps (one arm advanced one step)
per run, and optionally (``equal_wall``) the other methods again at the DAgger hierarchy's wall-clock time. The rows
(:data:`METHODS`, teachers in :data:`TEACHER`):

- ``reward-only-dqn`` / ``reward-only-apg``: the paper's system from reward alone, the branching DQN goal-setter
  (:mod:`agents.train.goal_setter_dqn`) or the continuous one by analytic policy gradients from a random start
  (:mod:`agents.train.goal_setter_apg`), over the reward-only local policy ``local-ppo-beta`` (PPO alone);
- ``hierarchical``: the goal-setter by DAgger of the obstacle-aware IK planner over the phase-1 local policy of
  ``local`` (default: the shipped one, PPO with IK demonstrations);
- ``flat-dagger``: one flat policy by DAgger of the same planner (:func:`agents.train.flat.train_dagger`): what the
  teacher gives without the hierarchy;
- ``line``: sub-goals on the base-to-goal line over ``local-ppo-beta``, nothing learned at the top (no training:
  its seeds are evaluation seeds);
- ``flat-ppo``, ``flat-dqn``: one policy over all 6N joints, from reward; ``mappo``, ``ippo``: one shared segment
  policy on the arm's global reward, no goal-setter.

The phase-1 local policies are trained once, on 4 (or 8) segments, for every N; by default their cost is added to
the budget of the methods without one (``count_pretraining``; the largest phase 1 among the run's hierarchies), and
every row records its own (``phase1_arm_steps``). Outputs, as in the paper: the success-rate trend during training
(Fig. 5), the moving reward (Fig. 6: minus the mean end-effector distance to the goal), and Table I (final success
and error on held-out goals, mean +- std over seeds). The success trend is measured on held-out goals at a few
checkpoints of every run: the training success of completed episodes is biased upward, since successful episodes
end first.
"""

from __future__ import annotations

import time
from functools import cache, partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from segmented_arm_env.bench import markdown_table

from ..algorithms.dqn import DQNConfig
from ..algorithms.ppo import TRAIN_CFG
from ..checkpoints import load_checkpoint, resolve
from ..curves import read_rows, read_scalars, write_rows
from ..evaluation.batched import evaluate_batched
from ..evaluation.protocols import reach, reach_controller
from ..train import flat, goal_setter_apg, goal_setter_dagger, goal_setter_dqn, marl
from ..train.local import TEACHING

METHODS = ("reward-only-dqn", "reward-only-apg", "hierarchical", "flat-dagger", "line", "flat-ppo", "flat-dqn",
           "mappo", "ippo")
REWARD_ONLY_LOCAL = "local-ppo-beta"  # (PPO alone: the phase 1 of the reward-only rows and of line)
PLANNER = "ClearancePlanner (obstacle-aware DLS IK)"
TEACHER = {"reward-only-dqn": "none", "reward-only-apg": "none", "line": "none (nothing learned at the top)",
           "hierarchical": PLANNER, "flat-dagger": PLANNER,
           **dict.fromkeys(("flat-ppo", "flat-dqn", "mappo", "ippo"), "none")}  # (+ the local policy's: _provenance)
APG = {"num_arms": 48, "horizon": 80, "learning_rate": 1e-3}  # (goal-setter-apg's defaults)
RSL_RL = ("flat-ppo", "mappo", "ippo")  # PPO through rsl-rl: PPO_ENVS arms x num_steps_per_env per iteration
DQN_ARMS, PPO_ENVS, HIER_ARMS, FLAT_DAGGER_STEPS = 128, 512, 64, 60
PPO_STEPS = PPO_ENVS * TRAIN_CFG["num_steps_per_env"]  # arm-steps per rsl-rl iteration
WALL = "@wall"  # the label suffix of a run given the hierarchy's wall-clock time instead of its arm-steps
# each method's TensorBoard tag of the mean distance to the goal (Fig. 6)
_DISTANCE = {"hierarchical": "subgoals/distance_to_goal", "reward-only-apg": "subgoals/distance_to_goal",
             "reward-only-dqn": "goal_setter_dqn/distance_to_goal", "flat-dagger": "flat_dagger/distance_to_goal",
             "flat-dqn": "flat_dqn/distance_to_goal", **dict.fromkeys(RSL_RL, "/distance_to_goal")}


def phase1_local(method: str, local: str = "default") -> str | None:
    """The phase-1 local policy a method's row runs over (None: a method without one)."""
    return {"hierarchical": local, **dict.fromkeys(("reward-only-dqn", "reward-only-apg", "line"),
                                                   REWARD_ONLY_LOCAL)}.get(method)


def pretraining_arm_steps(local: str = "default") -> int:
    """Arm-steps spent on the phase-1 local policy: DAgger rounds x steps, then PPO iterations x steps, x arms."""
    data = load_checkpoint(local)
    info = data["infos"]
    arms = int(info.get("num_envs", 256))  # 256: the shipped recipe (README), older files lack the key
    per_iteration = TRAIN_CFG["num_steps_per_env"] * arms
    if "demonstrations" in info:  # the DAgger rollouts, then the PPO iterations after them (if any)
        return int(info["demonstration_arm_steps"]) + int(info.get("ppo_iterations", 0)) * per_iteration
    return (int(data.get("iter", 0)) + 1) * per_iteration


def run_one(method: str, n: int, seed: int, arm_steps: int, out: Path, local: str = "default",
            eval_arms: int = 256, points: int = 5, progress: bool = False, label: str | None = None
            ) -> tuple[dict, list[dict]]:
    """Train one method on one arm size with one seed; evaluate on held-out goals at ``points`` checkpoints.

    Returns the final result row and the learning-curve rows (held-out success and error vs arm-steps), under the
    method name ``label`` (default: ``method``).
    """
    label = label or method
    log = out / f"{label}_n{n}_s{seed}"
    t0 = time.time()
    dqn_steps = max(1, arm_steps // DQN_ARMS)
    dqn = DQNConfig(num_arms=DQN_ARMS, env_steps=dqn_steps, eps_decay=max(1, dqn_steps // 2),
                    learning_starts=min(1000, arm_steps // 4), eps_end=0.1 if method == "flat-dqn" else 0.05)
    if method == "hierarchical":  # the learned goal-setter, DAgger of the IK teacher over the whole budget
        rounds = max(1, arm_steps // (goal_setter_dagger.ImitationConfig.steps * HIER_ARMS))
        config = goal_setter_dagger.ImitationConfig(rounds=rounds, num_arms=HIER_ARMS, sizes=(n,),
                                                    teacher_rounds=max(1, rounds // 3))
        goal_setter_dagger.imitate(str(resolve(local, "local")), seed, config, str(log), progress,  # (phase-1 policy)
                                   mix=({},), save_every=max(1, rounds // points))
        files, per_step = "subgoals_at_*.pt", 1
        evaluate = partial(evaluate_batched, num_segments=n)
    elif method == "reward-only-dqn":  # (the recipe's settings, on this N alone)
        steps = max(1, arm_steps // goal_setter_dqn.RewardDQNConfig.num_arms)
        config = goal_setter_dqn.RewardDQNConfig(env_steps=steps, sizes=(n,), eval_arms=0,
                                                 log_every=max(1, steps // 50))
        goal_setter_dqn.train(REWARD_ONLY_LOCAL, seed, config, str(log), progress, save_every=max(1, steps // points))
        files, per_step = "subgoals_at_*.pt", 1
        evaluate = partial(evaluate_batched, num_segments=n)
    elif method == "reward-only-apg":  # (from a random start)
        iterations = max(1, arm_steps // (APG["num_arms"] * APG["horizon"]))
        config = goal_setter_apg.APGConfig(iterations=iterations, sizes=(n,), **APG)
        goal_setter_apg.train(None, REWARD_ONLY_LOCAL, seed, config, str(log), progress, mix=({},),
                              save_every=max(1, iterations // points), reward_only=True)
        files, per_step = "subgoals_at_*.pt", 1
        evaluate = partial(evaluate_batched, num_segments=n)
    elif method == "flat-dagger":
        rounds = max(1, arm_steps // (HIER_ARMS * FLAT_DAGGER_STEPS))
        flat.train_dagger(n, seed, HIER_ARMS, rounds, FLAT_DAGGER_STEPS, log_dir=str(log), progress=progress,
                          save_every=max(1, rounds // points))
        files, per_step = "model_*.pt", HIER_ARMS * FLAT_DAGGER_STEPS
        evaluate = evaluate_batched
    elif method == "line":  # nothing to train: the classical sub-goals over the reward-only local policy
        make, cfg, _ = reach_controller("line", n)
        # (episode k of a PettingZoo evaluation plays seed + k: seeds 1000 apart hold disjoint episodes)
        result = reach(make, n, eval_arms, 10_000 + 1_000 * seed, progress=False, **cfg)
        row = {"method": label, "dof": 6 * n, "num_segments": n, "seed": seed, "arm_steps": 0,
               "success_rate": result["success_rate"], "mean_final_error": result["mean_final_error"],
               "wall_time_s": round(time.time() - t0, 1), "log_dir": "", **_provenance(method, local)}
        return row, [{"method": label, "dof": 6 * n, "seed": seed, "arm_steps": 0,
                      "success": result["success_rate"], "final_error": result["mean_final_error"]}]
    elif method in RSL_RL:
        iters = max(1, arm_steps // PPO_STEPS)
        logs = {"log_dir": str(log), "save_interval": max(1, iters // points)}
        if method == "flat-ppo":
            flat.train(PPO_ENVS, n, iters, seed, **logs)
        else:
            marl.train(method, PPO_ENVS, n, iters, seed, progress=False, **logs)
        files, per_step = "model_*.pt", PPO_STEPS
        evaluate = evaluate_batched
    elif method == "flat-dqn":
        flat.train_dqn(n, seed, dqn, log_dir=str(log), progress=progress, save_every=max(1, dqn_steps // points))
        files, per_step = "flat_dqn_*.pt", DQN_ARMS
        evaluate = evaluate_batched
    else:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    wall = time.time() - t0
    checkpoints = sorted(log.glob(files), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    curve = []
    for k, path in enumerate(checkpoints):
        last = k == len(checkpoints) - 1
        result = evaluate(path, eval_arms if last else max(1, eval_arms // 2), seed + 10_000)
        step = int(path.stem.rsplit("_", 1)[1]) + (1 if method in RSL_RL else 0)  # rsl-rl counts from 0
        curve.append({"method": label, "dof": 6 * n, "seed": seed, "arm_steps": step * per_step,
                      "success": result["success_rate"], "final_error": result["mean_final_error"]})
    row = {"method": label, "dof": 6 * n, "num_segments": n, "seed": seed, "arm_steps": arm_steps,
           "success_rate": result["success_rate"], "mean_final_error": result["mean_final_error"],
           "wall_time_s": round(wall, 1), "log_dir": str(log), **_provenance(method, local)}
    return row, curve


PROVENANCE = ("teacher", "phase1_arm_steps")


def _provenance(method: str, local: str) -> dict:
    """A row's teacher (and its local policy's, where one taught it) and its phase 1's arm-steps (0: none)."""
    phase1 = phase1_local(method, local)
    if phase1 is None:
        return {"teacher": TEACHER[method], "phase1_arm_steps": 0}
    taught, steps = _phase1(phase1)
    return {"teacher": f"{TEACHER[method]}; local policy: IK expert" if taught else TEACHER[method],
            "phase1_arm_steps": steps}


@cache
def _phase1(local: str) -> tuple[bool, int]:
    """Whether the IK expert taught the local policy ``local`` (DAgger or a demonstration loss), and its arm-steps
    (read once per file: every row over it asks)."""
    return bool(set(TEACHING) & set(load_checkpoint(local)["infos"])), pretraining_arm_steps(local)


def moving_reward(row: dict) -> list[dict]:
    """The training reward curve of one run (dense reward: minus the mean end-effector distance), on arm-steps."""
    method = row["method"].split(WALL)[0]
    if method not in _DISTANCE:  # (line: nothing trained)
        return []
    series = read_scalars(row["log_dir"], [_DISTANCE[method]])[_DISTANCE[method]]
    per_step = {**dict.fromkeys(RSL_RL, PPO_STEPS), "flat-dqn": DQN_ARMS}.get(method)
    return [{"method": row["method"], "dof": row["dof"], "seed": row["seed"],  # (the hierarchy logs on arm-steps)
             "arm_steps": s if per_step is None else (s + 1) * per_step, "moving_reward": -v} for s, v in series]


def run(segments=(2, 4, 8), seeds=(0, 1, 2), arm_steps: int = 1_000_000, out: str | Path = "runs/paper",
        local: str = "default", count_pretraining: bool = True, methods=METHODS, eval_arms: int = 256,
        progress: bool = True, equal_wall: bool = False) -> list[dict]:
    """Every method on every arm size and seed at ``arm_steps``; with ``equal_wall``, each flat method again with the
    hierarchy's mean wall-clock time at that size (its arm-steps from its own measured rate: rows ``method@wall``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    phase1 = {m: phase1_local(m, local) for m in methods}
    extra = max((pretraining_arm_steps(p) for p in phase1.values() if p), default=0) if count_pretraining else 0
    rows = []
    methods = sorted(methods, key=lambda m: m != "hierarchical")  # (the hierarchy first: its wall time sets the rest)
    jobs = [(m, n, s) for n in segments for m in methods for s in seeds]
    if equal_wall:
        jobs += [(m + WALL, n, s) for n in segments for m in methods if m not in ("hierarchical", "line")
                 for s in seeds]
        jobs.sort(key=lambda j: segments.index(j[1]))
    curves, rewards = [], []
    for label, n, seed in tqdm(jobs, disable=not progress, desc="paper runs"):
        method = label.split(WALL)[0]
        budget = arm_steps + (extra if phase1[method] is None else 0)
        if label != method:  # equal wall-clock: this method's rate (equal-steps run, same seed) x the hierarchy's time
            same = next(r for r in rows if r["method"] == method and r["num_segments"] == n and r["seed"] == seed)
            hier = [r["wall_time_s"] for r in rows if r["method"] == "hierarchical" and r["num_segments"] == n]
            budget = int(same["arm_steps"] / max(same["wall_time_s"], 1e-3) * np.mean(hier))
        row, curve = run_one(method, n, seed, budget, out, local, eval_arms, label=label)
        rows.append(row)
        curves += curve
        rewards += moving_reward(row)
        write(rows, curves, rewards, out)  # (after every run: an interrupted experiment keeps the runs it finished)
    return rows


def merge(sources: list[str | Path], out: str | Path) -> list[dict]:
    """Combine the outputs of earlier :func:`run` calls (split across processes or budgets) into ``out``'s tables and
    figures, training nothing. A later source's runs replace an earlier one's of the same method, DOF and seed."""
    out = Path(out)
    tables: dict[str, dict] = {"paper.csv": {}, "paper_curves.csv": {}, "paper_reward.csv": {}}
    for source in map(Path, sources):
        if not (source / "paper.csv").is_file():
            raise ValueError(f"merge: {source} holds no paper.csv (the output folder of `segarm experiment paper`)")
        read = {name: read_rows(source / name) for name in tables}
        runs = {(r["method"], r["dof"], r["seed"]) for r in read["paper.csv"]}
        for name, kept in tables.items():
            for key in runs:
                kept.pop(key, None)
            for row in read[name]:
                kept.setdefault((row["method"], row["dof"], row["seed"]), []).append(row)

    def order(key: tuple) -> tuple:  # (by DOF, then as run() orders the methods, then seed)
        return key[1], METHODS.index(key[0].split(WALL)[0]), WALL in key[0], key[2]

    rows, curves, rewards = ([r for key in sorted(t, key=order) for r in t[key]] for t in tables.values())
    rows = [r if set(PROVENANCE) <= set(r) else {**r, **_provenance(r["method"].split(WALL)[0], "default")}
            for r in rows]  # (rows written before the teacher column: the method's, over the shipped local policy)
    out.mkdir(parents=True, exist_ok=True)
    write(rows, curves, rewards, out)
    return rows


def table(rows: list[dict]) -> str:
    """Table I: success % and final error, mean +- std over seeds, per method and DOF, with each row's teacher and its
    phase 1's arm-steps (the local policy it runs over; trained once for every N)."""
    lines = []
    for dof in sorted({r["dof"] for r in rows}):
        for method in dict.fromkeys(r["method"] for r in rows):
            sel = [r for r in rows if r["dof"] == dof and r["method"] == method]
            if not sel:
                continue
            s = np.array([r["success_rate"] for r in sel]) * 100
            e = np.array([r["mean_final_error"] for r in sel])
            lines.append([dof, method, sel[0].get("teacher", ""), len(sel), f"{sel[0]['arm_steps']:,}",
                          f"{int(sel[0].get('phase1_arm_steps', 0)):,}", f"{s.mean():.1f} +- {s.std():.1f}",
                          f"{e.mean():.3f} +- {e.std():.3f}", f"{np.mean([r['wall_time_s'] for r in sel]):.0f}"])
    return markdown_table(["DOF", "method", "teacher", "seeds", "arm-steps per run", "phase-1 arm-steps",
                           "success %", "final error", "wall s per run"], lines)


def write(rows: list[dict], curves: list[dict], rewards: list[dict], out: Path) -> None:
    """paper.csv, paper_curves.csv, paper_reward.csv, fig5_success.png, fig6_reward.png, table1.md."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for name, data in (("paper.csv", rows), ("paper_curves.csv", curves), ("paper_reward.csv", rewards)):
        write_rows(out / name, data)
    dofs = sorted({r["dof"] for r in rows})
    for data, key, fname, ylabel, marker in (
            (curves, "success", "fig5_success.png", "success on held-out goals", "o"),
            (rewards, "moving_reward", "fig6_reward.png", "moving reward (-mean distance to goal)", None)):
        fig, axes = plt.subplots(1, len(dofs), figsize=(4.5 * len(dofs), 3.4), squeeze=False)
        first_seed = min((c["seed"] for c in data), default=0)
        for ax, dof in zip(axes[0], dofs, strict=True):
            for method in dict.fromkeys(r["method"] for r in rows):
                for seed in sorted({c["seed"] for c in data}):
                    pts = [(c["arm_steps"], float(c[key])) for c in data
                           if c["method"] == method and c["dof"] == dof and c["seed"] == seed]
                    if pts and marker is None:  # a moving average over (up to) 20 logged points
                        w = min(20, len(pts))
                        ys = np.convolve([y for _, y in pts], np.ones(w) / w, mode="valid")
                        pts = list(zip([x for x, _ in pts][w - 1 :], ys, strict=True))
                    if pts:
                        ax.plot(*zip(*pts, strict=True), color=f"C{METHODS.index(method.split(WALL)[0])}",
                                alpha=0.7, marker=marker, linestyle="--" if WALL in method else "-",
                                label=method if seed == first_seed else None)
            ax.set_title(f"{dof} DOF")
            ax.set_xlabel("arm-steps")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(ylabel)
        if axes[0][0].get_legend_handles_labels()[0]:
            axes[0][0].legend()
        fig.tight_layout()
        fig.savefig(out / fname, dpi=100)
        plt.close(fig)
    (out / "table1.md").write_text(table(rows) + "\n")
