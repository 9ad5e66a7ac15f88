"""The egocentric RGB-D + semantic camera, rendered with pybullet.getCameraImage.

Geometry (see interfaces.CameraSpec): the optical centre is on the robot's vertical axis at
`height_m` above the floor, the axis pitched by `pitch_deg` (negative = down), no roll; a
pinhole with square pixels, fx = fy = (W/2)/tan(HFoV/2), principal point ((W-1)/2,
(H-1)/2) in pixel-index coordinates (pixel centres), which is what a symmetric OpenGL
frustum of vertical FoV `spec.vfov_deg` gives.

Depth is z-depth (along the optical axis), metres, recovered from the depth buffer as
far*near / (far - (far - near) * z), then clipped to [min_depth, max_depth] (the Habitat
convention: nearer readings become min_depth, farther ones and empty sky become max_depth).

Semantic ids are pybullet body ids + 1 (0 = background: nothing rendered); every id present in
a view is described in CameraView.labels. The robot carries no visible geometry (see
robot.py), so it never appears in its own views.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import os
import pkgutil
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as p

from wmnav_plan.interfaces import CameraSpec, CameraView, SemanticLabel

RENDERERS = ("auto", "tiny", "egl")


@dataclass(frozen=True)
class RenderConfig:
    """How views are rendered."""

    renderer: str = "auto"
    """"tiny" (pybullet's CPU TinyRenderer), "egl" (the eglRenderer plugin, OpenGL through
    EGL; on this machine Mesa llvmpipe, still CPU, 2-3x faster than TinyRenderer) or "auto"
    (EGL where it loads and no other EGL env is open in the process, else TinyRenderer; the
    environment resolves it when it creates a client, see SimEnv.renderer). The plugin must
    be loaded before any body exists, so the environment loads it when it creates a client.
    Depth and segmentation agree with TinyRenderer (all but ~0.03% of pixels, at edges, with
    the near plane below); RGB does not exactly (EGL ignores the light settings below and adds
    specular highlights)."""
    near: float = 0.1
    """Near clipping plane, metres: below the robot's radius (nothing the camera can face is
    nearer) and well below min_depth, so close surfaces still occlude; not much lower, or
    EGL's depth buffer loses the precision to separate surfaces millimetres apart (with
    0.02 m, when the ground was still drawn 1 mm under the room floors, 1-6% of a view's
    pixels changed label between the renderers)."""
    far: float = 50.0
    """Far clipping plane, metres (beyond max_depth so RGB shows the whole room)."""
    light_direction: tuple[float, float, float] = (0.4, 0.3, 1.0)
    """Direction towards the light, world frame (fixed, so shading does not follow the camera;
    TinyRenderer only)."""
    clip_clears: bool = True
    """EGL only: confine the plugin's buffer clears to the view's pixels (`clip_gl_clears`).
    The plugin renders into a 2560 x 2048 window and clears all of it (colour and depth, a
    second time for the segmentation pass) before every view, though it draws and reads only
    the view's pixels in its lower-left corner; with Mesa's llvmpipe those clears were 40 % of
    a 320x240 render's time (bench/step_cost.py, mean per render in WMNav episodes: 23.5 ->
    14.1 ms on generated house 0, 22.3 -> 11.9 ms on ProcTHOR h0000; 640x480: 38.8 -> 31.3
    and 35.9 -> 27.4 ms), the same pixels bit for bit. Where the OpenGL library cannot be
    found the clears stay whole (only slower)."""

    def __post_init__(self) -> None:
        if self.renderer not in RENDERERS:
            raise ValueError(f"unknown renderer {self.renderer!r} (choose from {', '.join(RENDERERS)})")
        if not 0 < self.near < self.far:
            raise ValueError(f"need 0 < near < far, got near={self.near}, far={self.far}")


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Send what native code prints to file descriptors 1 and 2 to /dev/null (the EGL
    plugin printf()s its GL vendor when it loads, renders and unloads). Process-wide while it
    lasts: Python output of other threads in that time is lost too, so envs rendered from
    several threads at once should use TinyRenderer."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    _c_flush()
    saved: list[tuple[int, int]] = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    try:
        for fd in (1, 2):
            with contextlib.suppress(OSError):
                saved.append((fd, os.dup(fd)))
                os.dup2(devnull, fd)
        yield
    finally:
        _c_flush()
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


_LIBC: list = []


def _c_flush() -> None:
    """fflush(NULL): C stdio buffers written before/inside a redirect go where they belong."""
    with contextlib.suppress(Exception):
        if not _LIBC:
            _LIBC.append(ctypes.CDLL(None))
        _LIBC[0].fflush(None)


GL_SCISSOR_TEST = 0x0C11
"""OpenGL's enum of the scissor test (GL/gl.h)."""
_GL: list = []
"""[the process's OpenGL library (ctypes), or None when none was found], once looked up."""


def clip_gl_clears(size: tuple[int, int] | None) -> bool:
    """Scissor the current OpenGL context to the window's lower-left (width, height) = `size`
    pixels, so that clears touch only them (drawing and reading there are unchanged: the EGL
    plugin draws and reads a view within exactly that box); None turns the scissor off again.
    Through GLVND's dispatch library, which the plugin's own calls also go through; returns
    False where no OpenGL library loads."""
    if not _GL:
        lib = None
        for name in ("libOpenGL.so.0", "libGL.so.1", ctypes.util.find_library("OpenGL"),
                     ctypes.util.find_library("GL")):
            if name:
                with contextlib.suppress(OSError):
                    lib = ctypes.CDLL(name)
                    break
        _GL.append(lib)
    lib = _GL[0]
    if lib is None:
        return False
    if size is None:
        lib.glDisable(GL_SCISSOR_TEST)
        return True
    lib.glEnable(GL_SCISSOR_TEST)
    lib.glScissor(0, 0, int(size[0]), int(size[1]))
    return True


def load_egl_plugin(client: int) -> int:
    """Load the eglRenderer plugin into a client (before any body is created); returns the
    plugin id. Raises RuntimeError when it cannot be loaded."""
    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        raise RuntimeError("pybullet's eglRenderer plugin is not installed")
    with quiet_native_output():
        pid = p.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=client)  # type: ignore[union-attr]
    if pid < 0:
        raise RuntimeError("pybullet's eglRenderer plugin failed to load (no EGL?)")
    return pid


def unload_egl_plugin(client: int, plugin: int) -> None:
    with quiet_native_output():
        p.unloadPlugin(plugin, physicsClientId=client)


def camera_axes(x: float, y: float, yaw: float, spec: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """Optical centre (3,) and rotation (3, 3) whose columns are the camera's right (image
    +u), down (image +v) and forward (optical axis) directions, all world frame, for a camera
    at robot pose (x, y, yaw) (yaw including any view offset)."""
    pitch = math.radians(spec.pitch_deg)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    forward = np.array([cy * cp, sy * cp, sp])
    up = np.array([-cy * sp, -sy * sp, cp])
    right = np.cross(forward, up)
    return np.array([x, y, spec.height_m]), np.column_stack([right, -up, forward])


def pixel_rays(spec: CameraSpec, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Camera-frame directions (n, 3) with unit z (forward) through pixels (u, v) (pixel
    index coordinates); multiply by z-depth to get camera-frame points."""
    u, v = np.asarray(u, dtype=float).ravel(), np.asarray(v, dtype=float).ravel()
    return np.column_stack([(u - spec.cx) / spec.fx, (v - spec.cy) / spec.fx, np.ones_like(u)])


def unproject(spec: CameraSpec, depth: np.ndarray, u: np.ndarray, v: np.ndarray, x: float, y: float,
              yaw: float) -> np.ndarray:
    """World points (n, 3) of pixels (u, v) with their z-depths, for a view taken at robot pose
    (x, y, yaw) (yaw including the view's offset)."""
    eye, rot = camera_axes(x, y, yaw, spec)
    u, v = np.asarray(u).ravel(), np.asarray(v).ravel()
    d = np.asarray(depth)[v.astype(int), u.astype(int)] if np.ndim(depth) == 2 else np.asarray(depth).ravel()
    return eye + (pixel_rays(spec, u, v) * d[:, None]) @ rot.T


class Camera:
    """Renders CameraViews in one pybullet client."""

    def __init__(self, client: int, spec: CameraSpec, render: RenderConfig, labels: dict[int, SemanticLabel]) -> None:
        """`labels`: body id -> label (read at every render, so later bodies are seen).
        The camera renders with EGL only for renderer "egl" (the client must have the plugin
        loaded); "auto" is resolved by the environment, and means TinyRenderer here."""
        self.client = client
        self.spec = spec
        self.render_config = render
        self.labels = labels
        self._renderer = p.ER_BULLET_HARDWARE_OPENGL if render.renderer == "egl" else p.ER_TINY_RENDERER
        self._projections: dict[CameraSpec, list[float]] = {}

    def projection(self, spec: CameraSpec) -> list[float]:
        """The OpenGL projection matrix (column-major) of `spec` (this camera or a scaled copy)."""
        if spec not in self._projections:
            render = self.render_config
            proj = list(p.computeProjectionMatrixFOV(fov=spec.vfov_deg, aspect=spec.width / spec.height,
                                                     nearVal=render.near, farVal=render.far, physicsClientId=self.client))
            if render.renderer != "egl":
                # TinyRenderer samples pixel corners, not centres: measured against ray casts, its
                # pixel (u, v) showed the ray through (u - 0.5, v + 0.5). Shift the frustum by half a
                # pixel (NDC 1/W, 1/H; column-major entries (0, 2) and (1, 2)) so that pixel centres
                # follow the CameraSpec convention. EGL already does (measured offset 0).
                proj[8] += 1.0 / spec.width
                proj[9] += 1.0 / spec.height
            self._projections[spec] = proj
        return self._projections[spec]

    def view_matrix(self, x: float, y: float, yaw: float) -> list[float]:
        eye, rot = camera_axes(x, y, yaw, self.spec)
        return p.computeViewMatrix(eye.tolist(), (eye + rot[:, 2]).tolist(), (-rot[:, 1]).tolist(),
                                   physicsClientId=self.client)

    def render(self, x: float, y: float, yaw: float, yaw_offset: float = 0.0, scale: int = 1) -> CameraView:
        """A view from robot pose (x, y, yaw) (world metres/radians) turned by yaw_offset, at
        `spec.scaled(scale)` (rendered at that size, not downsampled)."""
        s, rc = self.spec.scaled(scale), self.render_config
        egl = self._renderer == p.ER_BULLET_HARDWARE_OPENGL
        if egl:
            clip_gl_clears((s.width, s.height) if rc.clip_clears else None)
        with quiet_native_output() if egl else contextlib.nullcontext():
            _, _, rgba, zbuf, seg = p.getCameraImage(
                s.width, s.height, self.view_matrix(x, y, yaw + yaw_offset), self.projection(s), shadow=0,
                lightDirection=list(rc.light_direction), renderer=self._renderer, physicsClientId=self.client)
        rgb = np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(s.height, s.width, 4)[:, :, :3])
        z = np.asarray(zbuf, dtype=np.float64).reshape(s.height, s.width)
        depth = rc.far * rc.near / (rc.far - (rc.far - rc.near) * z)
        depth = np.clip(depth, s.min_depth, s.max_depth).astype(np.float32)
        body = np.asarray(seg, dtype=np.int64).reshape(s.height, s.width)
        semantic = np.where(body >= 0, body + 1, 0).astype(np.int32)
        present = np.flatnonzero(np.bincount(semantic.ravel()))  # ids are small and >= 0: no sort, no hash
        labels = {int(i): self.labels.get(int(i) - 1, SemanticLabel("object")) for i in present if i > 0}
        return CameraView(rgb=rgb, depth=depth, yaw_offset=yaw_offset, spec=s, semantic=semantic, labels=labels)
