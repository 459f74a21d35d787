"""The pixels observation (``observation_mode="pixels"``): three fixed MuJoCo cameras around the arm, as in the
reaching-from-pixels study (seed 004), rendered offscreen (headless: EGL or OSMesa, ``MUJOCO_GL``).

Each camera looks at the base from 25 degrees above the horizon, 120 degrees apart (azimuths 0, 120, 240), far
enough that the whole reach fits its view; the frame shows the arm's pose, the goal (green) and the obstacles. The
arm's MuJoCo model draws it on either backend (the kinematic one poses it by ``mj_kinematics``).
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium import spaces

from ..config import EnvConfig
from ..robot.spec import ArmSpec
from .render import _scene, add_markers

AZIMUTHS = (0.0, 120.0, 240.0)
ELEVATION = -25.0


def pixel_spaces(cfg: EnvConfig) -> dict[str, spaces.Box]:
    """``"pixels"``: uint8 (cameras, size, size, 3); with ``pixel_depth``, ``"depth"``: float32 (cameras, size, size),
    metres from each camera."""
    k, s = len(AZIMUTHS), cfg.pixel_size
    out = {"pixels": spaces.Box(0, 255, (k, s, s, 3), dtype=np.uint8)}
    if cfg.pixel_depth:
        out["depth"] = spaces.Box(0.0, np.inf, (k, s, s), dtype=np.float32)
    return out


class CameraRig:
    """The three cameras and one offscreen renderer: :meth:`images` of a pose."""

    def __init__(self, spec: ArmSpec, size: int = 128, depth: bool = False):
        self.model = _scene(spec)
        self.data = mujoco.MjData(self.model)
        self.size, self.depth = size, depth
        self.marker_radius = max(0.05, 0.015 * spec.reach)
        distance = 1.15 * spec.reach / np.sin(np.radians(self.model.vis.global_.fovy / 2))
        self.cameras = []
        for azimuth in AZIMUTHS:
            cam = mujoco.MjvCamera()
            cam.lookat[:] = 0.0
            cam.distance, cam.azimuth, cam.elevation = distance, azimuth, ELEVATION
            self.cameras.append(cam)
        self._renderer: mujoco.Renderer | None = None

    def images(self, q: np.ndarray, goal: np.ndarray, obstacles: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``{"pixels": (3, S, S, 3) uint8}`` (and ``"depth"``) of the pose ``q`` with the goal and obstacles (M, 4)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.size, self.size)
        self.data.qpos[:] = np.asarray(q, dtype=float).reshape(-1)
        mujoco.mj_kinematics(self.model, self.data)
        r, rgb, depth = self._renderer, [], []
        for cam in self.cameras:
            r.update_scene(self.data, camera=cam)
            add_markers(r.scene, goal, None, self.marker_radius, obstacles)
            rgb.append(r.render())
            if self.depth:
                r.enable_depth_rendering()
                depth.append(r.render())
                r.disable_depth_rendering()
        out = {"pixels": np.stack(rgb)}
        if self.depth:
            out["depth"] = np.stack(depth).astype(np.float32)
        return out

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
