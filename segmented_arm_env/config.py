"""The configuration shared by every view (PettingZoo, Gymnasium, batched engine)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

from .spec import ArmSpec
from .tasks import task_class

_CHOICES = {
    "backend": ("kinematic", "mujoco"),
    "subgoal_source": ("coordinator", "random", "ik"),
    "subgoal_frame": ("world", "base"),
    "coordinator_action": ("continuous", "continuous_flat", "discrete"),
    "reward_mode": ("dense", "sparse", "progress"),
    "action_mode": ("delta", "absolute"),
    "render_mode": (None, "rgb_array", "human"),
    "obstacle_placement": ("path", "workspace"),
    "failure_mode": ("stuck", "limp"),
}


@dataclass(frozen=True)
class EnvConfig:
    """Every option of an env. Build one with :func:`make_config` (keyword arguments, validated, the task's
    defaults under them)."""

    num_segments: int = 4
    arm: ArmSpec | None = None  # full arm spec; overrides num_segments when given
    task: str = "reach"  # a registered task (segmented_arm_env.tasks): "reach", "local", ...
    backend: str = "kinematic"
    max_cycles: int = 200
    render_mode: str | None = None
    subgoal_period: int = 10  # coordinator decision period (steps; a decision comes sooner once all are reached)
    subgoal_source: str = "coordinator"
    # coordinator sub-goals: "world" targets stay put in the world frame; "base" targets are given and held in
    # each segment's own base frame (as random sub-goals are), so they move with the segments above it
    subgoal_frame: str = "world"
    subgoal_timeout: int = 40  # random sub-goals: steps before an unreached one is redrawn
    subgoal_hold: int = 0  # random sub-goals: redrawn after the tip stayed within tolerance this many more steps
    coordinator_action: str = "continuous"
    subgoal_step: float = 0.25  # discrete coordinator: end-effector displacement of one action
    reward_mode: str = "dense"
    goal_tolerance: float = 0.05
    success_bonus: float = 1.0
    progress_scale: float = 10.0  # reward_mode="progress": reward per metre of distance gained
    action_penalty: float = 0.0  # segment reward -= action_penalty * mean(action^2): move only when it pays
    hold_penalty: float = 0.0  # ... and -= hold_penalty * mean(action^2) while within tolerance: stay still there
    # segment reward += precision_bonus * (1 - tanh(d / precision_radius)): a kernel peaking at zero error, so that the
    # centre of the ball pays more than its edge; and -= still_penalty * mean(action^2) * the same kernel: the closer
    # to the sub-goal, the more moving costs
    precision_bonus: float = 0.0
    precision_radius: float = 0.05
    still_penalty: float = 0.0
    # segment reward -= limit_penalty * mean(((|u| - limit_margin)^+ / (1 - limit_margin))^2), u each joint angle
    # scaled to [-1, 1] over its range: a soft barrier that keeps the joints off their limits
    limit_penalty: float = 0.0
    limit_margin: float = 0.8
    # segment reward -= overdrive_penalty * mean(w^2), w each joint's raw command (units of max_joint_step) minus the
    # motion it got: what clipping to [-1, 1] and the joint limits absorbed
    overdrive_penalty: float = 0.0
    terminate_on_success: bool = True
    action_mode: str = "delta"
    max_joint_step: float = 0.1  # rad per env step (rate limit, and the scale of delta actions)
    neighbor_depth: int = 1  # neighbour slots on each side of a segment
    init_noise: float = 0.1  # initial joint angles ~ U(-init_noise, init_noise), clipped to the range
    frame_skip: int = 10  # MuJoCo substeps per env step
    render_width: int = 480
    render_height: int = 480
    arm_kwargs: dict = field(default_factory=dict)
    # obstacles: random spheres drawn at each reset (after ArmSpec.obstacles, which are always there)
    num_obstacles: int = 0
    obstacle_radius: tuple[float, float] = (0.15, 0.35)  # uniform range (m)
    obstacle_placement: str = "path"  # "path": near the line from the start end effector to the goal; "workspace"
    max_obstacles: int = 4  # obstacle slots of the coordinator and the state (fixed + random at most this many)
    obstacle_slots: int = 2  # the nearest obstacles each segment observes
    collision_penalty: float = 1.0  # reward -= collision_penalty on a step with a collision
    terminate_on_collision: bool = False
    self_collision: bool = False  # non-adjacent links count as collisions too
    # joint failures: random joints failing in each episode
    joint_failures: int = 0
    failure_mode: str = "stuck"  # "stuck": keeps its angle; "limp" (MuJoCo only): no actuation
    failure_step: int = 0  # 0: at reset; k > 0: at a step drawn uniformly in [1, k]
    observe_failures: bool = False  # segments observe their joints' health flags (1 healthy, 0 failed)

    def __post_init__(self) -> None:
        arm = self.arm if self.arm is not None else ArmSpec(num_segments=self.num_segments, **self.arm_kwargs)
        if not isinstance(arm, ArmSpec):
            raise TypeError(f"arm: expected an ArmSpec, got {type(arm).__name__}")
        object.__setattr__(self, "arm", arm)
        object.__setattr__(self, "num_segments", arm.num_segments)
        task_class(self.task)
        for name, choices in _CHOICES.items():
            if getattr(self, name) not in choices:
                raise ValueError(f"{name}: expected one of {choices}, got {getattr(self, name)!r}")
        for name in ("max_cycles", "subgoal_period", "subgoal_timeout", "frame_skip", "render_width", "render_height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
        for name in ("neighbor_depth", "subgoal_hold", "num_obstacles", "max_obstacles", "obstacle_slots",
                     "joint_failures", "failure_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
        for name in ("goal_tolerance", "max_joint_step", "subgoal_step", "precision_radius"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        for name in ("success_bonus", "init_noise", "progress_scale", "action_penalty", "hold_penalty",
                     "precision_bonus", "still_penalty", "limit_penalty", "overdrive_penalty", "collision_penalty"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if not (isinstance(self.limit_margin, (int, float)) and 0 <= self.limit_margin < 1):
            raise ValueError(f"limit_margin: expected a number in [0, 1), got {self.limit_margin!r}")
        for name in ("terminate_on_collision", "self_collision", "observe_failures"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        radius = self.obstacle_radius
        try:
            lo, hi = (float(x) for x in radius)
        except (TypeError, ValueError):
            lo = hi = math.nan
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"obstacle_radius: expected (low, high) with 0 < low <= high (m), got {radius!r}")
        object.__setattr__(self, "obstacle_radius", (lo, hi))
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
