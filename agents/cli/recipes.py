"""``segarm train RECIPE``: one config dataclass per training recipe; its fields are the recipe's options.

Each recipe's parser is generated from its dataclass (:func:`~agents.cli.options.add_options`), so that
``segarm train RECIPE --help`` lists that recipe's options alone and an option of another recipe is an error that
names it. The recipes run in :mod:`agents.cli.train`; nothing here imports torch.
"""

from __future__ import annotations

import argparse
import inspect
from dataclasses import dataclass, fields
from typing import ClassVar, Literal

from .options import NON_NEGATIVE, NON_NEGATIVE_FLOAT, POSITIVE, add_options, flag, option, setting

Mix = Literal["free", "obstacles", "obstacles2", "obstacles3", "failures"]  # agents.train.goal_setter_dagger.TASKS
MIX_HELP = ("one env per entry and size: free space, one sphere in the way (obstacles2 / obstacles3: two / three), "
            "four stuck joints")


@dataclass
class Recipe:
    """The options of every recipe."""

    what: ClassVar[str]  # the recipe's name: segarm train WHAT
    aliases: ClassVar[tuple[str, ...]] = ()  # older names that still run it
    num_segments: int = option(4, "the arm's segments (the held-out evaluation's, and the training arm's where the "
                                  "recipe trains on one size)", type=POSITIVE)
    seed: int = option(0, "training seed (the held-out evaluation: seed + 10000)", type=NON_NEGATIVE)
    log_dir: str | None = option(None, "TensorBoard logs, checkpoints and the learning curve")
    threads: int = option(0, "torch CPU threads (default 0: the cores the last minute's load average leaves free, "
                             ">= 1)", type=NON_NEGATIVE)
    ship: bool = option(False, "copy the final checkpoint into the package as its 'default'")


@dataclass
class Local(Recipe):
    """The shared segment policy on random sub-goals (rsl-rl PPO; torchrun: several GPUs).

    Phase 1 of the hierarchy: one policy for every segment, each in its base frame, optionally cloned from the IK
    expert first (--demonstrations) or trained beside it (--demo-loss)."""

    what: ClassVar[str] = "local"
    log_dir: str | None = option("runs/local", "TensorBoard logs, checkpoints and the learning curve")
    ship: bool = option(False, "copy the final checkpoint into the package as the 'default' local policy")
    num_envs: int = option(256, "arms simulated at once", type=POSITIVE)
    iterations: int = option(700, "PPO iterations, each 32 steps of --num-envs arms (0: none)", type=NON_NEGATIVE)
    demonstrations: int = option(0, "DAgger rounds from the IK expert (agents/experts/ik.py) before PPO",
                                 type=NON_NEGATIVE)
    resume: str | None = option(None, "checkpoint to continue from")
    device: str = option("cpu", "torch device (torchrun: cuda, one GPU per process)")
    env: list[tuple[str, object]] = option([], "env settings for training (segmented_arm_env.EnvConfig fields, "
                                               "e.g. hold_penalty=2 subgoal_hold=20 goal_tolerance=0.02; defaults: "
                                               "goal_tolerance=0.03, the local task's own)",
                                           type=setting, metavar="KEY=VALUE")
    ppo: list[tuple[str, object]] = option([], "rsl-rl PPO settings (algorithm keys, e.g. num_learning_epochs=5 "
                                               "num_mini_batches=4 entropy_coef=0; default: 2 epochs x 8 mini-batches "
                                               "over TRAIN_CFG, agents/train/local.py)",
                                           type=setting, metavar="KEY=VALUE")
    hold_subgoals: float | None = option(None, "sub-goals like the hold task instead of the random ones (world "
                                               "frame, replanned at each decision, --env subgoal_period=K): every "
                                               "segment keeps its tip where it is with probability P, else gets a "
                                               "random reachable point (in the base frame with --env "
                                               "subgoal_frame=base)", metavar="P")
    replay_hard: float | None = option(None, "with --hold-subgoals: prioritised goal replay; each missed random "
                                             "sub-goal (base frame, tip still beyond goal_tolerance at the next "
                                             "decision) enters a FIFO buffer of 4096, and each random sub-goal is "
                                             "drawn from it with probability P instead of fresh "
                                             "(agents/train/local.py HardReplay)", metavar="P")
    hold_top: bool = option(False, "with --hold-subgoals: the hold task's sub-goals (every segment but the last "
                                   "keeps its tip, the last gets a random point)")
    demo_loss: float = option(0.0, "PPO with the IK expert's behaviour-cloning term beside it (seed 003's "
                                   "demonstration loss, on the states the policy visits), Adam at this learning rate "
                                   "(default 0: none)", metavar="LR")
    demo_decay: float = option(0.99, "with --demo-loss: its learning rate is multiplied by D after each iteration "
                                     "(off below 1e-6: PPO alone from then on)", metavar="D")
    distribution: Literal["gaussian", "beta"] = option(
        "gaussian", "the actor's action distribution (rsl-rl's); beta keeps samples and mean inside the action "
                    "bounds [-1, 1], where the env's clip would hide a Gaussian's excess")


@dataclass
class GoalSetter(Recipe):
    """The learned goal-setter (one network for every N) over the frozen local policy.

    DAgger of the clearance IK teacher (--iterations rounds, from --start if given), then optionally RL
    (--env-steps): --algo td3 (continuous displacements, TD3 + BC), ppo (the continuous head, on-policy, anchored to
    its start), apg (the continuous head, analytic policy gradients through the kinematic arm) or dqn (a branch per
    segment and axis over discrete displacements, double DQN + DQfD margin)."""

    what: ClassVar[str] = "goal-setter"
    aliases: ClassVar[tuple[str, ...]] = ("subgoals",)
    num_segments: int = option(4, "the arm size of the held-out evaluation (training: --sizes)", type=POSITIVE)
    log_dir: str | None = option("runs/subgoals", "TensorBoard logs, checkpoints and the learning curve")
    ship: bool = option(False, "copy the final checkpoint into the package as the 'default' hierarchy (any N)")
    algo: Literal["td3", "ppo", "dqn", "apg"] = option("td3", "the goal-setter's head and its RL after the "
                                                              "imitation (above)")
    start: str | None = option(None, "go on from this goal-setter checkpoint (DAgger, or RL alone with "
                                     "--iterations 0; a continuous one with --algo dqn: a branching network "
                                     "warm-started from it)")
    save_every: int | None = option(None, "also write subgoals_at_{arm-steps}.pt every K DAgger rounds (every K env "
                                          "steps of RL)", type=POSITIVE, metavar="K")
    sizes: list[int] = option([4, 8], "the arm sizes it trains on at once", type=POSITIVE)
    mix: list[Mix] = option(
        ["free", "obstacles", "obstacles", "failures"],
        MIX_HELP)
    num_envs: int = option(64, "arms per env simulated at once", type=POSITIVE)
    iterations: int = option(30, "DAgger rounds (0: none; then --start is where RL starts)", type=NON_NEGATIVE)
    env_steps: int = option(0, "RL after the imitation: batched env steps (default 0: none)", type=NON_NEGATIVE)
    local: str = option("default", "the frozen local policy checkpoint (default: the shipped one; with --iterations 0 "
                                   "and no --env-steps: the --start goal-setter is written over this local policy, "
                                   "no training)")
    teacher_rounds: int = option(10, "DAgger rounds over which the teacher's share of the arms decays to 0 (0: none)",
                                 type=NON_NEGATIVE)
    learning_rate: float = option(1e-3, "DAgger's Adam learning rate")
    final_learning_rate: float | None = option(None, "decay DAgger's learning rate to this over the rounds (cosine; "
                                                     "default: fixed)", metavar="LR")
    updates: int = option(200, "DAgger's gradient steps per round", type=POSITIVE)
    teacher_influence: float | None = option(None, "the teacher's clearance influence (m; default 0.125 per "
                                                   "segment)", metavar="M")
    blind_teacher: bool = option(False, "the DAgger teacher ignores the obstacles (plain DLS steps toward the goal; "
                                        "the student still observes them): an imitation start that RL must teach "
                                        "to avoid them")
    near_weight: float = option(4.0, "DAgger's loss weight of decisions within 0.3 m of an obstacle (1: none)")
    clearance_weight: float = option(0.0, "DAgger's loss weight on sub-goals nearer an obstacle than the teacher's "
                                          "(default 0: none; the DQN head: more margin for the bins that would be "
                                          "nearer)")
    clearance_within: float = option(float("inf"), "the clearance loss counts where the teacher's sub-goal is within "
                                                   "M of a surface (default inf: everywhere)", metavar="M")
    barrier_weight: float = option(1.0, "--algo apg: the weight of the clearance barrier in its cost", metavar="W")
    horizon: int = option(80, "--algo apg: env steps per differentiable rollout (200: whole episodes)",
                          type=POSITIVE, metavar="T")


@dataclass
class GoalSetterDQN(Recipe):
    """The paper's DQN goal-setter from reward alone (no planner, IK, expert or demonstration in any phase).

    A branching dueling double DQN on decisions (one transition per decision window, discount gamma^k, returns in
    [-1, 0]) with hindsight goals, over the frozen reward-only local policy (agents/train/goal_setter_dqn.py);
    --start goes on from one it wrote (a curriculum over --sizes)."""

    what: ClassVar[str] = "goal-setter-dqn"
    num_segments: int = option(2, "the arm size of the held-out evaluation (training: --sizes)", type=POSITIVE)
    log_dir: str | None = option("runs/goal_setter_dqn", "TensorBoard logs, checkpoints and the learning curve")
    ship: bool = option(False, "copy the final checkpoint into the package as the 'default' hierarchy (any N)")
    start: str | None = option(None, "go on from this reward-only DQN goal-setter (its own teacher must be none)")
    sizes: list[int] = option([2], "the arm sizes it trains on at once", type=POSITIVE)
    mix: list[Mix] = option(
        ["free"], MIX_HELP)
    num_envs: int = option(128, "arms per env simulated at once", type=POSITIVE)
    env_steps: int = option(8000, "batched env steps of every env", type=POSITIVE)
    local: str = option("local-ppo-beta", "the frozen local policy (default: the reward-only one)")
    her: int = option(4, "hindsight goals per transition (HER's future strategy; 0: none)", type=NON_NEGATIVE)
    eps_start: float = option(0.3, "per-branch epsilon at the start (linear decay over the first half)")
    eval_arms: int = option(64, "arms per size of the held-out check at each logged row (0: none)",
                            type=NON_NEGATIVE)
    n_step: int = option(1, "decision windows per transition: n-step returns (1: one-step TD targets)",
                         type=POSITIVE, metavar="N")


@dataclass
class GoalSetterAPG(Recipe):
    """The continuous goal-setter from reward alone (no planner, IK, expert or demonstration in any phase).

    Analytic policy gradients from a random start: the return of each rollout through the differentiable kinematic
    arm and the frozen reward-only local policy, ascended in the goal-setter's parameters
    (agents/train/goal_setter_apg.py); --start goes on from one it wrote (a curriculum over --sizes)."""

    what: ClassVar[str] = "goal-setter-apg"
    num_segments: int = option(4, "the arm size of the held-out evaluation (training: --sizes)", type=POSITIVE)
    log_dir: str | None = option("runs/goal_setter_apg", "TensorBoard logs, checkpoints and the learning curve")
    ship: bool = option(False, "copy the final checkpoint into the package as the 'default' hierarchy (any N)")
    start: str | None = option(None, "go on from this reward-only continuous goal-setter (its own teacher must be "
                                     "none; default: a random start)")
    sizes: list[int] = option([2, 4, 8], "the arm sizes it trains on at once", type=POSITIVE)
    mix: list[Mix] = option(
        ["free"], MIX_HELP)
    num_envs: int = option(48, "arms per env; fresh episodes every iteration", type=POSITIVE)
    iterations: int = option(600, "gradient steps, each on one rollout of every env", type=POSITIVE)
    horizon: int = option(80, "env steps per differentiable rollout (200: whole episodes)", type=POSITIVE,
                          metavar="T")
    learning_rate: float = option(1e-3, "Adam's learning rate")
    barrier_weight: float = option(1.0, "the weight of the clearance barrier (spheres) in its cost", metavar="W")
    local: str = option("local-ppo-beta", "the frozen local policy (default: the reward-only one)")


@dataclass
class LocalFinetune(Recipe):
    """Phase 2b from reward alone: the local policy of a learned goal-setter's hierarchy trained on by PPO under that
    goal-setter's sub-goals (frozen), on the reach task; no demonstrations, no expert.

    The result pairs the goal-setter with the new local policy (agents/train/finetune.py:
    finetune_under_goal_setter); the held-out check is on --num-segments."""

    what: ClassVar[str] = "local-finetune"
    num_segments: int = option(8, "the training arm's segments (and the held-out evaluation's)", type=POSITIVE)
    log_dir: str | None = option("runs/local_finetune", "TensorBoard logs, checkpoints and the learning curve")
    ship: bool = option(False, "copy the resulting hierarchy into the package as the 'default' hierarchy (any N)")
    start: str = option("reward-only", "the goal-setter whose hierarchy's local policy trains on (a file or a "
                                       "shipped name)")
    num_envs: int = option(128, "arms simulated at once", type=POSITIVE)
    iterations: int = option(100, "PPO iterations, each 32 steps of --num-envs arms", type=POSITIVE)
    critic_warmup: int = option(20, "PPO iterations with the actor frozen first (the critic learns these sub-goals)",
                                type=NON_NEGATIVE)


@dataclass
class IKStepDQN(Recipe):
    """The DQN that picks an IK step size, over the frozen local policy (the previous hierarchy).

    Its plans are whole-chain IK steps toward the goal; the DQN picks each decision's step size (--algo dqn,
    --env-steps) or a continuous PPO variant picks it (--algo ppo, --iterations; torchrun: several GPUs)."""

    what: ClassVar[str] = "ik-step-dqn"
    aliases: ClassVar[tuple[str, ...]] = ("coordinator",)
    log_dir: str | None = option(None, "TensorBoard logs, checkpoints and the learning curve (default "
                                       "runs/coordinator_n{N}; --algo ppo: runs/coordinator_ppo_n{N})")
    ship: bool = option(False, "--algo dqn: copy the final checkpoint into the package as the 'default' hierarchy "
                               "for this --num-segments (for every N with --agnostic)")
    algo: Literal["dqn", "ppo"] = option("dqn", "DQN over discrete step sizes (--env-steps) or the continuous PPO "
                                                "variant (--iterations)")
    num_envs: int = option(128, "arms simulated at once", type=POSITIVE)
    env_steps: int = option(6000, "--algo dqn: batched env steps", type=NON_NEGATIVE)
    iterations: int = option(700, "--algo ppo: PPO iterations, each 32 steps of --num-envs arms (0: the default)",
                             type=NON_NEGATIVE)
    eps_schedule: Literal["linear", "exponential"] = option("linear", "--algo dqn: epsilon decay")
    local: str = option("default", "the frozen local policy checkpoint (default: the shipped one)")
    agnostic: bool = option(False, "--algo dqn: N-agnostic input (goal - end effector, end effector, goal): runs on "
                                   "any N")
    subgoal_frame: Literal["base", "world"] = option("base", "--algo dqn: sub-goals each in its segment's base frame "
                                                             "or in the world frame")
    resume: str | None = option(None, "--algo dqn: checkpoint to continue from")
    device: str = option("cpu", "torch device: torchrun (--algo ppo) needs cuda, one GPU per process")


@dataclass
class IKStepFinetune(Recipe):
    """The IK-step DQN (phase 2a), then the local policy fine-tuned under its plans (2b).

    Phase 2a trains the DQN that picks an IK step size over the frozen local policy (as ik-step-dqn), unless
    --coordinator gives one; phase 2b fine-tunes the local policy on the states that hierarchy visits: DAgger of the
    IK expert (--demonstrations) and PPO (--iterations)."""

    what: ClassVar[str] = "ik-step-finetune"
    aliases: ClassVar[tuple[str, ...]] = ("hierarchical",)
    log_dir: str | None = option(None, "TensorBoard logs, checkpoints and the learning curve (default "
                                       "runs/hierarchical_n{N})")
    ship: bool = option(False, "copy the final checkpoint into the package as the 'default' hierarchy for this "
                               "--num-segments (for every N with an N-agnostic DQN)")
    coordinator: str | None = option(None, "skip phase 2a and fine-tune under this IK-step DQN checkpoint "
                                           "('default': the shipped one)")
    local: str = option("default", "the local policy checkpoint: frozen in phase 2a, fine-tuned in 2b (default: the "
                                   "shipped one)")
    num_envs: int | None = option(None, "arms simulated at once (default: 128 in phase 2a, 64 in 2b)", type=POSITIVE)
    env_steps: int = option(6000, "phase 2a: the DQN's batched env steps", type=NON_NEGATIVE)
    eps_schedule: Literal["linear", "exponential"] = option("linear", "phase 2a: epsilon decay")
    agnostic: bool = option(False, "phase 2a: N-agnostic input (goal - end effector, end effector, goal): runs on "
                                   "any N")
    subgoal_frame: Literal["base", "world"] = option("base", "phase 2a: sub-goals each in its segment's base frame "
                                                             "or in the world frame")
    iterations: int = option(0, "phase 2b: PPO iterations", type=NON_NEGATIVE)
    demonstrations: int = option(0, "phase 2b: DAgger rounds from the IK expert on the states the hierarchy visits "
                                    "(default 0; with --iterations 0 as well: 6)", type=NON_NEGATIVE)
    finetune_segments: list[int] | None = option(None, "with an N-agnostic DQN: phase 2b on arms of these sizes at "
                                                       "once (default: --num-segments)", type=POSITIVE)


@dataclass
class Flat(Recipe):
    """One policy over all 6N joints, trained for one N (rsl-rl PPO, torchrun: several GPUs; or DQN)."""

    what: ClassVar[str] = "flat"
    log_dir: str | None = option(None, "TensorBoard logs, checkpoints and the learning curve (default "
                                       "runs/flat_{algo}_n{N})")
    ship: bool = option(False, "--algo ppo: copy the final checkpoint into the package as the 'default' flat policy "
                               "for its N")
    algo: Literal["ppo", "dqn"] = option("ppo", "rsl-rl PPO (--iterations) or DQN over discretised joint steps "
                                                "(--env-steps)")
    num_envs: int | None = option(None, "arms simulated at once (default: 512 with --algo ppo, 128 with dqn)",
                                  type=POSITIVE)
    iterations: int = option(700, "--algo ppo: PPO iterations, each 32 steps of --num-envs arms (0: the default)",
                             type=NON_NEGATIVE)
    env_steps: int = option(6000, "--algo dqn: batched env steps", type=NON_NEGATIVE)
    eps_schedule: Literal["linear", "exponential"] = option("linear", "--algo dqn: epsilon decay")
    resume: str | None = option(None, "--algo ppo: checkpoint to continue from")
    device: str = option("cpu", "--algo ppo: torch device (torchrun: cuda, one GPU per process)")


@dataclass
class MAPPO(Recipe):
    """MAPPO: one shared segment policy on the global reach reward, a centralised critic (torchrun: several GPUs).

    rsl-rl PPO; each segment sees its own features in its base frame, no sub-goals, no coordinator; the critic sees
    the arm's state too."""

    what: ClassVar[str] = "mappo"
    log_dir: str | None = option(None, "TensorBoard logs, checkpoints and the learning curve (default "
                                       "runs/mappo_n{N})")
    ship: bool = option(False, "copy the final checkpoint into the package as the 'marl' default (any N)")
    num_envs: int = option(512, "arms simulated at once", type=POSITIVE)
    iterations: int = option(700, "PPO iterations, each 32 steps of --num-envs arms", type=NON_NEGATIVE)
    resume: str | None = option(None, "checkpoint to continue from")
    device: str = option("cpu", "torch device (torchrun: cuda, one GPU per process)")


@dataclass
class IPPO(MAPPO):
    """IPPO: one shared segment policy on the global reach reward, each segment's own critic (torchrun: several GPUs).

    rsl-rl PPO; each segment sees its own features in its base frame, no sub-goals, no coordinator."""

    what: ClassVar[str] = "ippo"
    log_dir: str | None = option(None, "TensorBoard logs, checkpoints and the learning curve (default "
                                       "runs/ippo_n{N})")


@dataclass
class TD3(Recipe):
    """Flat TD3: one deterministic actor over all 6N joints, trained for one N; fixed or adaptive exploration.

    Twin critics (the smaller target), target policy smoothing and delayed actor updates, on the flat baselines' env
    and reward (agents/algorithms/td3.py); --exploration adaptive adds the humanoid study's random actions to the
    Gaussian noise. The checkpoint is a flat one: segarm evaluate plays it."""

    what: ClassVar[str] = "td3"
    log_dir: str | None = option(None, "TensorBoard logs, checkpoints and the learning curve (default "
                                       "runs/{recipe}_{exploration}_n{N})")
    ship: bool = option(False, "copy the final checkpoint into the package as the 'default' flat policy")
    num_envs: int = option(64, "arms simulated at once", type=POSITIVE)
    env_steps: int = option(3000, "batched env steps (x --num-envs arm-steps)", type=POSITIVE)
    exploration: Literal["fixed", "adaptive"] = option(
        "fixed", "fixed: Gaussian action noise only; adaptive: also, per arm and step, a uniformly random action "
                 "with probability eps = 1/max(1, Q(s, pi(s))) (the humanoid study's rule, on the progress reward's "
                 "Q as it is: a predicted gain, as the study's)")
    save_every: int | None = option(None, "also write a checkpoint every K env steps", type=POSITIVE, metavar="K")
    reward: Literal["progress", "sparse"] | None = option(
        None, "progress: 10 per metre gained, 1 at the goal (400-step episodes); sparse: the binary reward, 0 within "
              "tolerance else -1, in --episode-length episodes (default: sparse with --her, --demonstrations or "
              "--curiosity, else progress)")
    her: bool = option(False, "hindsight experience replay, future strategy, --her-goals goals per transition "
                              "(the Fetch study's; the binary reward)")
    her_goals: int = option(4, "HER's k: a sampled goal is relabelled with probability k / (k + 1)", type=POSITIVE,
                            metavar="K")
    demonstrations: int = option(0, "K episodes of the classical IK reference (agents/experts/ik.py, the model's "
                                    "teacher) in a demonstration buffer: behaviour-cloning loss with the Q-filter",
                                 type=NON_NEGATIVE, metavar="K")
    curiosity: float = option(0.0, "weight eta of the forward model's bonus eta / 2 * ||s2_hat - s2||^2 (0: none)",
                              type=NON_NEGATIVE_FLOAT, metavar="WEIGHT")
    episode_length: int = option(50, "the binary reward's episodes: env steps each", type=POSITIVE, metavar="T")
    updates: int = option(1, "gradient steps per env step", type=POSITIVE)


@dataclass
class DDPG(TD3):
    """Flat DDPG: TD3's recipe with one critic, no target smoothing and the actor updated at every step.

    The humanoid study's algorithm (agents/algorithms/td3.py); --exploration adaptive adds its random actions,
    eps = 1/max(1, Q(s, pi(s))) per arm, to the Gaussian noise. The checkpoint is a flat one: segarm evaluate plays
    it."""

    what: ClassVar[str] = "ddpg"


RECIPES: tuple[type[Recipe], ...] = (Local, GoalSetter, GoalSetterDQN, GoalSetterAPG, IKStepDQN, IKStepFinetune,
                                      LocalFinetune, Flat, MAPPO, IPPO, DDPG, TD3)
BY_NAME: dict[str, type[Recipe]] = {name: r for r in RECIPES for name in (r.what, *r.aliases)}


class RecipeParser(argparse.ArgumentParser):
    """A recipe's parser: an argument that is not the recipe's own is its error (exit status 2), naming the argument
    and the recipes that take it (no abbreviations: ``--env`` of local is not ``--env-steps`` of another)."""

    def __init__(self, *args, recipe: type[Recipe] | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.recipe = recipe

    def parse_known_args(self, args=None, namespace=None):
        namespace, extra = super().parse_known_args(args, namespace)
        if extra and self.recipe is not None:
            self.error(unrecognized(self.recipe, extra))
        return namespace, extra


def unrecognized(recipe: type[Recipe], extra: list[str]) -> str:
    """The error for the arguments ``extra`` that ``recipe`` does not take: each option that another recipe takes
    says which recipes take it."""
    owners = []
    for arg in dict.fromkeys(a.partition("=")[0] for a in extra if a.startswith("--")):
        takers = [r.what for r in RECIPES if arg in {flag(f.name) for f in fields(r)}]
        if takers:
            owners.append(f"{arg} is an option of {', '.join(takers)}, not of {recipe.what}")
    return f"unrecognized arguments: {' '.join(extra)}" + (f" ({'; '.join(owners)})" if owners else "")


def add_train_parser(sub) -> argparse.ArgumentParser:
    """``segarm train RECIPE``: a sub-command per recipe, its options its dataclass's fields."""
    t = sub.add_parser("train", help="train a policy (TensorBoard logs, checkpoints, learning curve, a held-out "
                                     "evaluation); 'segarm train RECIPE --help': that recipe's options",
                       description="Train a policy: TensorBoard logs, checkpoints, a learning curve "
                                   "(learning_curve.csv/.png/.md) and a held-out evaluation.")
    recipes = t.add_subparsers(dest="what", required=True, metavar="RECIPE", parser_class=RecipeParser)
    for recipe in RECIPES:
        doc = inspect.cleandoc(recipe.__doc__)
        r = recipes.add_parser(recipe.what, aliases=list(recipe.aliases), help=doc.split("\n\n")[0],
                               description=doc, recipe=recipe, allow_abbrev=False)
        add_options(r, recipe)
    return t


def config(args: argparse.Namespace) -> Recipe:
    """The parsed ``segarm train`` arguments as their recipe's config (an alias gives the recipe's own)."""
    recipe = BY_NAME[args.what]
    return recipe(**{f.name: getattr(args, f.name) for f in fields(recipe)})
