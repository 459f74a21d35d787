"""The hierarchy on a ``parallel_env``: a coordinator plans sub-goals, a segment controller drives every segment.

One :class:`HierarchicalController` serves every pairing: the shipped one (the learned goal-setter + shared local
policy, :func:`load_hierarchical`; also the previous DQN coordinator over IK plans), the IK oracle over any segment
controller (:func:`ik_hierarchy`) and the scripted reference, IK oracle + DLS tracking (:func:`scripted`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from segmented_arm_env.engine import record
from segmented_arm_env.views.multiagent import COORDINATOR, segment_agent

from ..checkpoints import is_goal_setter, load_checkpoint
from ..experts.avoid import ClearanceGoalSetter, PlanTracker, TeacherGoalSetter
from ..experts.ik import DLSSegmentController, IKGoalSetter
from . import goal_setter
from .fields import SEGMENT_FIELDS, coordinator_fields, coordinator_observation
from .ik_step import IKStepDQN
from .local import LocalController

FRAMES = ("world", "base")


def with_subgoals(obs: np.ndarray, sub_local: np.ndarray) -> np.ndarray:
    """One arm's segment observations (N, D) with every sub-goal replaced by ``sub_local`` (N, 3), each in its
    segment's base frame: the error, the sub-goal and the neighbour slots are recomputed, the rest is kept."""
    depth = (obs.shape[1] - record.SEGMENT_CORE) // (2 * record.SLOT_SIZE)
    f = SEGMENT_FIELDS
    return record.segment_observations(obs[:, f["q"]], obs[:, f["tip"]], sub_local, depth)


class Relay:
    """Base-frame sub-goals carried from a controller's coordinator to its own segments, in a world-frame env.

    The env applies a coordinator action only at its decisions and judges "reached" against world points, which
    these sub-goals are not; so the relay keeps the base-frame env's rules itself: the segments start by holding
    their tips, act on the sub-goals in force, and a new plan takes effect from the next step; a plan is due every
    ``period`` steps or once every segment is within ``tolerance`` of its target (the env's defaults). Each
    segment gets its target by a rewrite of its observation (:func:`with_subgoals`).
    """

    def __init__(self, period: int = 10, tolerance: float = 0.05):
        self.period, self.tolerance = period, tolerance
        self.reset()

    def reset(self) -> None:
        self.targets: np.ndarray | None = None
        self.age = 0

    def step(self, segments: np.ndarray) -> tuple[np.ndarray, bool]:
        """The env's (N, D) segment observations relabelled with the targets in force, and whether a plan is due."""
        if self.targets is None:
            self.targets = segments[:, SEGMENT_FIELDS["tip"]].copy()  # hold the pose until the coordinator speaks
        relabelled = with_subgoals(segments, self.targets)
        reached = bool((np.linalg.norm(relabelled[:, SEGMENT_FIELDS["error"]], axis=-1) < self.tolerance).all())
        self.age += 1
        return relabelled, reached or self.age >= self.period

    def plan(self, targets: np.ndarray) -> None:
        """New (N, 3) base-frame targets, in force from the next step."""
        self.targets, self.age = np.asarray(targets, dtype=np.float32), 0


class Coordinator(Protocol):
    def reset(self) -> None: ...

    def plan(self, segments: np.ndarray, coordinator_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) tip targets in the world frame and each in its segment's base frame."""


class Segments(Protocol):
    def reset(self) -> None: ...

    def check(self, observations: dict) -> np.ndarray:
        """(N, D) segment observations from a PettingZoo dict."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(N, D) segment observations -> (N, 6) actions."""


def _check_frame(subgoal_frame: str) -> None:
    if subgoal_frame not in FRAMES:
        raise ValueError(f"subgoal_frame: expected 'world' or 'base', got {subgoal_frame!r}")


class HierarchicalController:
    """A coordinator and a segment controller playing every agent of a ``parallel_env`` of N segments.

    ``plan_frame``: the frame the coordinator hands its sub-goals out in; ``env_frame``: the env's
    ``subgoal_frame``. Base-frame plans in a base-frame env go through the env; in a world-frame env the controller
    carries them to its segments itself (a :class:`Relay`, re-planning by the base-frame rule every
    ``subgoal_period`` steps or once all are within ``goal_tolerance``), sending the env the plan's world-frame
    tips as ``coordinator_0``'s action. Otherwise a plan is made whenever the env says the coordinator acts (a
    base-frame env gets it in the base frames), and repeated in between (the env ignores it then).
    """

    def __init__(self, coordinator: Coordinator, segments: Segments, num_segments: int, plan_frame: str = "base",
                 env_frame: str = "world", subgoal_period: int = 10, goal_tolerance: float = 0.05):
        self.coordinator, self.segments, self.n = coordinator, segments, num_segments
        self.plan_frame, self.env_frame = plan_frame, env_frame
        self.agents = [segment_agent(i) for i in range(num_segments)]
        relay = plan_frame == "base" and env_frame == "world"
        self.relay = Relay(subgoal_period, goal_tolerance) if relay else None
        self.acting = coordinator_fields(num_segments)["acting"]
        self._action: np.ndarray | None = None

    def reset(self) -> None:
        self._action = None
        self.coordinator.reset()
        self.segments.reset()
        if self.relay is not None:
            self.relay.reset()

    def act(self, observations: dict) -> dict:
        segments = self.segments.check(observations)
        if COORDINATOR not in observations:
            raise ValueError(f"observations: missing {COORDINATOR!r}")
        obs = coordinator_observation(observations, self.n)
        if self.relay is not None:
            segments, due = self.relay.step(segments)
        else:
            due = self._action is None or bool(obs[self.acting][0] > 0.5)
        actions = dict(zip(self.agents, self.segments.act_batch(segments), strict=True))
        if due:
            world, base = self.coordinator.plan(segments, obs)
            self._action = base if self.env_frame == "base" else world  # (a base-frame env takes base-frame targets)
            if self.relay is not None:
                self.relay.plan(base)
        actions[COORDINATOR] = self._action
        return actions


LINE_LOCAL = "local-ppo-beta"  # the reward-only local policy the ``line`` goal-setter drives by default


def load_hierarchical(checkpoint: str | Path, num_segments: int, device: str = "cpu", subgoal_frame: str = "world",
                      subgoal_period: int = 10, goal_tolerance: float = 0.05,
                      local: str | Path | None = None) -> HierarchicalController:
    """A hierarchical checkpoint (the learned goal-setter, or a DQN coordinator over IK plans) and the local policy
    it embeds (or the local-policy checkpoint ``local`` in its place), for an env of ``subgoal_frame`` (and, with a
    relay, that env's ``subgoal_period`` and ``goal_tolerance``, if not the defaults)."""
    _check_frame(subgoal_frame)
    if str(checkpoint) == "line":  # the classical reference: sub-goals on the base-to-goal line, world frame
        from ..experts.line import LineGoalSetter

        segments = LocalController(LINE_LOCAL if local is None else local, num_segments, device)
        return HierarchicalController(LineGoalSetter(num_segments), segments, num_segments, "world", subgoal_frame,
                                      subgoal_period, goal_tolerance)
    data = load_checkpoint(checkpoint, "hierarchical", num_segments)
    if is_goal_setter(data):  # the learned goal-setter: base-frame sub-goals, any N
        coordinator = goal_setter.LearnedGoalSetter(goal_setter.load_net(data, checkpoint), num_segments)
    else:
        coordinator = IKStepDQN(checkpoint, num_segments)
        if coordinator.num_segments != num_segments:
            raise ValueError(f"num_segments: checkpoint {checkpoint} coordinates {coordinator.num_segments} "
                             f"segments, got {num_segments}")
    segments = LocalController(checkpoint if local is None else local, num_segments, device,
                               kind="hierarchical" if local is None else "local")
    plan_frame = "base" if is_goal_setter(data) else coordinator.subgoal_frame
    return HierarchicalController(coordinator, segments, num_segments, plan_frame, subgoal_frame, subgoal_period,
                                  goal_tolerance)


def ik_hierarchy(env, segments: Segments, subgoal_frame: str = "base") -> HierarchicalController:
    """The IK-oracle coordinator (it reads the true angles and goal of ``env``) over ``segments``.

    ``subgoal_frame="base"``: each segment is handed its target in its own base frame of the plan; ``"world"``:
    the env's world-frame sub-goals as they are, each segment chasing its point while the segments above it move.
    A base-frame env always gets base-frame targets.
    """
    _check_frame(subgoal_frame)
    cfg = env.cfg
    coordinator = IKGoalSetter(env)
    plan_frame = "base" if cfg.subgoal_frame == "base" else subgoal_frame
    return HierarchicalController(coordinator, segments, cfg.num_segments, plan_frame, cfg.subgoal_frame,
                                  cfg.subgoal_period, cfg.goal_tolerance)


def scripted(env, subgoal_frame: str = "base") -> HierarchicalController:
    """The classical reference: IK-oracle coordinator + DLS tracking in every segment (no learning)."""
    return ik_hierarchy(env, DLSSegmentController(env.cfg), subgoal_frame)


def avoiding(env, influence: float | None = None, track: str = "joints") -> HierarchicalController:
    """The obstacle-aware classical reference (no learning): the clearance-keeping IK oracle (it reads the env's
    obstacles; ``influence`` as in :class:`~agents.experts.avoid.ClearancePlanner`), base-frame sub-goals, and every
    segment tracking its share of the planned angles (``track="joints"``) or, by DLS, only its tip (``"tips"``)."""
    if track not in ("joints", "tips"):
        raise ValueError(f"track: expected 'joints' or 'tips', got {track!r}")
    cfg = env.cfg
    coordinator = ClearanceGoalSetter(env, influence)
    segments = PlanTracker(cfg, coordinator) if track == "joints" else DLSSegmentController(cfg)
    return HierarchicalController(coordinator, segments, cfg.num_segments, "base", cfg.subgoal_frame,
                                  cfg.subgoal_period, cfg.goal_tolerance)


def teacher(env, segments: Segments, blind: bool = False) -> HierarchicalController:
    """The learned goal-setter's DAgger teacher (:class:`~agents.experts.avoid.TeacherGoalSetter`, in the
    goal-setter's sub-goal box; ``blind``: obstacles ignored) over ``segments``, the local policy a student runs
    over: what the student imitates, played out."""
    cfg = env.cfg
    return HierarchicalController(TeacherGoalSetter(env, goal_setter.MAX_STEP, blind), segments, cfg.num_segments,
                                  "base", cfg.subgoal_frame, cfg.subgoal_period, cfg.goal_tolerance)
