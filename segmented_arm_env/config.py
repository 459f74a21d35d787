"""The configuration shared by every view (PettingZoo, Gymnasium, batched engine).

:class:`EnvConfig` keeps one flat keyword per option (``parallel_env(num_segments=4, action_penalty=0.1)``), each
declared with its group (:data:`GROUPS`: the arm, the task, the reward, the hazards, the backend) and the check its
value must pass, beside it (:func:`option`); one loop runs the checks, then the few rules that relate options.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, NamedTuple

from .robot.spec import ArmSpec
from .tasks import task_class

GROUPS = ("arm", "task", "reward", "hazards", "backend")
"""The option groups: the arm and how it is commanded; the task (episodes, goals, sub-goals, the agents' interface);
the reward terms; obstacles and joint failures; the physics backend and rendering."""


class Check(NamedTuple):
    """A value rule: ``ok(value)`` (of ``convert(value)`` when given, which is what the config keeps), else a
    ``ValueError`` ``"{name}: expected {rule}, got {value!r}"``."""

    rule: str
    ok: Callable[[Any], bool]
    convert: Callable[[Any], Any] | None = None

    def __call__(self, name: str, value):
        try:
            kept = value if self.convert is None else self.convert(value)
            good = bool(self.ok(kept))
        except (TypeError, ValueError):
            good = False
        if not good:
            raise ValueError(f"{name}: expected {self.rule}, got {value!r}")
        return kept


def one_of(*choices) -> Check:
    return Check(f"one of {choices}", lambda v: v in choices)


def integer(minimum: int) -> Check:
    return Check(f"an integer >= {minimum}", lambda v: not isinstance(v, bool) and isinstance(v, int) and v >= minimum)


def _real(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


POSITIVE = Check("a finite number > 0", lambda v: _real(v) and v > 0)
NON_NEGATIVE = Check("a finite number >= 0", lambda v: _real(v) and v >= 0)
FRACTION = Check("a number in [0, 1)", lambda v: isinstance(v, (int, float)) and 0 <= v < 1)
FLAG = Check("True or False", lambda v: isinstance(v, bool))


def _pair(value) -> tuple[float, float]:
    low, high = (float(x) for x in value)
    return low, high


RADIUS_RANGE = Check("(low, high) with 0 < low <= high (m)",
                     lambda r: math.isfinite(r[0]) and math.isfinite(r[1]) and 0 < r[0] <= r[1], _pair)


def registered_task(name: str, value):
    """A registered task (:func:`~segmented_arm_env.tasks.task_class`'s ``ValueError`` lists them)."""
    task_class(value)
    return value


def option(default: Any = None, group: str = "task", check: Callable | None = None, *,
           default_factory: Callable | None = None):
    """An :class:`EnvConfig` field: its default, its group (one of :data:`GROUPS`) and its check, a callable
    ``(name, value) -> the value kept`` that raises ``ValueError`` (None: any value)."""
    assert group in GROUPS, group
    metadata = {"group": group, "check": check}
    if default_factory is not None:
        return field(default_factory=default_factory, metadata=metadata)
    return field(default=default, metadata=metadata)


@dataclass(frozen=True)
class EnvConfig:
    """Every option of an env. Build one with :func:`make_config` (keyword arguments, validated, the task's
    defaults under them). Options come in groups (:meth:`groups`); each is declared with the check it must pass."""

    # ------------------------------------------------------------------ arm: the robot and how it is commanded
    num_segments: int = option(4, "arm")
    arm: ArmSpec | None = option(None, "arm")  # full arm spec; overrides num_segments when given
    arm_kwargs: dict = option(group="arm", default_factory=dict)  # ArmSpec keywords (without arm)
    action_mode: str = option("delta", "arm", one_of("delta", "absolute"))
    max_joint_step: float = option(0.1, "arm", POSITIVE)  # rad per env step (rate limit, scale of delta actions)
    # initial joint angles ~ U(-init_noise, init_noise), clipped to the range
    init_noise: float = option(0.1, "arm", NON_NEGATIVE)

    # ------------------------------------------------------------------ task: episodes, goals, sub-goals, agents
    task: str = option("reach", "task", registered_task)  # a registered task (segmented_arm_env.tasks): "reach", ...
    max_cycles: int = option(200, "task", integer(1))
    goal_tolerance: float = option(0.05, "task", POSITIVE)
    terminate_on_success: bool = option(True, "task")
    # coordinator decision period (steps; a decision comes sooner once all are reached)
    subgoal_period: int = option(10, "task", integer(1))
    subgoal_source: str = option("coordinator", "task", one_of("coordinator", "random", "ik"))
    # coordinator sub-goals: "world" targets stay put in the world frame; "base" targets are given and held in
    # each segment's own base frame (as random sub-goals are), so they move with the segments above it
    subgoal_frame: str = option("world", "task", one_of("world", "base"))
    subgoal_timeout: int = option(40, "task", integer(1))  # random sub-goals: steps before an unreached one is redrawn
    # random sub-goals: redrawn after the tip stayed within tolerance this many more steps
    subgoal_hold: int = option(0, "task", integer(0))
    coordinator_action: str = option("continuous", "task", one_of("continuous", "continuous_flat", "discrete"))
    subgoal_step: float = option(0.25, "task", POSITIVE)  # discrete coordinator: end-effector move of one action
    neighbor_depth: int = option(1, "task", integer(0))  # neighbour slots on each side of a segment

    # ------------------------------------------------------------------ reward: the named reward terms' scales
    reward_mode: str = option("dense", "reward", one_of("dense", "sparse", "progress"))
    success_bonus: float = option(1.0, "reward", NON_NEGATIVE)
    progress_scale: float = option(10.0, "reward", NON_NEGATIVE)  # reward_mode="progress": reward per metre gained
    # segment reward -= action_penalty * mean(action^2): move only when it pays
    action_penalty: float = option(0.0, "reward", NON_NEGATIVE)
    # ... and -= hold_penalty * mean(action^2) while within tolerance: stay still there
    hold_penalty: float = option(0.0, "reward", NON_NEGATIVE)
    # segment reward += precision_bonus * (1 - tanh(d / precision_radius)): a kernel peaking at zero error, so that the
    # centre of the ball pays more than its edge; and -= still_penalty * mean(action^2) * the same kernel: the closer
    # to the sub-goal, the more moving costs
    precision_bonus: float = option(0.0, "reward", NON_NEGATIVE)
    precision_radius: float = option(0.05, "reward", POSITIVE)
    still_penalty: float = option(0.0, "reward", NON_NEGATIVE)
    # segment reward -= limit_penalty * mean(((|u| - limit_margin)^+ / (1 - limit_margin))^2), u each joint angle
    # scaled to [-1, 1] over its range: a soft barrier that keeps the joints off their limits
    limit_penalty: float = option(0.0, "reward", NON_NEGATIVE)
    limit_margin: float = option(0.8, "reward", FRACTION)
    # segment reward -= overdrive_penalty * mean(w^2), w each joint's raw command (units of max_joint_step) minus the
    # motion it got: what clipping to [-1, 1] and the joint limits absorbed
    overdrive_penalty: float = option(0.0, "reward", NON_NEGATIVE)

    # ------------------------------------------------------------------ hazards: obstacles and joint failures
    # obstacles: random spheres drawn at each reset (after ArmSpec.obstacles, which are always there)
    num_obstacles: int = option(0, "hazards", integer(0))
    obstacle_radius: tuple[float, float] = option((0.15, 0.35), "hazards", RADIUS_RANGE)  # uniform range (m)
    # "path": near the line from the start end effector to the goal; "workspace": anywhere within reach
    obstacle_placement: str = option("path", "hazards", one_of("path", "workspace"))
    # obstacle slots of the coordinator and the state (fixed + random at most this many)
    max_obstacles: int = option(4, "hazards", integer(0))
    obstacle_slots: int = option(2, "hazards", integer(0))  # the nearest obstacles each segment observes
    collision_penalty: float = option(1.0, "hazards", NON_NEGATIVE)  # reward -= collision_penalty on a collision step
    terminate_on_collision: bool = option(False, "hazards", FLAG)
    self_collision: bool = option(False, "hazards", FLAG)  # non-adjacent links count as collisions too
    # joint failures: random joints failing in each episode
    joint_failures: int = option(0, "hazards", integer(0))
    # "stuck": keeps its angle; "limp" (MuJoCo only): no actuation
    failure_mode: str = option("stuck", "hazards", one_of("stuck", "limp"))
    failure_step: int = option(0, "hazards", integer(0))  # 0: at reset; k > 0: at a step drawn uniformly in [1, k]
    # segments observe their joints' health flags (1 healthy, 0 failed)
    observe_failures: bool = option(False, "hazards", FLAG)

    # ------------------------------------------------------------------ backend: physics and rendering
    backend: str = option("kinematic", "backend", one_of("kinematic", "mujoco"))
    frame_skip: int = option(10, "backend", integer(1))  # MuJoCo substeps per env step
    render_mode: str | None = option(None, "backend", one_of(None, "rgb_array", "human"))
    render_width: int = option(480, "backend", integer(1))
    render_height: int = option(480, "backend", integer(1))
    # "pixels": the Gymnasium env's and coordinator_0's observations add three cameras' images (views/pixels.py)
    # and their "observation" is the joint angles alone
    observation_mode: str = option("state", "backend", one_of("state", "pixels"))
    pixel_size: int = option(128, "backend", integer(8))  # each camera's image: pixel_size x pixel_size
    pixel_depth: bool = option(False, "backend", FLAG)  # "pixels" also: each camera's depth image ("depth")

    def __post_init__(self) -> None:
        arm = self.arm if self.arm is not None else ArmSpec(num_segments=self.num_segments, **self.arm_kwargs)
        if not isinstance(arm, ArmSpec):
            raise TypeError(f"arm: expected an ArmSpec, got {type(arm).__name__}")
        object.__setattr__(self, "arm", arm)
        object.__setattr__(self, "num_segments", arm.num_segments)
        for f in fields(self):  # every option's own check, declared beside it
            check = f.metadata.get("check")
            if check is not None:
                value = getattr(self, f.name)
                kept = check(f.name, value)
                if kept is not value:
                    object.__setattr__(self, f.name, kept)
        # the rules that relate options
        fixed = len(arm.obstacles)
        if fixed + self.num_obstacles > self.max_obstacles:
            raise ValueError(f"num_obstacles: {fixed} fixed (ArmSpec.obstacles) + {self.num_obstacles} random "
                             f"obstacles exceed max_obstacles={self.max_obstacles}")
        if self.joint_failures > arm.dof:
            raise ValueError(f"joint_failures: expected at most {arm.dof} (the arm's joints), "
                             f"got {self.joint_failures}")
        if self.failure_mode == "limp" and self.backend != "mujoco":
            raise ValueError("failure_mode: 'limp' (the joint moves under gravity) needs backend='mujoco'; the "
                             "kinematic backend has only 'stuck'")

    @classmethod
    def groups(cls) -> dict[str, tuple[str, ...]]:
        """Every option's name by group (:data:`GROUPS`), in declaration order."""
        return {g: tuple(f.name for f in fields(cls) if f.metadata["group"] == g) for g in GROUPS}

    def group(self, name: str) -> dict[str, Any]:
        """The options of one group (:data:`GROUPS`) and their values."""
        if name not in GROUPS:
            raise ValueError(f"group: expected one of {GROUPS}, got {name!r}")
        return {k: getattr(self, k) for k in self.groups()[name]}

    @property
    def obstacle_slots_exist(self) -> bool:
        """Whether observations and the state carry obstacle slots (random or fixed obstacles configured)."""
        return self.num_obstacles > 0 or len(self.arm.obstacles) > 0

    @property
    def health_in_state(self) -> bool:
        """Whether the state carries the joints' health flags."""
        return self.joint_failures > 0 or self.observe_failures

    def to_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("arm", "arm_kwargs")}
        out["arm"] = asdict(self.arm)
        return out

    def replace(self, **changes) -> EnvConfig:
        if "num_segments" in changes and "arm" not in changes:
            changes["arm"] = self.arm.with_segments(changes["num_segments"])
        return replace(self, **changes)


_FIELDS = {f.name for f in fields(EnvConfig)}


def make_config(config: EnvConfig | None = None, **kwargs) -> EnvConfig:
    """An :class:`EnvConfig` from keyword arguments over the named task's defaults (``task``, default ``"reach"``),
    or ``config`` with the given fields replaced; an unknown name raises a ``TypeError`` in Python's own wording
    (``got an unexpected keyword argument 'x'``), then the known options."""
    unknown = sorted(set(kwargs) - _FIELDS)
    if unknown:
        raise TypeError(f"make_config() got an unexpected keyword argument {unknown[0]!r} (unknown option(s) "
                        f"{unknown}); known options: {sorted(_FIELDS)}")
    if config is None:
        return EnvConfig(**{**task_class(kwargs.get("task", "reach")).defaults, **kwargs})
    return config.replace(**kwargs) if kwargs else config


def default_config() -> EnvConfig:
    return EnvConfig()
