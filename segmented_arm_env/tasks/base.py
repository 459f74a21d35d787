"""The task extension point: :class:`Task` (defaults, named reward terms, success, termination, goal sampling),
its registry, and the reward terms as pure functions of one step's distances."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

from ..maths import namespace

Array = Any


class Inputs(NamedTuple):
    """What a reward term sees: distances (B, T) to the targets and whether each is reached, the distances of the
    step before (progress rewards; None where unknown), the goal tolerance, each segment's effort
    ``mean(action^2)`` (B, N) (segment terms only), the collisions (None while nothing is checked), and the joint
    angles (B, N, 6) as fractions of their half-range about its centre, -1 and 1 at the limits (segment terms only,
    None unless a term needs them). Target
    terms get T = N + 1 columns: every segment's sub-goal, then the global goal (T = 1 without sub-goals); segment
    terms the first N."""

    dist: Array
    reached: Array
    prev_dist: Array | None
    tolerance: float
    effort: Array | None = None
    collision: Array | None = None  # (B, T): a collision this step (a segment's own links; any for the goal)
    joints: Array | None = None  # (B, N, 6): the angles scaled to [-1, 1] over their ranges
    overdrive: Array | None = None  # (B, N): mean((command - motion)^2), see :func:`overdrive`


class Term(NamedTuple):
    """A named reward term: ``scale * fn(inputs)``, summed with the others. ``on="target"``: every sub-goal and the
    goal (the coordinator's reward is the goal column); ``on="segment"``: the segments' rewards only."""

    name: str
    scale: float
    fn: Callable[[Inputs], Array]
    on: str = "target"


def distance(x: Inputs) -> Array:
    """The distance to the target (dense reward, scale -1)."""
    return x.dist


def sparse(x: Inputs) -> Array:
    """0 within tolerance, else -1."""
    return x.reached * 1.0 - 1.0


def reached(x: Inputs) -> Array:
    """1 within tolerance (the success bonus)."""
    return x.reached


def progress_potential(dist: Array, tolerance: float) -> Array:
    """``d + 4 tol log(1 + d / tol)``: grows like d far away, five times faster near the target."""
    xp = namespace(dist)
    return dist + (4.0 * tolerance) * xp.log(1.0 + dist / tolerance)


def progress(x: Inputs) -> Array:
    """The potential gained this step, ``psi(prev) - psi(d)``: the distance gained, weighted up to 5x within a few
    tolerances of the target, so that precision pays. Potential-based, so a far new target after a reached one costs
    nothing: the reward for targets that are redrawn when reached."""
    return progress_potential(x.prev_dist, x.tolerance) - progress_potential(x.dist, x.tolerance)


def collided(x: Inputs) -> Array | None:
    """1 on a step with a collision (None while nothing is checked: the term is left out)."""
    return x.collision


def effort(x: Inputs) -> Array:
    """``mean(action^2)`` of the segment's commands."""
    return x.effort


def effort_at_target(x: Inputs) -> Array:
    """The effort while within tolerance (a cost of not standing still there)."""
    return x.effort * x.reached


def kernel(dist: Array, radius: float) -> Array:
    """``1 - tanh(d / radius)``: 1 at zero error, falling off over ``radius``."""
    return 1.0 - namespace(dist).tanh(dist / radius)


def precision_term(radius: float) -> Callable[[Inputs], Array]:
    """The precision bonus: :func:`kernel` of the distance (Isaac Lab's reach task's fine-grained term)."""
    def precision(x: Inputs) -> Array:
        return kernel(x.dist, radius)
    return precision


def still_term(radius: float) -> Callable[[Inputs], Array]:
    """The effort weighted by :func:`kernel` of the distance: a cost of moving that grows towards the target."""
    def effort_near_target(x: Inputs) -> Array:
        return x.effort * kernel(x.dist, radius)
    return effort_near_target


def limit_term(margin: float) -> Callable[[Inputs], Array]:
    """A soft barrier at the joint limits: ``mean(((|u| - margin)^+ / (1 - margin))^2)`` over the segment's joints,
    ``u`` each angle scaled to [-1, 1] over its range: 0 inside ``margin``, 1 with every joint at a limit."""
    def near_limits(x: Inputs) -> Array:
        over = (abs(x.joints) - margin) / (1.0 - margin)
        over = over * (over > 0)
        return (over * over).mean(-1)
    return near_limits


def overdrive(x: Inputs) -> Array:
    """``mean(w^2)`` over the segment's joints, ``w`` the part of each raw command (in units of ``max_joint_step``)
    that the joint did not follow: beyond [-1, 1], or into its limit. Clipping hides both from every other term, so a
    policy whose mean pushes past them gets no gradient back; this one gives it."""
    return x.overdrive


def total(terms: tuple[Term, ...], x: Inputs, start: Array | None = None, log: dict | None = None) -> Array:
    """``start + sum(scale * fn(x))`` in the terms' order, leaving out terms that return None (``log``: each scaled
    term, by name)."""
    out = start
    for name, scale, fn, _ in terms:
        value = fn(x)
        if value is None:
            continue
        if scale != 1.0:
            value = value * scale
        if log is not None:
            log[name] = value
        out = value if out is None else out + value
    return out


class Task:
    """The reach task's pieces, which a task overrides where it differs.

    ``defaults``: the config this task starts from (options given by the user win). ``target_terms()`` and
    ``segment_terms()``: the named reward terms with their scales from the config; terms with scale 0 are left out.
    ``goal_angles(engine, k)``: (k, 6N) joint angles whose end effector is each new goal. ``success`` and
    ``terminated`` work on arrays and on Python values alike (operators only).
    """

    name: ClassVar[str] = ""
    defaults: ClassVar[dict] = {}

    def __init__(self, cfg) -> None:
        self.cfg = cfg

    def target_terms(self) -> tuple[Term, ...]:
        cfg = self.cfg
        if cfg.reward_mode == "sparse":
            terms = (Term("sparse", 1.0, sparse),)
        elif cfg.reward_mode == "progress":
            terms = (Term("progress", cfg.progress_scale, progress), Term("success", cfg.success_bonus, reached))
        else:
            terms = (Term("distance", -1.0, distance), Term("success", cfg.success_bonus, reached))
        terms += (Term("collision", -cfg.collision_penalty, collided),)
        return tuple(t for t in terms if t.scale != 0.0)

    def segment_terms(self) -> tuple[Term, ...]:
        cfg = self.cfg
        terms = (Term("action", -cfg.action_penalty, effort, "segment"),
                 Term("hold", -cfg.hold_penalty, effort_at_target, "segment"),
                 Term("precision", cfg.precision_bonus, precision_term(cfg.precision_radius), "segment"),
                 Term("still", -cfg.still_penalty, still_term(cfg.precision_radius), "segment"),
                 Term("limits", -cfg.limit_penalty, limit_term(cfg.limit_margin), "segment"),
                 Term("overdrive", -cfg.overdrive_penalty, overdrive, "segment"))
        return tuple(t for t in terms if t.scale != 0.0)

    def goal_angles(self, engine, k: int) -> Array:
        """Random valid configurations: their end effectors are always reachable goals."""
        return engine.sample_q(k, 6 * engine.n)

    def success(self, goal_reached, clean):
        """The goal reached with no collision in the episode so far (``clean``)."""
        return goal_reached & clean

    def terminated(self, success, collision):
        return (success & self.cfg.terminate_on_success) | (collision & self.cfg.terminate_on_collision)


TASKS: dict[str, type[Task]] = {}


def register(name: str) -> Callable[[type[Task]], type[Task]]:
    """Class decorator: make a :class:`Task` subclass available as ``task=name`` in every view."""
    def add(cls: type[Task]) -> type[Task]:
        if not (isinstance(cls, type) and issubclass(cls, Task)):
            raise TypeError(f"register({name!r}): expected a Task subclass, got {cls!r}")
        cls.name = name
        TASKS[name] = cls
        return cls

    return add


def task_class(name: str) -> type[Task]:
    """The registered task ``name``, or a ``ValueError`` listing the known ones."""
    try:
        return TASKS[name]
    except (KeyError, TypeError):
        raise ValueError(f"task: expected one of {sorted(TASKS)}, got {name!r}") from None
