"""Headless offscreen rendering of MuJoCo swarm scenes.

The OpenGL backend is chosen at the first render, not at import: importing herdsim (or mujoco, or
dm_control) first is fine. A user-set ``MUJOCO_GL`` always wins. Otherwise EGL is tried first (the NVIDIA
driver on a GPU, Mesa's software device on a CPU), then OSMesa; each is probed by loading its library
through ``ctypes`` and creating (then destroying) a real context: about 0.1 s for Mesa EGL, 5 ms for
OSMesa. The chosen backend's ``GLContext`` is given to ``mujoco.Renderer`` whatever mujoco bound when it
was imported, and is written to ``MUJOCO_GL`` / ``PYOPENGL_PLATFORM`` so child processes agree.

Rendering::

    with SwarmRenderer(model, 640, 480, camera="chase") as renderer:
        rgb = renderer.render(data)                                   # (480, 640, 3) uint8
        rgb = renderer.render(data, renderer.tracking_camera(positions))  # keeps the whole swarm in view
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import functools
import importlib.util
import logging
import math
import os
import time
import weakref
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

from herdsim.controllers.base import check_range

if TYPE_CHECKING:
    import mujoco

_LOG = logging.getLogger(__name__)

BACKENDS: tuple[str, ...] = ("egl", "osmesa")
"""Headless backends tried, in order, when ``MUJOCO_GL`` is unset."""

EGL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0"
OSMESA_PACKAGES = "libosmesa6"

# EGL / OSMesa constants (Khronos headers).
_EGL_PLATFORM_DEVICE_EXT = 0x313F
_EGL_NONE = 0x3038
_EGL_OPENGL_API = 0x30A2
_EGL_VENDOR = 0x3053
_EGL_CONFIG_ATTRIBS = (
    0x3024, 8,  # RED_SIZE
    0x3023, 8,  # GREEN_SIZE
    0x3022, 8,  # BLUE_SIZE
    0x3021, 8,  # ALPHA_SIZE
    0x3025, 24,  # DEPTH_SIZE
    0x3026, 8,  # STENCIL_SIZE
    0x3033, 0x0001,  # SURFACE_TYPE = PBUFFER_BIT
    0x3040, 0x0008,  # RENDERABLE_TYPE = OPENGL_BIT
    _EGL_NONE,
)  # fmt: skip
_OSMESA_RGBA = 0x1908


class RenderingUnavailableError(RuntimeError):
    """No OpenGL backend can render offscreen here; the message says what to install or set."""


# ---------------------------------------------------------------------------------------------------------
# Backend probes: stdlib + ctypes only, so they can run before mujoco (or PyOpenGL) is imported.


def _load_first(sonames: Sequence[str]) -> ctypes.CDLL | None:
    """The first of ``sonames`` that ``dlopen`` can load, else None."""
    for name in sonames:
        try:
            return ctypes.CDLL(name, mode=ctypes.RTLD_GLOBAL)
        except OSError:
            continue
    return None


def _pyopengl_problem(backend: str) -> str | None:
    """Why PyOpenGL cannot serve ``backend`` (missing, or pinned to another platform), else None."""
    if importlib.util.find_spec("OpenGL") is None:
        return "the Python package PyOpenGL is not installed"
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if platform and platform != backend:
        return (f"PYOPENGL_PLATFORM={platform!r} is set; mujoco's {backend} backend needs it unset "
                f"or {backend!r}")
    return None


def _probe_egl() -> str | None:
    """Create and destroy an EGL context on a device display (headless, pbuffer, desktop OpenGL).

    Returns:
        None if EGL can render offscreen here, else a one-line reason.
    """
    problem = _pyopengl_problem("egl")
    if problem:
        return problem
    egl = _load_first(("libEGL.so.1", "libEGL.so"))
    if egl is None:
        return "libEGL.so.1 could not be loaded"
    if _load_first(("libOpenGL.so.0", "libOpenGL.so", "libGL.so.1")) is None:
        return "neither libOpenGL.so.0 nor libGL.so.1 could be loaded"
    vp, i32 = ctypes.c_void_p, ctypes.c_int32
    egl.eglGetProcAddress.restype, egl.eglGetProcAddress.argtypes = vp, [ctypes.c_char_p]
    query_ptr = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    display_ptr = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if not query_ptr or not display_ptr:
        return "libEGL lacks EGL_EXT_device_enumeration / EGL_EXT_platform_device (no headless display)"
    query_devices = ctypes.CFUNCTYPE(ctypes.c_uint, i32, ctypes.POINTER(vp), ctypes.POINTER(i32))(query_ptr)
    platform_display = ctypes.CFUNCTYPE(vp, ctypes.c_uint, vp, ctypes.POINTER(i32))(display_ptr)
    egl.eglInitialize.restype, egl.eglInitialize.argtypes = ctypes.c_uint, [vp, vp, vp]
    egl.eglChooseConfig.restype = ctypes.c_uint
    egl.eglChooseConfig.argtypes = [vp, ctypes.POINTER(i32), ctypes.POINTER(vp), i32, ctypes.POINTER(i32)]
    egl.eglBindAPI.restype, egl.eglBindAPI.argtypes = ctypes.c_uint, [ctypes.c_uint]
    egl.eglCreateContext.restype, egl.eglCreateContext.argtypes = vp, [vp, vp, vp, vp]
    egl.eglDestroyContext.argtypes = [vp, vp]
    egl.eglTerminate.argtypes = [vp]
    egl.eglQueryString.restype, egl.eglQueryString.argtypes = ctypes.c_char_p, [vp, i32]

    devices, n_devices = (vp * 16)(), i32(0)
    if not query_devices(16, devices, ctypes.byref(n_devices)) or n_devices.value == 0:
        return "EGL reports no devices (no EGL vendor library: install libegl-mesa0, or the NVIDIA driver)"
    attribs = (i32 * len(_EGL_CONFIG_ATTRIBS))(*_EGL_CONFIG_ATTRIBS)
    try:
        for device in devices[: n_devices.value]:
            display = platform_display(_EGL_PLATFORM_DEVICE_EXT, device, None)
            if not display:
                continue
            # A display is one per device and process: never terminate one mujoco already initialised
            # (eglQueryString answers only on an initialised display).
            owned = not egl.eglQueryString(display, _EGL_VENDOR)
            if owned and not egl.eglInitialize(display, None, None):
                continue
            try:
                config, n_configs = vp(), i32(0)
                chosen = egl.eglChooseConfig(display, attribs, ctypes.byref(config), 1,
                                             ctypes.byref(n_configs))
                if not chosen or n_configs.value < 1 or not egl.eglBindAPI(_EGL_OPENGL_API):
                    continue
                context = egl.eglCreateContext(display, config, None, None)
                if context:
                    egl.eglDestroyContext(display, context)
                    return None
            finally:
                if owned:
                    egl.eglTerminate(display)
    finally:
        egl.eglGetError()  # leave no pending error for mujoco's own eglGetError() checks
    return (f"none of the {n_devices.value} EGL device(s) could create an OpenGL pbuffer context "
            "(Mesa needs libgl1-mesa-dri)")


def _probe_osmesa() -> str | None:
    """Create and destroy an OSMesa (software) context.

    Returns:
        None if OSMesa can render here, else a one-line reason.
    """
    problem = _pyopengl_problem("osmesa")
    if problem:
        return problem
    osmesa = _load_first(("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"))
    if osmesa is None:
        return "libOSMesa.so.8 could not be loaded"
    osmesa.OSMesaCreateContextExt.restype = ctypes.c_void_p
    osmesa.OSMesaCreateContextExt.argtypes = [ctypes.c_uint, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                              ctypes.c_void_p]
    osmesa.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
    context = osmesa.OSMesaCreateContextExt(_OSMESA_RGBA, 24, 8, 0, None)
    if not context:
        return "OSMesaCreateContextExt failed"
    osmesa.OSMesaDestroyContext(context)
    return None


_PROBES: dict[str, Callable[[], str | None]] = {"egl": _probe_egl, "osmesa": _probe_osmesa}


def probe_gl_backend(backend: str) -> str | None:
    """Check one headless backend by creating a real context with it (no mujoco import).

    Args:
        backend: ``"egl"`` or ``"osmesa"``.

    Returns:
        None if it works here, else a one-line reason why not.
    """
    if backend not in _PROBES:
        raise ValueError(f"backend = {backend!r} is invalid: it must be one of {sorted(_PROBES)}")
    return _PROBES[backend]()


def _install_hint() -> str:
    return (
        "To fix it, install a headless OpenGL library (Debian/Ubuntu):\n"
        f"  apt-get install {EGL_PACKAGES}   # EGL: Mesa on a CPU, or the NVIDIA driver on a GPU\n"
        f"  apt-get install {OSMESA_PACKAGES}   # or OSMesa (software only)\n"
        "and the Python bindings: pip install pyopengl\n"
        "then choose the backend before Python starts: export MUJOCO_GL=egl   (or MUJOCO_GL=osmesa)"
    )


def select_gl_backend() -> str:
    """The ``MUJOCO_GL`` value to use: the user's if set, else the first of :data:`BACKENDS` that works.

    Returns:
        The backend name, lower case (``"egl"``, ``"osmesa"``, or whatever the user set).

    Raises:
        RenderingUnavailableError: ``MUJOCO_GL`` is unset and no backend works; the message gives each
            probe's reason, the Debian packages to install, ``pip install pyopengl`` and how to set
            ``MUJOCO_GL``.
    """
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user:
        return user
    reasons = {}
    for backend in BACKENDS:
        reason = _PROBES[backend]()
        if reason is None:
            return backend
        reasons[backend] = reason
    tried = "\n".join(f"  {name}: {why}" for name, why in reasons.items())
    raise RenderingUnavailableError(
        f"No headless OpenGL backend works for MuJoCo offscreen rendering:\n{tried}\n{_install_hint()}"
    )


_HEADLESS_CONTEXTS = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}
"""Module of mujoco's ``GLContext`` class for each headless backend."""

_CHOSEN: list[tuple[str, type | None]] = []
"""The process's backend and its ``GLContext`` class (None: the class mujoco bound), once chosen."""


def _choose_gl_context() -> tuple[str, type | None]:
    """The backend and ``GLContext`` class every renderer of this process uses, chosen on the first call.

    Raises:
        RenderingUnavailableError: no backend works, or PyOpenGL was already imported for another
            platform (the message says what to set).
    """
    if _CHOSEN:
        return _CHOSEN[0]
    backend = select_gl_backend()
    context_class = None
    if backend in _HEADLESS_CONTEXTS:
        try:
            context_class = importlib.import_module(_HEADLESS_CONTEXTS[backend]).GLContext
        except (ImportError, AttributeError, OSError) as err:
            raise RenderingUnavailableError(_context_failure_message(err, backend)) from err
    os.environ.setdefault("MUJOCO_GL", backend)  # the same backend in child processes (video workers)
    _CHOSEN.append((backend, context_class))
    return _CHOSEN[0]


def active_gl_backend() -> str | None:
    """The backend herdsim's renderers use in this process (``"egl"``, ``"osmesa"``, ...), or None before
    the first renderer."""
    return _CHOSEN[0][0] if _CHOSEN else None


@contextlib.contextmanager
def _mujoco_gl_context(context_class: type | None) -> Iterator[None]:
    """Make ``mujoco.Renderer`` create a ``context_class`` context (None: the class mujoco bound)."""
    from mujoco.rendering.classic import gl_context

    if context_class is None:
        yield
        return
    saved = getattr(gl_context, "GLContext", None)
    gl_context.GLContext = context_class
    try:
        yield
    finally:
        gl_context.GLContext = saved


def mujoco_renderer(model: mujoco.MjModel, height: int, width: int, **kwargs: object) -> mujoco.Renderer:
    """A plain ``mujoco.Renderer`` on this process's headless backend (chosen now if not yet), for what
    :class:`SwarmRenderer` does not cover (segmentation, depth). ``kwargs`` go to ``mujoco.Renderer``.

    Raises:
        RenderingUnavailableError: no OpenGL context could be created (the message says how to fix it).
    """
    import mujoco

    backend, context_class = _choose_gl_context()
    try:
        with _mujoco_gl_context(context_class):
            return mujoco.Renderer(model, height=height, width=width, **kwargs)
    except ValueError:
        raise
    except Exception as err:
        raise RenderingUnavailableError(_context_failure_message(err, backend)) from err


def _context_failure_message(err: BaseException, backend: str) -> str:
    """Explain a failed GL context: which backend was tried, what would work, how to fix it."""
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    lines = [f"MuJoCo could not create an offscreen OpenGL context with backend {backend!r} "
             f"(MUJOCO_GL={user or 'unset'}): {type(err).__name__}: {err}"]
    working = [name for name in BACKENDS if name != backend and probe_gl_backend(name) is None]
    if working:
        lines.append(f"Backend(s) {', '.join(working)} work on this machine: set MUJOCO_GL={working[0]} in the "
                     "environment before starting Python.")
    else:
        lines.append(_install_hint())
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------
# Cameras


def camera_axes(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, right and up unit vectors ``(3,)`` of a MuJoCo free camera (angles in degrees)."""
    az, el = math.radians(azimuth), math.radians(elevation)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    right = np.array([math.sin(az), -math.cos(az), 0.0])
    return forward, right, np.cross(right, forward)


def tracking_camera(
    positions: np.ndarray,
    distance: float | None = None,
    elevation: float = -35.0,
    azimuth: float = 90.0,
    *,
    fovy: float = 45.0,
    aspect: float = 4 / 3,
    fill: float = 0.9,
    padding: float = 0.5,
) -> mujoco.MjvCamera:
    """A free camera looking at the swarm from above and behind, as close as keeps all of it in frame.

    The camera looks at the centre of the swarm's bounding box; the fitted distance is the smallest at
    which every drone, widened by ``padding``, projects inside ``fill`` of the half-width and half-height.

    Args:
        positions: ``(n, 3)`` drone positions in metres (world frame), n >= 1.
        distance: camera distance from the look-at point in metres; None fits it.
        elevation: degrees; negative looks down (-90 is straight down).
        azimuth: degrees from +x of the direction the camera looks (90: looks north, from the south).
        fovy: vertical field of view in degrees (``model.vis.global_.fovy``).
        aspect: image width / height.
        fill: fraction of the half-frame the swarm may reach, in (0, 1].
        padding: metres added around each drone (its size).

    Returns:
        A ``mujoco.MjvCamera`` of type ``mjCAMERA_FREE``.
    """
    import mujoco

    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] != 3 or not np.isfinite(p).all():
        raise ValueError(f"positions must be a finite (n, 3) array with n >= 1, got shape {p.shape}")
    check_range("tracking_camera", "fill", fill, 0.0, 1.0, low_open=True)
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    if distance is None:
        # A point q (relative to the look-at point) sits at depth q.f + D in front of the camera; it is in
        # frame when |q.r| <= depth * tan(half-width) and |q.u| <= depth * tan(half-height).
        forward, right, up = camera_axes(azimuth, elevation)
        tan_v = fill * math.tan(math.radians(fovy) / 2)
        tan_h = tan_v * aspect
        q = p - centre
        need = np.maximum((np.abs(q @ right) + padding) / tan_h, (np.abs(q @ up) + padding) / tan_v)
        distance = float((need - q @ forward).max())
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = centre
    camera.distance = distance
    camera.elevation = elevation
    camera.azimuth = azimuth
    return camera


# ---------------------------------------------------------------------------------------------------------
# Renderer

CameraSpec = str | int
"""A model camera by name, or by id (-1: MuJoCo's default free camera)."""

_FAST_OFF_FLAGS = ("mjRND_SHADOW", "mjRND_REFLECTION")
_LIVE_RENDERERS: weakref.WeakSet[SwarmRenderer] = weakref.WeakSet()


def _close_live_renderers() -> None:
    # Free GL contexts while PyOpenGL still works (mujoco's own __del__ fails at teardown on OSMesa).
    for renderer in list(_LIVE_RENDERERS):
        renderer.close()


@functools.cache
def _close_renderers_at_exit() -> None:
    # Registered after mujoco's first GL context, so it runs before mujoco's own EGL teardown (LIFO).
    atexit.register(_close_live_renderers)


def check_framebuffer(model: mujoco.MjModel, width: int, height: int) -> None:
    """Raise ``ValueError`` naming the ``<global offwidth offheight>`` to set if the image does not fit.

    Args:
        model: the compiled model whose offscreen framebuffer is checked.
        width: image width in pixels.
        height: image height in pixels.
    """
    buf_w, buf_h = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
    if width > buf_w or height > buf_h:
        raise ValueError(
            f"Image {width}x{height} does not fit the model's offscreen framebuffer {buf_w}x{buf_h}. "
            f'Add <visual><global offwidth="{max(width, buf_w)}" offheight="{max(height, buf_h)}"/></visual> '
            "to the scene MJCF, or render a smaller image."
        )


@contextlib.contextmanager
def _offscreen_samples(model: mujoco.MjModel, samples: int | None) -> Iterator[None]:
    """Temporarily set ``model.vis.quality.offsamples`` (read once, when the GL context is made)."""
    if samples is None:
        yield
        return
    quality = model.vis.quality
    saved = int(quality.offsamples)
    quality.offsamples = samples
    try:
        yield
    finally:
        quality.offsamples = saved


class SwarmRenderer:
    """Offscreen RGB renderer for a swarm scene (a thin layer over ``mujoco.Renderer``).

    The ``fast`` preset (default) turns off multisampling, shadows and floor reflections: on Mesa's
    software rasteriser that is about 12x faster (0.8 -> 9-14 frames/s at 640x480, 50 drones); on a
    GPU it hardly matters. The skybox, haze and lights stay on.

    Args:
        model: compiled ``mujoco.MjModel`` of the scene.
        width: image width in pixels (<= ``model.vis.global_.offwidth``).
        height: image height in pixels (<= ``model.vis.global_.offheight``).
        camera: default camera: a model camera name (``"top"``, ``"chase"``), its id, or -1 for MuJoCo's
            free camera.
        fast: apply the fast preset.
        max_geom: capacity of the visual scene (geoms drawn per frame).

    Raises:
        ValueError: the image is larger than the model's offscreen framebuffer (the message gives the
            ``<global offwidth=... offheight=...>`` to set), or the camera does not exist.
        RenderingUnavailableError: no OpenGL context could be created (the message says how to fix it).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 640,
        height: int = 480,
        camera: CameraSpec = "top",
        *,
        fast: bool = True,
        max_geom: int = 10000,
    ) -> None:
        import mujoco

        for name, value in (("width", width), ("height", height), ("max_geom", max_geom)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"SwarmRenderer.{name} = {value!r} is invalid: it must be an integer >= 1")
        check_framebuffer(model, width, height)
        self._model = model
        self._renderer: mujoco.Renderer | None = None
        self._camera = self._resolve_camera(camera)
        with _offscreen_samples(model, 0 if fast else None):
            self._renderer = mujoco_renderer(model, height, width, max_geom=max_geom)
        if fast:
            for flag in _FAST_OFF_FLAGS:
                self._renderer.scene.flags[getattr(mujoco.mjtRndFlag, flag)] = 0
        _LIVE_RENDERERS.add(self)
        _close_renderers_at_exit()

    @property
    def model(self) -> mujoco.MjModel:
        """The model this renderer draws."""
        return self._model

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return self._live().width

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return self._live().height

    @property
    def scene(self) -> mujoco.MjvScene:
        """The underlying ``mujoco.MjvScene`` (e.g. to change ``scene.flags``)."""
        return self._live().scene

    def _live(self) -> mujoco.Renderer:
        if self._renderer is None:
            raise RuntimeError("SwarmRenderer is closed")
        return self._renderer

    def _resolve_camera(self, camera: CameraSpec | mujoco.MjvCamera) -> int | mujoco.MjvCamera:
        """A camera id (or the given free camera), validated against the model."""
        import mujoco

        if isinstance(camera, mujoco.MjvCamera):
            return camera
        names = [self._model.camera(i).name for i in range(self._model.ncam)]
        if isinstance(camera, str):
            if camera not in names:
                raise ValueError(f"camera {camera!r} is not in the model; its cameras are {names} "
                                 "(or pass -1 for the free camera)")
            return names.index(camera)
        is_int = isinstance(camera, (int, np.integer)) and not isinstance(camera, bool)
        if is_int and -1 <= camera < len(names):
            return int(camera)
        raise ValueError(f"camera = {camera!r} is invalid: it must be a name in {names}, "
                         f"an id in [-1, {len(names)}), or a mujoco.MjvCamera")

    def render(self, data: mujoco.MjData, camera: CameraSpec | mujoco.MjvCamera | None = None) -> np.ndarray:
        """Draw the current state.

        Args:
            data: ``mujoco.MjData`` of ``model`` (positions as of the last ``mj_step``/``mj_forward``).
            camera: None for the default camera, a camera name or id, or a ``mujoco.MjvCamera``
                (e.g. from :meth:`tracking_camera`).

        Returns:
            ``(height, width, 3)`` uint8 RGB image, a new array on every call (never a view of a buffer).
        """
        renderer = self._live()
        renderer.update_scene(data, camera=self._camera if camera is None else self._resolve_camera(camera))
        return renderer.render()

    def tracking_camera(
        self,
        positions: np.ndarray,
        distance: float | None = None,
        elevation: float = -35.0,
        azimuth: float = 90.0,
        *,
        fill: float = 0.9,
        padding: float = 0.5,
    ) -> mujoco.MjvCamera:
        """:func:`tracking_camera` with this model's field of view and this image's aspect ratio.

        Logs a warning when the swarm would reach past the far clipping plane
        (``model.vis.map.zfar * model.stat.extent``).
        """
        renderer, fovy = self._live(), float(self._model.vis.global_.fovy)
        camera = tracking_camera(positions, distance, elevation, azimuth, fovy=fovy,
                                 aspect=renderer.width / renderer.height, fill=fill, padding=padding)
        p = np.asarray(positions, dtype=float)
        reach = camera.distance + float(np.linalg.norm(p - np.asarray(camera.lookat), axis=1).max())
        far = float(self._model.vis.map.zfar * self._model.stat.extent)
        if reach > far:
            _LOG.warning("tracking camera reaches %.1f m but the far clip plane is at %.1f m; raise "
                         "<visual><map zfar=...> or <statistic extent=...> in the scene MJCF", reach, far)
        return camera

    def close(self) -> None:
        """Free the GL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        _LIVE_RENDERERS.discard(self)

    def __enter__(self) -> SwarmRenderer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __del__(self) -> None:
        # __init__ may have failed before _renderer existed.
        if getattr(self, "_renderer", None) is not None:
            self.close()


def benchmark(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    cameras: Sequence[CameraSpec] = ("top", "chase"),
    *,
    width: int = 640,
    height: int = 480,
    frames: int = 30,
) -> list[dict[str, float | str]]:
    """Frames per second of :class:`SwarmRenderer` for each camera, fast and full-quality presets.

    Args:
        model: compiled scene.
        data: its state (held fixed while timing).
        cameras: cameras to time.
        width: image width in pixels.
        height: image height in pixels.
        frames: frames timed per row (after one warm-up frame).

    Returns:
        One row per (preset, camera): ``{"backend", "preset", "camera", "fps"}``.
    """
    rows: list[dict[str, float | str]] = []
    for fast in (True, False):
        with SwarmRenderer(model, width, height, camera=-1, fast=fast) as renderer:
            for camera in cameras:
                renderer.render(data, camera)
                start = time.perf_counter()
                for _ in range(frames):
                    renderer.render(data, camera)
                fps = frames / (time.perf_counter() - start)
                rows.append({"backend": active_gl_backend() or "?", "preset": "fast" if fast else "full",
                             "camera": str(camera), "fps": fps})
    return rows
