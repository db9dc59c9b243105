"""Offscreen pictures of a world: a PNG still, frames of a motion, GIF/MP4 files.

Rendering uses MuJoCo's own ``mujoco.Renderer`` without a display. Three facts
of mujoco 4.0's Python bindings shape this module:

- The OpenGL backend is chosen from ``MUJOCO_GL`` when ``import mujoco`` runs
  (``mujoco/rendering/classic/gl_context.py``, imported eagerly by the
  package), and ``Renderer`` reads ``gl_context.GLContext`` when it is
  created. The rest of moghs imports mujoco long before anyone renders, so
  setting the variable here would come too late on its own: :func:`gl_backend`
  sets it and then reloads that module, letting mujoco make its own choice
  again, and tests the result by rendering a tiny model.
- PyOpenGL fixes its platform (``PYOPENGL_PLATFORM``) when it is first
  imported. After a failed EGL attempt it is bound to EGL, so falling back to
  OSMesa in the same process means dropping PyOpenGL's modules first.
- MuJoCo's free camera assumes +z up, but our worlds keep RoboGrammar's +y up.
  The camera is therefore placed by writing the OpenGL camera of the scene
  after ``update_scene``; the worlds have no light either, so one is added to
  the scene the same way.
"""

from __future__ import annotations

import copy
import ctypes.util
import importlib
import math
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Iterable, Iterator

import mujoco
import numpy as np

from moghs.errors import MoghsError
from .world import STATE_SPEC, World

DEBIAN_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6"
_DISABLED = ("disable", "disabled", "off", "false", "0")
_FALLBACKS = ("egl", "osmesa")
_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}  # what each backend dlopens first

FLOOR_LINE_SPACING = 0.5  # m; lines on flat floors so that motion is visible
FLOOR_LINE_RGBA = (0.3, 0.3, 0.28, 1.0)
SKY_RGBA = (0.72, 0.80, 0.88, 1.0)  # backdrop and fog: no black void above the horizon
BACKDROP_DISTANCE = 60.0  # camera distances behind the target
FOG_START, FOG_END = 4.0, 20.0  # camera distances from the camera
GIF_PALETTE_ERROR = 6.0  # mean |error| per channel above which a frame gets its own palette
SHADOW_REACH = 1.5  # camera distances around the target that the sun's shadow map covers
SHADOW_MAP_SIZE = 1024  # ample for that reach; MuJoCo's 4096 costs 2.3x per frame in llvmpipe


class RenderError(MoghsError, RuntimeError):
    """Rendering is impossible here, or a render was asked for in a form it cannot take."""


_backend: str | None = None
_backend_error: str | None = None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _drop_pyopengl() -> None:
    for name in [m for m in sys.modules if m == "OpenGL" or m.startswith("OpenGL.")
                 or m in ("mujoco.egl", "mujoco.osmesa") or m.startswith(("mujoco.egl.", "mujoco.osmesa."))]:
        del sys.modules[name]


def _probe() -> None:
    """Render a tiny lit scene: creating a context can succeed where drawing fails."""
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><light pos="0 0 2"/>'
        '<geom type="sphere" size="0.5" rgba="1 0 0 1"/></worldbody></mujoco>')
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, 16, 16) as renderer:
        renderer.update_scene(data)
        image = renderer.render()
    if image.shape != (16, 16, 3) or not image.any():
        raise RuntimeError("the test render came back blank")


def _try_backend(name: str, user_set: bool) -> None:
    lib = _LIBRARIES.get(name)
    if lib is not None and ctypes.util.find_library(lib) is None:
        raise RuntimeError(f"lib{lib} not found")
    if not user_set:
        if "OpenGL" in sys.modules and os.environ.get("PYOPENGL_PLATFORM", name) != name:
            _drop_pyopengl()  # bound to the backend that just failed
            os.environ.pop("PYOPENGL_PLATFORM", None)
        os.environ["MUJOCO_GL"] = name
    from mujoco.rendering.classic import gl_context
    importlib.reload(gl_context)  # mujoco's own selection, from the variable as it is now
    mujoco.GLContext = getattr(gl_context, "GLContext", None)
    if mujoco.GLContext is None:
        raise RuntimeError("mujoco provides no OpenGL context for this backend")
    _probe()


def gl_backend() -> str:
    """The offscreen OpenGL backend in use, chosen and tested on the first call.

    A ``MUJOCO_GL`` set by the user is respected as it is; otherwise EGL is
    tried, then OSMesa. Raises :class:`RenderError` with a one-line reason and
    the Debian packages to install when nothing works; the verdict is kept, so
    later calls answer at once.
    """
    global _backend, _backend_error
    if _backend is not None:
        return _backend
    if _backend_error is not None:
        raise RenderError(_backend_error)
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested in _DISABLED:
        _backend_error = f"rendering is disabled by MUJOCO_GL={requested!r}; unset it or set MUJOCO_GL=egl"
        raise RenderError(_backend_error)
    user_set = bool(requested)
    platform_before = os.environ.get("PYOPENGL_PLATFORM")
    failures = []
    for name in ([requested] if user_set else _FALLBACKS):
        try:
            with warnings.catch_warnings():  # e.g. GLFW's "DISPLAY is missing": the error says it
                warnings.simplefilter("ignore")
                _try_backend(name, user_set)
        except Exception as exc:  # noqa: BLE001 - any failure means "try the next one"
            failures.append(f"{name}: {_first_line(exc)}")
            continue
        _backend = name
        return name
    if not user_set:  # leave the environment as it was found
        os.environ.pop("MUJOCO_GL", None)
        if platform_before is None:
            os.environ.pop("PYOPENGL_PLATFORM", None)
    hint = (f"install the Debian packages {DEBIAN_PACKAGES} "
            f"(apt-get install -y --no-install-recommends {DEBIAN_PACKAGES})")
    if user_set:
        hint += f", or unset MUJOCO_GL={requested} to let moghs try egl and osmesa"
    _backend_error = f"no offscreen OpenGL rendering ({'; '.join(failures)}); {hint}"
    raise RenderError(_backend_error)


# ---------------------------------------------------------------------------
# Camera, light and floor lines
# ---------------------------------------------------------------------------

class Camera:
    """A look-at camera in the world's +y-up frame.

    ``azimuth`` is measured from +x (forward) towards +z (the robot's right),
    ``elevation`` upwards from the floor, both in degrees; ``distance`` None
    fits every link into the view with ``margin`` to spare.
    """

    def __init__(self, azimuth: float = 40.0, elevation: float = 22.0,
                 distance: float | None = None, margin: float = 1.3):
        self.azimuth, self.elevation = azimuth, elevation
        self.distance, self.margin = distance, margin

    def direction(self) -> np.ndarray:
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        return np.array([math.cos(el) * math.cos(az), math.sin(el), math.cos(el) * math.sin(az)])


def _robot_geoms(world: World) -> np.ndarray:
    return np.array([world.model.geom(g).id for g in world.names.geoms], dtype=int)


def _robot_points(world: World, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Both ends of every link's axis and the link radius: the robot as capsules."""
    ids = _robot_geoms(world)
    axes = data.geom_xmat[ids].reshape(-1, 3, 3)[:, :, 2]  # capsules and cylinders lie along local z
    half = world.model.geom_size[ids, 1:2]
    centres = data.geom_xpos[ids]
    points = np.concatenate([centres - half * axes, centres + half * axes])
    radii = np.tile(world.model.geom_size[ids, 0], 2)
    return points, radii


def _framing(points: np.ndarray, radii: np.ndarray, camera: "Camera", fovy_deg: float,
             aspect: float) -> tuple[np.ndarray, float]:
    """Target and distance at which every point (padded by its radius) lies inside
    the view, ``camera.margin`` times the tightest fit."""
    lo, hi = (points - radii[:, None]).min(axis=0), (points + radii[:, None]).max(axis=0)
    target = 0.5 * (lo + hi)
    back, right, up = _camera_axes(camera)
    rel = points - target
    ty = math.tan(math.radians(fovy_deg) / 2) / camera.margin
    tx = ty * aspect
    x = np.abs(rel @ right) + radii
    y = np.abs(rel @ up) + radii
    depth_needed = np.maximum(x / tx, y / ty) + rel @ back
    return target, max(float(depth_needed.max()), 0.1)


def _camera_axes(camera: "Camera") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors from the target towards the camera, to the image's right, and up."""
    back = camera.direction()
    forward = -back
    up = np.array([0.0, 1.0, 0.0]) - forward[1] * forward
    up /= np.linalg.norm(up)
    right = np.cross(forward, up)
    return back, right, up


def _set_gl_camera(scene: mujoco.MjvScene, model: mujoco.MjModel, target: np.ndarray,
                   camera: Camera, distance: float, aspect: float) -> None:
    back, _, up = _camera_axes(camera)
    forward = -back
    pos = target + distance * back
    near, far = 0.02 * distance, (BACKDROP_DISTANCE + 10.0) * distance
    half = near * math.tan(math.radians(model.vis.global_.fovy) / 2)
    for cam in scene.camera:
        cam.pos[:], cam.forward[:], cam.up[:] = pos, forward, up
        cam.frustum_center, cam.frustum_bottom, cam.frustum_top = 0.0, -half, half
        cam.frustum_near, cam.frustum_far, cam.orthographic = near, far, 0
        cam.frustum_width = half * aspect


def _add_sun(scene: mujoco.MjvScene, target: np.ndarray, distance: float) -> None:
    """A directional light from above, in front and to the right, casting shadows."""
    if scene.nlight >= len(scene.lights):
        return
    light = scene.lights[scene.nlight]
    direction = np.array([-0.35, -1.0, -0.45])
    direction /= np.linalg.norm(direction)
    light.id = -1
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    light.pos[:] = target - SHADOW_REACH * distance * direction
    light.dir[:] = direction
    light.attenuation[:] = (1.0, 0.0, 0.0)
    light.cutoff, light.exponent = 180.0, 0.0
    light.ambient[:] = (0.1, 0.1, 0.1)
    light.diffuse[:] = (0.6, 0.6, 0.6)
    light.specular[:] = (0.25, 0.25, 0.25)
    light.headlight, light.castshadow = 0, 1
    light.bulbradius, light.intensity, light.range = 0.02, 0.0, 10.0
    scene.nlight += 1


def _floor_planes(model: mujoco.MjModel) -> np.ndarray:
    return np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) & (model.geom_bodyid == 0))


def _add_floor_lines(scene: mujoco.MjvScene, model: mujoco.MjModel, data: mujoco.MjData,
                     target: np.ndarray, reach: float) -> None:
    """A grid on each floor plane near the target, fixed to the floor: without it a
    camera that follows the robot would show a uniform floor and no motion."""
    step = FLOOR_LINE_SPACING
    rgba = np.array(FLOOR_LINE_RGBA, dtype=np.float32)
    for g in _floor_planes(model):
        centre, rot = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
        size = model.geom_size[g]
        local = rot.T @ (target - centre)  # the target in plane coordinates (x, y in the plane)
        lift = centre + 1e-3 * rot[:, 2]
        spans = []
        for axis in (0, 1):
            lo = max(-size[axis], local[axis] - reach)
            hi = min(size[axis], local[axis] + reach)
            spans.append((lo, hi))
        if any(lo >= hi for lo, hi in spans):
            continue
        for axis in (0, 1):
            other = 1 - axis
            lo, hi = spans[axis]
            for v in np.arange(math.ceil(lo / step) * step, hi + 1e-9, step):
                if scene.ngeom >= scene.maxgeom:
                    return
                a, b = np.zeros(3), np.zeros(3)
                a[axis] = b[axis] = v
                a[other], b[other] = spans[other]
                geom = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                                    np.eye(3).ravel(), rgba)
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, 1.5,
                                     lift + rot @ a, lift + rot @ b)
                geom.specular = 0.0
                scene.ngeom += 1


def _add_backdrop(scene: mujoco.MjvScene, camera: Camera, target: np.ndarray, distance: float,
                  fovy_deg: float, aspect: float) -> None:
    """A sky-coloured, self-lit plane facing the camera far behind the target."""
    if scene.ngeom >= scene.maxgeom:
        return
    back, right, up = _camera_axes(camera)
    far = BACKDROP_DISTANCE * distance
    half_h = 1.5 * (far + distance) * math.tan(math.radians(fovy_deg) / 2)
    rot = np.stack([right, up, back], axis=1)  # plane normal (local z) towards the camera
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_PLANE, np.array([half_h * aspect, half_h, 1.0]),
                        target - far * back, rot.ravel(), np.array(SKY_RGBA, dtype=np.float32))
    geom.emission, geom.specular = 1.0, 0.0
    scene.ngeom += 1


class _Painter:
    """One renderer for a world and image size: the model is a copy with a frame
    buffer large enough and a dimmer headlight (the added sun does the work)."""

    def __init__(self, world: World, width: int, height: int, camera: Camera | None):
        gl_backend()
        if width < 1 or height < 1:
            raise RenderError(f"image size must be positive, got {width}x{height}")
        self.world, self.camera = world, camera or Camera()
        model = copy.copy(world.model)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        model.vis.headlight.active = 1
        model.vis.headlight.ambient[:] = (0.4, 0.4, 0.4)
        model.vis.headlight.diffuse[:] = (0.2, 0.2, 0.2)
        model.vis.headlight.specular[:] = (0.1, 0.1, 0.1)
        model.vis.quality.shadowsize = SHADOW_MAP_SIZE
        model.vis.rgba.fog[:] = SKY_RGBA
        self.model, self.width, self.height = model, width, height
        self.data = mujoco.MjData(model)
        self.renderer: mujoco.Renderer | None = None  # made once the framing is known
        self.free = mujoco.MjvCamera()
        self.free.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.offset: np.ndarray | None = None  # framing centre minus root position
        self.distance: float | None = None

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def _start(self) -> None:
        """Fix the framing from the current state; fog and shadow reach follow from
        it and must be in the model before the renderer copies them into its context."""
        points, radii = _robot_points(self.world, self.data)
        centre, fit = _framing(points, radii, self.camera, self.model.vis.global_.fovy,
                               self.width / self.height)
        self.offset = centre - self._root()
        self.distance = self.camera.distance or fit
        extent = float(self.model.stat.extent) or 1.0
        vmap = self.model.vis.map
        vmap.fogstart = FOG_START * self.distance / extent
        vmap.fogend = FOG_END * self.distance / extent
        vmap.shadowclip = SHADOW_REACH * self.distance / extent
        vmap.znear = 0.02 * self.distance / extent
        vmap.zfar = (BACKDROP_DISTANCE + 10.0) * self.distance / extent
        try:
            self.renderer = mujoco.Renderer(self.model, self.height, self.width)
        except Exception as exc:  # noqa: BLE001
            raise RenderError(f"cannot create a {self.width}x{self.height} renderer: "
                              f"{_first_line(exc)}") from exc

    def set_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=float), STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    def _root(self) -> np.ndarray:
        return self.data.xpos[self.model.body(self.world.names.root).id].copy()

    def frame(self) -> np.ndarray:
        """Render the current state; the framing is fixed by the first call (the
        camera then follows the root body, so the robot's size on screen stays the same)."""
        if self.renderer is None:
            self._start()
        target = self._root() + self.offset
        self.renderer.update_scene(self.data, camera=self.free)
        scene = self.renderer.scene
        _set_gl_camera(scene, self.model, target, self.camera, self.distance, self.width / self.height)
        _add_floor_lines(scene, self.model, self.data, target, 4.0 * self.distance)
        _add_backdrop(scene, self.camera, target, self.distance, self.model.vis.global_.fovy,
                      self.width / self.height)
        _add_sun(scene, target, self.distance)
        scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = 1
        return self.renderer.render()


def _spawn_state(world: World) -> np.ndarray:
    return world.get_state(world.initial_data())


def render_image(world: World, state: np.ndarray | None = None, width: int = 640, height: int = 480,
                 camera: Camera | None = None) -> np.ndarray:
    """One RGB image (uint8, height x width x 3) of a state (the spawn pose by default)."""
    painter = _Painter(world, width, height, camera)
    try:
        painter.set_state(_spawn_state(world) if state is None else state)
        return painter.frame()
    finally:
        painter.close()


def render_still(world: World, path: str | Path, width: int = 640, height: int = 480,
                 camera: Camera | None = None) -> Path:
    """A PNG of the robot at its spawn pose, framed from the front right, slightly above."""
    from PIL import Image
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise RenderError(f"a still is written as PNG; use a .png name, not '{path.name}'")
    image = render_image(world, None, width, height, camera)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path)
    return path


def render_frames(world: World, states: Iterable[np.ndarray], every: int = 1, width: int = 640,
                  height: int = 480, camera: Camera | None = None) -> Iterator[np.ndarray]:
    """RGB frames of every ``every``-th state, the camera translating with the root
    body (framed on the first state, never turning, so the floor shows the motion).

    Frames are produced one by one, so a long episode never sits in memory as images.
    """
    if every < 1:
        raise RenderError(f"'every' must be at least 1, got {every}")
    painter = _Painter(world, width, height, camera)
    try:
        for i, state in enumerate(states):
            if i % every:
                continue
            painter.set_state(state)
            yield painter.frame()
    finally:
        painter.close()


VIDEO_SUFFIXES = (".gif", ".mp4")


def check_video_path(path: str | Path) -> Path:
    """Fail before any work on a name that cannot be written (suffix, missing ffmpeg)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise RenderError(f"a video must be .gif or .mp4, not '{path.name}'")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise RenderError("writing .mp4 needs an 'ffmpeg' executable on PATH; "
                          "use a .gif name or install ffmpeg")
    return path


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float = 30) -> Path:
    """Write RGB frames as ``.gif`` (Pillow) or ``.mp4`` (the ``ffmpeg`` executable).

    GIF frames share one palette, taken from the first frame, so colours do not
    flicker between frames (a frame it does not fit starts a new one); GIF stores delays in 1/100 s, so they are spread to
    keep the running time right (see :func:`gif_durations`).
    """
    path = check_video_path(path)
    if fps <= 0:
        raise RenderError(f"fps must be positive, got {fps}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        return _write_gif(frames, path, fps)
    return _write_mp4(frames, path, fps)


def _write_gif(frames: Iterable[np.ndarray], path: Path, fps: float) -> Path:
    from PIL import Image
    palette, images = None, []
    for frame in frames:
        rgb = np.ascontiguousarray(frame, dtype=np.uint8)
        image = Image.fromarray(rgb)
        if palette is not None:
            quantized = image.quantize(palette=palette, dither=Image.Dither.NONE)
            error = np.abs(np.asarray(quantized.convert("RGB"), dtype=np.int16) - rgb).mean()
            if error <= GIF_PALETTE_ERROR:
                images.append(quantized)
                continue
        palette = image.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
        images.append(palette)
    if not images:
        raise RenderError("no frames to write")
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=gif_durations(len(images), fps), disposal=1)
    return path


def gif_durations(n: int, fps: float) -> list[int]:
    """Per-frame delays in ms, multiples of 10 (GIF's unit), whose running sum follows
    real time: at 30 fps the delays alternate 30 and 40 ms instead of all being 30."""
    ticks = [round(i * 100.0 / fps) for i in range(n + 1)]  # 1/100 s
    return [max(2, b - a) * 10 for a, b in zip(ticks, ticks[1:])]


def _write_mp4(frames: Iterable[np.ndarray], path: Path, fps: float) -> Path:
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise RenderError("no frames to write")
    h, w = first.shape[:2]
    cmd = [shutil.which("ffmpeg") or "ffmpeg", "-y", "-loglevel", "error",
           "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
           "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-c:v", "libx264",
           "-movflags", "+faststart", str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        for frame in _chain(first, frames):
            if frame.shape[:2] != (h, w):
                raise RenderError(f"frame of size {frame.shape[1]}x{frame.shape[0]} in a {w}x{h} video")
            proc.stdin.write(np.ascontiguousarray(frame, dtype=np.uint8).tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    err = proc.stderr.read().decode(errors="replace").strip()
    if proc.wait() != 0:
        raise RenderError(f"ffmpeg failed: {err.splitlines()[-1] if err else f'exit {proc.returncode}'}")
    return path


def _chain(first, rest):
    yield first
    yield from rest
