"""Offscreen rendering of the task scenes (``render_mode="rgb_array"``) and the gymnasium
options shared by the tasks (observation dtype, render mode).

Rendering uses MuJoCo's own offscreen :class:`mujoco.Renderer`, which needs an OpenGL
context. On a machine without a display set ``MUJOCO_GL=egl`` (GPU or Mesa EGL; works on
headless servers) or ``MUJOCO_GL=osmesa`` (pure software) in the environment BEFORE Python
imports mujoco; the ``es-impedance eval`` command and ``make demo`` set ``MUJOCO_GL=egl``
themselves when no display is available. Without a usable context, creating the renderer
raises :class:`~es_impedance.exceptions.RenderError` naming that fix (MuJoCo's own error is
an opaque ``FatalError``).

    env = gymnasium.make("es_impedance/Block2DInsertion-v0", render_mode="rgb_array")
    env.reset(seed=0); frame = env.render()      # (height, width, 3) uint8

A camera is a :class:`CameraView` (free camera: look-at point in m, distance in m, azimuth
and elevation in degrees); each task defines its default and takes ``camera=`` to change it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .._validation import require_positive_number
from ..exceptions import InvalidInputError, RenderError

__all__ = ["CameraView", "RgbArrayRendering", "SceneRenderer", "RENDER_MODES", "observation_dtype", "check_render_mode", "gl_hint",
           "ensure_headless_gl", "render_size"]

RENDER_MODES = ("rgb_array",)


@dataclass(frozen=True)
class CameraView:
    """A free camera: ``lookat`` (m, world), ``distance`` (m), ``azimuth`` and ``elevation``
    (degrees, MuJoCo's convention: elevation -90 looks straight down)."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float

    def __post_init__(self) -> None:
        look = np.asarray(self.lookat, dtype=np.float64)
        if look.shape != (3,) or not np.isfinite(look).all():
            raise InvalidInputError(f"camera.lookat: expected a finite point (x, y, z) in m, got {self.lookat!r}")
        object.__setattr__(self, "lookat", tuple(float(v) for v in look))
        require_positive_number(self.distance, "camera.distance")
        for name in ("azimuth", "elevation"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
                raise InvalidInputError(f"camera.{name}: expected a finite angle in degrees, got {v!r}")
            object.__setattr__(self, name, float(v))


def gl_hint() -> str:
    """The fix to name when no OpenGL context can be made."""
    current = os.environ.get("MUJOCO_GL")
    now = f"MUJOCO_GL is {current!r}" if current else "MUJOCO_GL is not set"
    return (f"{now}; on a machine without a display set MUJOCO_GL=egl (or MUJOCO_GL=osmesa) in the environment "
            "before Python imports mujoco, e.g. `MUJOCO_GL=egl python ...`")


def ensure_headless_gl() -> None:
    """Choose EGL for MuJoCo when there is no display and MUJOCO_GL is unset (call before
    mujoco is first imported; it has no effect afterwards). For command-line entry points."""
    if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def check_render_mode(render_mode) -> str | None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise InvalidInputError(f"render_mode: expected None or one of {RENDER_MODES}, got {render_mode!r}")
    return render_mode


def render_size(size) -> tuple[int, int]:
    """(width, height) in pixels, two positive integers (the scene's offscreen buffer
    bounds them further when the renderer is made)."""
    ok = isinstance(size, (tuple, list)) and len(size) == 2 and all(
        isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v > 0 for v in size)
    if not ok:
        raise InvalidInputError(f"render_size: expected (width, height), two positive integers in pixels, got {size!r}")
    return int(size[0]), int(size[1])


def observation_dtype(dtype) -> np.dtype:
    """float64 (default, the library's precision) or float32 (for RL libraries)."""
    try:
        dt = None if dtype is None else np.dtype(dtype)  # np.dtype(None) would be float64
    except TypeError:
        dt = None
    if dt is None or dt.name not in ("float64", "float32"):
        raise InvalidInputError(f"observation_dtype: expected float64 or float32, got {dtype!r}")
    return dt


class SceneRenderer:
    """RGB frames (height, width, 3) uint8 of a MuJoCo scene from a :class:`CameraView`.

    The GL context is made lazily on the first :meth:`render` (so an environment with
    ``render_mode="rgb_array"`` is cheap to construct and picklable until it renders)."""

    def __init__(self, model, camera: CameraView, width: int = 480, height: int = 480) -> None:
        import mujoco  # not at module level: MUJOCO_GL must be chosen before mujoco is imported

        if not isinstance(camera, CameraView):
            raise InvalidInputError(f"camera: expected a CameraView, got {type(camera).__name__}")
        for name, v, limit in (("width", width, model.vis.global_.offwidth), ("height", height, model.vis.global_.offheight)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 16 <= v <= limit:
                raise InvalidInputError(f"{name}: expected an integer in [16, {limit}] pixels (the scene's offscreen "
                                        f"buffer), got {v!r}")
        self.model = model
        self.camera = camera
        self.width, self.height = int(width), int(height)
        self._renderer = None
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._cam.lookat[:] = camera.lookat
        self._cam.distance = camera.distance
        self._cam.azimuth = camera.azimuth
        self._cam.elevation = camera.elevation

    def _open(self):
        import mujoco

        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            except Exception as exc:  # mujoco.FatalError or a GL library error
                raise RenderError(f"render_mode='rgb_array': cannot create an OpenGL context for MuJoCo's offscreen "
                                  f"renderer ({type(exc).__name__}: {exc}). {gl_hint()}") from None
        return self._renderer

    def render(self, data) -> np.ndarray:
        r = self._open()
        r.update_scene(data, camera=self._cam)
        return r.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class RgbArrayRendering:
    """``render()`` and ``close()`` of a task environment that keeps its
    :class:`SceneRenderer` in ``self.scene_renderer`` and its MjData in ``self.data``; mixed
    in before ``gymnasium.Env``."""

    def render(self):
        """The current scene as an RGB array (H, W, 3) uint8 (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            raise InvalidInputError("render: this environment was made with render_mode=None; make it with "
                                    "render_mode='rgb_array' to get frames")
        return self.scene_renderer.render(self.data)

    def close(self) -> None:
        self.scene_renderer.close()
        super().close()
