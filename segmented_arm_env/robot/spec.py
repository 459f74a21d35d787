"""Arm specifications: one 6-DOF segment, chained N times.

A segment is a serial chain of revolute joints. Joint ``k`` sits at ``joint_origins[k]`` (a 4x4 placement in
the frame of the previous joint, or of the segment base for ``k = 0``) and rotates about ``axes[k]``; the
segment tip is at ``tip_origin`` in the frame of the last joint. The default (the reference kinematics): axes
``x, y, x, y, x, y``, a link of ``L/6`` along local z after every joint, ``L = 1``, range ``[-pi/2, pi/2]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

NUM_JOINTS = 6
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def _translation(z: float) -> np.ndarray:
    out = np.eye(4)
    out[2, 3] = z
    return out


def _axis_vector(axis: str | tuple[float, ...], k: int) -> np.ndarray:
    if isinstance(axis, str):
        if axis not in _AXES:
            raise ValueError(f"SegmentSpec.axes[{k}]: expected 'x', 'y', 'z' or a 3-vector, got {axis!r}")
        return np.array(_AXES[axis])
    vec = np.asarray(axis, dtype=float)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) < 1e-9:
        raise ValueError(f"SegmentSpec.axes[{k}]: expected a finite non-zero 3-vector, got {axis!r}")
    return vec / np.linalg.norm(vec)


@dataclass(frozen=True)
class SegmentSpec:
    """One 6-DOF segment: kinematics, inertia and actuation (MuJoCo backend)."""

    axes: tuple = ("x", "y", "x", "y", "x", "y")
    length: float = 1.0
    link_lengths: tuple[float, ...] | None = None  # default: length / 6 each
    joint_limits: tuple[tuple[float, float], ...] = ((-math.pi / 2, math.pi / 2),) * NUM_JOINTS
    joint_origins: tuple | None = None  # 4x4 placements; default: derived from link_lengths
    tip_origin: tuple | None = None  # 4x4 placement of the tip in the last joint's frame
    mass: float = 0.3  # kg per segment, spread over its links
    radius: float = 0.03  # capsule radius of a link (m)
    damping: float = 0.5  # joint damping (N m s / rad)
    armature: float = 0.02  # rotor inertia (kg m^2)
    # position actuators: with ``bandwidth`` (rad/s) every joint tracks at that bandwidth, critically damped, whatever
    # it carries: kp = bandwidth^2 I, kv = 2 bandwidth I, with I the joint-space inertia it moves with the arm
    # straight (armature included); with bandwidth=None the fixed kp and kv below serve every joint. 200 rad/s
    # (~32 Hz): at 50 the end joints of 16 segments lagged their commands by 0.16 rad (95th percentile; RESULTS)
    bandwidth: float | None = 200.0
    kp: float = 60.0  # position actuator stiffness (N m / rad), when bandwidth is None
    kv: float = 3.0  # position actuator damping (N m s / rad), when bandwidth is None
    force_limit: float = 0.0  # actuator torque limit (N m); 0 = unlimited

    def __post_init__(self) -> None:
        if len(self.axes) != NUM_JOINTS:
            raise ValueError(f"SegmentSpec.axes: expected {NUM_JOINTS} joint axes, got {len(self.axes)}")
        for k, axis in enumerate(self.axes):
            _axis_vector(axis, k)
        if not (math.isfinite(self.length) and self.length > 0):
            raise ValueError(f"SegmentSpec.length: expected a positive finite length, got {self.length}")
        lengths = self.link_lengths if self.link_lengths is not None else (self.length / NUM_JOINTS,) * NUM_JOINTS
        if len(lengths) != NUM_JOINTS:
            raise ValueError(f"SegmentSpec.link_lengths: expected {NUM_JOINTS} lengths, got {len(lengths)}")
        if self.joint_origins is None and not all(math.isfinite(x) and x > 0 for x in lengths):
            raise ValueError(f"SegmentSpec.link_lengths: expected positive finite lengths, got {tuple(lengths)}")
        object.__setattr__(self, "link_lengths", tuple(float(x) for x in lengths))
        if len(self.joint_limits) != NUM_JOINTS:
            raise ValueError(
                f"SegmentSpec.joint_limits: expected {NUM_JOINTS} (low, high) pairs, got {len(self.joint_limits)}"
            )
        for k, lim in enumerate(self.joint_limits):
            if len(lim) != 2 or not all(math.isfinite(x) for x in lim) or not lim[0] < lim[1]:
                raise ValueError(f"SegmentSpec.joint_limits[{k}]: expected finite low < high, got {tuple(lim)}")
        object.__setattr__(self, "joint_limits", tuple((float(a), float(b)) for a, b in self.joint_limits))
        for name in ("joint_origins", "tip_origin"):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            want = (NUM_JOINTS, 4, 4) if name == "joint_origins" else (4, 4)
            if arr.shape != want or not np.all(np.isfinite(arr)):
                raise ValueError(f"SegmentSpec.{name}: expected finite homogeneous transforms of shape {want}")
            object.__setattr__(self, name, tuple(map(tuple, arr.reshape(-1, 4))))
        for name in ("mass", "radius", "kp"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SegmentSpec.{name}: expected > 0, got {getattr(self, name)}")
        for name in ("damping", "armature", "kv", "force_limit"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"SegmentSpec.{name}: expected >= 0, got {getattr(self, name)}")
        if self.bandwidth is not None and not (math.isfinite(self.bandwidth) and self.bandwidth > 0):
            raise ValueError(f"SegmentSpec.bandwidth: expected None or a finite number > 0 (rad/s), "
                             f"got {self.bandwidth}")

    @property
    def axis_vectors(self) -> np.ndarray:
        """(6, 3) unit joint axes in each joint's own frame."""
        return np.stack([_axis_vector(a, k) for k, a in enumerate(self.axes)])

    @property
    def joint_placements(self) -> np.ndarray:
        """(6, 4, 4) placement of joint k in the frame of joint k-1 (the segment base for k = 0)."""
        if self.joint_origins is not None:
            return np.asarray(self.joint_origins, dtype=float).reshape(NUM_JOINTS, 4, 4)
        return np.stack([_translation(0.0)] + [_translation(x) for x in self.link_lengths[:-1]])

    @property
    def tip_placement(self) -> np.ndarray:
        """(4, 4) placement of the segment tip in the last joint's frame."""
        if self.tip_origin is not None:
            return np.asarray(self.tip_origin, dtype=float).reshape(4, 4)
        return _translation(self.link_lengths[-1])

    @property
    def lower(self) -> np.ndarray:
        return np.array([lo for lo, _ in self.joint_limits])

    @property
    def upper(self) -> np.ndarray:
        return np.array([hi for _, hi in self.joint_limits])

    @property
    def reach(self) -> float:
        """Upper bound on the base-to-tip distance (sum of link offsets)."""
        offsets = [np.linalg.norm(p[:3, 3]) for p in self.joint_placements[1:]]
        return float(sum(offsets) + np.linalg.norm(self.tip_placement[:3, 3]))


@dataclass(frozen=True)
class ArmSpec:
    """N identical segments chained tip-to-base, plus the MuJoCo world around them."""

    num_segments: int = 4
    segment: SegmentSpec = field(default_factory=SegmentSpec)
    gravity: bool = True
    gravity_compensation: bool = True  # actuators add a gravity feed-forward (PD + g(q), as real arms do)
    floor: bool = False
    obstacles: tuple[tuple[float, float, float, float], ...] = ()  # spheres (x, y, z, radius)
    self_collision: bool = False
    timestep: float = 0.004

    def __post_init__(self) -> None:
        n = self.num_segments
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"ArmSpec.num_segments: expected an integer >= 1, got {n!r}")
        object.__setattr__(self, "num_segments", int(n))
        if not isinstance(self.segment, SegmentSpec):
            raise TypeError(f"ArmSpec.segment: expected a SegmentSpec, got {type(self.segment).__name__}")
        obstacles = tuple(tuple(float(x) for x in o) for o in self.obstacles)
        for k, o in enumerate(obstacles):
            if len(o) != 4 or not all(math.isfinite(x) for x in o) or o[3] <= 0:
                raise ValueError(f"ArmSpec.obstacles[{k}]: expected (x, y, z, radius > 0), got {o}")
        object.__setattr__(self, "obstacles", obstacles)
        if not (math.isfinite(self.timestep) and self.timestep > 0):
            raise ValueError(f"ArmSpec.timestep: expected > 0, got {self.timestep}")

    @property
    def dof(self) -> int:
        return NUM_JOINTS * self.num_segments

    @property
    def reach(self) -> float:
        return self.num_segments * self.segment.reach

    @property
    def lower(self) -> np.ndarray:
        return np.tile(self.segment.lower, self.num_segments)

    @property
    def upper(self) -> np.ndarray:
        return np.tile(self.segment.upper, self.num_segments)

    @classmethod
    def from_urdf(cls, path: str | Path, tip_frame: str, num_segments: int = 4, **kwargs) -> ArmSpec:
        """A user's own 6-DOF segment from a URDF (its 6 revolute joints, base to ``tip_frame``), chained N times.

        Joint origins, axes and limits come from the URDF; the tip is the placement of ``tip_frame`` relative to
        the last joint. Extra keyword arguments go to :class:`SegmentSpec` (mass, gains, ...) except
        ``ArmSpec`` fields, which go to the arm.
        """
        import pinocchio as pin

        path = Path(path)
        if not path.is_file():
            raise ValueError(f"ArmSpec.from_urdf: no URDF file at {path}")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pinocchio raises plain RuntimeError / ValueError
            raise ValueError(f"ArmSpec.from_urdf: cannot parse {path}: {exc}") from exc
        if not model.existFrame(tip_frame):
            raise ValueError(f"ArmSpec.from_urdf: tip_frame {tip_frame!r} not in {path}")
        joints = [model.joints[i] for i in range(1, model.njoints)]
        if len(joints) != NUM_JOINTS or any(j.nq != 1 for j in joints):
            raise ValueError(f"ArmSpec.from_urdf: expected a chain of {NUM_JOINTS} revolute joints in {path}")
        axes, origins, limits = [], [], []
        for i, j in enumerate(joints, start=1):
            if model.parents[i] != i - 1:
                raise ValueError(f"ArmSpec.from_urdf: joints of {path} are not one serial chain")
            shortname = j.shortname()
            if shortname.startswith("JointModelR") and shortname[-1] in "XYZ":
                axes.append(shortname[-1].lower())
            elif "Unaligned" in shortname:
                axes.append(tuple(float(x) for x in j.axis))
            else:
                raise ValueError(f"ArmSpec.from_urdf: joint {model.names[i]} is {shortname}, expected revolute")
            origins.append(model.jointPlacements[i].homogeneous)
            limits.append((float(model.lowerPositionLimit[i - 1]), float(model.upperPositionLimit[i - 1])))
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        pin.updateFramePlacements(model, data)
        tip = data.oMi[NUM_JOINTS].actInv(data.oMf[model.getFrameId(tip_frame)]).homogeneous
        arm_fields = {k: kwargs.pop(k) for k in list(kwargs) if k in cls.__dataclass_fields__}
        segment = SegmentSpec(
            axes=tuple(axes), joint_origins=tuple(origins), tip_origin=tip, joint_limits=tuple(limits), **kwargs
        )
        return cls(num_segments=num_segments, segment=segment, **arm_fields)

    def with_segments(self, num_segments: int) -> ArmSpec:
        """The same arm with another number of segments."""
        from dataclasses import replace

        return replace(self, num_segments=num_segments)
