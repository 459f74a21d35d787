"""The configuration shared by every view (PettingZoo, Gymnasium, batched engine)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

from .spec import ArmSpec
from .tasks import task_class

_CHOICES = {
    "backend": ("kinematic", "mujoco"),
    "subgoal_source": ("coordinator", "random"),
    "subgoal_frame": ("world", "base"),
    "coordinator_action": ("continuous", "discrete"),
    "reward_mode": ("dense", "sparse", "progress"),
    "action_mode": ("delta", "absolute"),
    "render_mode": (None, "rgb_array", "human"),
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
    terminate_on_success: bool = True
    action_mode: str = "delta"
    max_joint_step: float = 0.1  # rad per env step (rate limit, and the scale of delta actions)
    neighbor_depth: int = 1  # neighbour slots on each side of a segment
    init_noise: float = 0.1  # initial joint angles ~ U(-init_noise, init_noise), clipped to the range
    frame_skip: int = 10  # MuJoCo substeps per env step
    render_width: int = 480
    render_height: int = 480
    arm_kwargs: dict = field(default_factory=dict)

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
        for name in ("neighbor_depth", "subgoal_hold"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
        for name in ("goal_tolerance", "max_joint_step", "subgoal_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        for name in ("success_bonus", "init_noise", "progress_scale", "action_penalty",
                     "hold_penalty"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")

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
    or ``config`` with the given fields replaced; unknown names raise a ``TypeError`` that lists the known ones."""
    unknown = sorted(set(kwargs) - _FIELDS)
    if unknown:
        raise TypeError(f"unknown config option(s) {unknown}; known: {sorted(_FIELDS)}")
    if config is None:
        return EnvConfig(**{**task_class(kwargs.get("task", "reach")).defaults, **kwargs})
    return config.replace(**kwargs) if kwargs else config


def default_config() -> EnvConfig:
    return EnvConfig()
