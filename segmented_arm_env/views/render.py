"""MuJoCo offscreen (``rgb_array``) and viewer (``human``) rendering with goal and sub-goal markers.

Headless machines: set ``MUJOCO_GL=egl`` (or ``osmesa``) before mujoco is imported.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..robot.models import OBSTACLE_RGBA, build_mjspec
from ..robot.spec import ArmSpec

GOAL_RGBA = np.array([0.1, 0.8, 0.2, 0.9], dtype=np.float32)
SUBGOAL_RGBA = np.array([0.9, 0.2, 0.2, 0.6], dtype=np.float32)
OBSTACLE_RGBA = np.array(OBSTACLE_RGBA, dtype=np.float32)
COLLISION_RGBA = np.array([1.0, 0.1, 0.05, 1.0], dtype=np.float32)


def add_markers(scene: mujoco.MjvScene, goal: np.ndarray, subgoals: np.ndarray | None, radius: float,
                obstacles: np.ndarray | None = None, collision: bool = False) -> None:
    """Append a goal sphere, one small sphere per sub-goal and the obstacles (M, 4) (red on a collision) to a
    scene."""
    points = [(goal, GOAL_RGBA, 1.5 * radius)]
    if subgoals is not None:
        points += [(p, SUBGOAL_RGBA, radius) for p in subgoals]
    if obstacles is not None:
        points += [(o[:3], COLLISION_RGBA if collision else OBSTACLE_RGBA, float(o[3])) for o in obstacles]
    eye = np.eye(3).flatten()
    for pos, rgba, size in points:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([size, 0, 0]),
                            np.asarray(pos, dtype=float), eye, rgba)
        scene.ngeom += 1


def _scene(spec: ArmSpec) -> mujoco.MjModel:
    """The arm's MuJoCo model plus a sky and a visual-only floor grid (no contacts) for context."""
    mjspec = build_mjspec(spec)
    tex, builtin = mujoco.mjtTexture, mujoco.mjtBuiltin
    mjspec.add_texture(name="sky", type=tex.mjTEXTURE_SKYBOX, builtin=builtin.mjBUILTIN_GRADIENT,
                       rgb1=[0.55, 0.7, 0.9], rgb2=[0.95, 0.95, 1.0], width=64, height=64)
    mjspec.add_texture(name="grid", type=tex.mjTEXTURE_2D, builtin=builtin.mjBUILTIN_CHECKER,
                       rgb1=[0.8, 0.8, 0.8], rgb2=[0.65, 0.65, 0.65], width=64, height=64)
    mat = mjspec.add_material(name="grid")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    mat.texrepeat = [2 * spec.reach, 2 * spec.reach]
    if not spec.floor:
        # below everything the arm can reach, so it never hides a pose; the base stands on a pedestal down to it
        floor = -spec.reach - 0.05
        mjspec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[spec.reach + 1, spec.reach + 1, 0.1],
                                  pos=[0, 0, floor], material="grid", contype=0, conaffinity=0)
        mjspec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, fromto=[0, 0, floor, 0, 0, -0.01],
                                  size=[max(0.06, 2.5 * spec.segment.radius), 0, 0], rgba=[0.45, 0.45, 0.5, 1],
                                  contype=0, conaffinity=0)
    mjspec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    return mjspec.compile()


class ArmRenderer:
    """Draws an arm pose (joint angles) with markers; owns its MuJoCo model, so it serves both backends."""

    def __init__(self, spec: ArmSpec, width: int = 480, height: int = 480, render_mode: str = "rgb_array"):
        self.spec, self.render_mode = spec, render_mode
        self.model = _scene(spec)
        self.data = mujoco.MjData(self.model)
        self.width, self.height = width, height
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = [0.0, 0.0, 0.0]
        self.camera.distance = 2.8 * spec.reach + 0.5
        self.camera.azimuth, self.camera.elevation = 135.0, -12.0
        self.marker_radius = max(0.05, 0.015 * spec.reach)
        self._renderer = None
        self._viewer = None
        self._no_display = False

    def frame(self, points: np.ndarray, spheres: np.ndarray | None = None, path: np.ndarray | None = None) -> None:
        """Aim the camera so that ``points`` (K, 3) and the ``spheres`` (M, 4) fill the frame, looking across
        ``path`` (3,), e.g. from the end effector to the goal, so that what lies on it shows between its ends."""
        lo, hi = points.min(0), points.max(0)
        if spheres is not None and len(spheres):
            lo = np.minimum(lo, (spheres[:, :3] - spheres[:, 3:]).min(0))
            hi = np.maximum(hi, (spheres[:, :3] + spheres[:, 3:]).max(0))
        radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.3)
        self.camera.lookat[:] = 0.5 * (lo + hi)
        self.camera.distance = 1.1 * radius / np.sin(np.radians(self.model.vis.global_.fovy / 2))
        if path is not None and np.hypot(path[0], path[1]) > 1e-6:
            self.camera.azimuth = float(np.degrees(np.arctan2(path[1], path[0]))) + 90.0

    def _pose(self, q: np.ndarray) -> None:
        self.data.qpos[:] = np.asarray(q, dtype=float).reshape(-1)
        mujoco.mj_kinematics(self.model, self.data)

    def render(self, q: np.ndarray, goal: np.ndarray, subgoals: np.ndarray | None = None,
               obstacles: np.ndarray | None = None, collision: bool = False) -> np.ndarray | None:
        """A frame of the pose ``q`` with the goal, the sub-goals and the obstacles (M, 4) present (red while
        ``collision``)."""
        self._pose(q)
        markers = (goal, subgoals, self.marker_radius, obstacles, collision)
        if self.render_mode == "human":
            return self._render_human(markers)
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self.camera)
        add_markers(self._renderer.scene, *markers)
        return self._renderer.render()

    def _render_human(self, markers: tuple) -> None:
        """Draw in MuJoCo's passive viewer; without a display, warn once and draw nothing (so that headless tools
        such as gymnasium's ``check_env``, which try every render mode, still run)."""
        if self._viewer is None:
            if self._no_display:
                return None
            import os
            import sys
            import warnings

            import mujoco.viewer

            reason = None
            display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            if sys.platform.startswith("linux") and not display:
                reason = "DISPLAY is not set"
            else:
                try:
                    self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
                except Exception as exc:  # no display, or GLFW missing
                    reason = str(exc)
            if reason is not None:
                self._no_display = True
                warnings.warn(f"render_mode='human' needs a display ({reason}): nothing is drawn; use "
                              "render_mode='rgb_array' for frames", RuntimeWarning, stacklevel=4)
                return None
        with self._viewer.lock():
            self._viewer.user_scn.ngeom = 0
            add_markers(self._viewer.user_scn, *markers)
        self._viewer.sync()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __getstate__(self):
        return {"spec": self.spec, "width": self.width, "height": self.height, "render_mode": self.render_mode}

    def __setstate__(self, state):
        self.__init__(**state)
