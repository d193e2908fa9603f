"""Offscreen OpenGL for MuJoCo, and the MuJoCo camera that matches a pinhole sensor.

MuJoCo picks its OpenGL platform from the environment variable ``MUJOCO_GL``
when it is *first imported*, so :func:`select_gl_backend` must run before any
``import mujoco`` (it imports mujoco itself, after setting the variable).

Camera frames
-------------
pnmpc's sensor frame S (``docs/formats.md``) is OpenCV's camera frame: x to the
image right, y down the image, z along the optical axis.  A MuJoCo camera C
looks along its **-z** with **y up** the image and x to the right.  So the two
differ by a half turn about x::

    R_SC = diag(1, -1, -1)        (= R_CS; a point M_C = R_SC^T M_S = [X, -Y, -Z])
    R_BC = R_BS @ R_SC            (orientation of the MuJoCo camera in the body)

and the MJCF camera of a sensor at ``r_S`` with ``R_BS`` is
``<camera pos="r_S" quat="quat(R_BS @ R_SC)" .../>`` inside the body.  For the
usual down-looking sensor (``rotation_rpy_deg: [180, 0, 0]``, ``R_BS = Rx(pi)``)
``R_BC`` is the identity: the MuJoCo camera's -z is the body's -z.

Intrinsics
----------
MuJoCo >= 3.2 cameras take ``resolution``, ``sensorsize``, ``focalpixel`` and
``principalpixel`` (MJCF) / ``resolution``, ``sensor_size``, ``focal_pixel``,
``principal_pixel`` (``MjSpec``), so a camera with ``fx != fy`` or an
off-centre principal point is rendered exactly: use
:func:`camera_intrinsic_attributes` (or :func:`set_spec_camera_intrinsics`).
Measured on MuJoCo 4.1 with OpenCV's pixel convention (pixel centres at
integers): the principal point lies at ``(W/2 - 1/2 - px, H/2 - 1/2 - py)`` for
``principalpixel = (px, py)``, so ``cx = W/2`` needs ``px = -1/2``; rendered
points then match the pinhole projection to better than 0.1 px
(``tests/test_apriltag.py``).  :func:`fovy_deg` gives the older ``fovy`` for a
square-pixel camera centred within :data:`PRINCIPAL_POINT_TOL_PX`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import gc
import math
import os
import subprocess
import sys
from typing import Any

import numpy as np

from pnmpc.errors import CameraConfigError, MissingExtraError, RenderingUnavailableError
from pnmpc.platform import CameraIntrinsics

__all__ = [
    "FOCAL_ASPECT_TOL",
    "PRINCIPAL_POINT_TOL_PX",
    "R_SC",
    "GlBackend",
    "add_tag_material",
    "camera_intrinsic_attributes",
    "fovy_deg",
    "import_mujoco",
    "mujoco_camera_rotation",
    "principal_offset_px",
    "rendering_skip_reason",
    "select_gl_backend",
    "set_spec_camera_intrinsics",
    "tag_geom_half_size",
]

#: Rotation between the sensor frame S (OpenCV: y down, z forward) and a MuJoCo camera frame (y up, looks along -z).
R_SC = np.diag([1.0, -1.0, -1.0])
R_SC.setflags(write=False)

#: Largest relative difference of fx and fy that :func:`fovy_deg` accepts (a fovy camera has square pixels).
FOCAL_ASPECT_TOL = 1e-6

#: Largest distance (px) of the principal point from the image centre that :func:`fovy_deg` accepts.
PRINCIPAL_POINT_TOL_PX = 1.0

# Nominal pixel pitch of the MJCF sensorsize; it drops out of the projection (see camera_intrinsic_attributes).
_PIXEL_PITCH_M = 1e-3

# The probe of _context_problem: an empty world rendered at 8x8 px.
_PROBE_MJCF = '<mujoco><visual><global offwidth="8" offheight="8"/></visual></mujoco>'
_PROBE_PX = 8
_PROBE_TIMEOUT_S = 120.0  # a child interpreter importing mujoco on a loaded machine

_EXTRA_HINT = "install the optional extra: pip install 'pnmpc[mujoco]'"


class GlBackend:
    """The ``MUJOCO_GL`` values tried, in order (a user's own ``MUJOCO_GL`` is respected)."""

    EGL = "egl"
    OSMESA = "osmesa"
    ORDER = (EGL, OSMESA)


# The library each backend needs: the name for ctypes.util.find_library, and the file name in messages.
_SONAME = {GlBackend.EGL: "EGL", GlBackend.OSMESA: "OSMesa"}
_LIBRARY = {GlBackend.EGL: "libEGL.so.1", GlBackend.OSMESA: "libOSMesa.so"}


def select_gl_backend() -> str:
    """Choose MuJoCo's offscreen OpenGL platform and check that it makes a context.

    A ``MUJOCO_GL`` set by the user is kept (and checked).  Otherwise EGL is
    tried, then OSMesa, among those whose library is found.  Once mujoco is
    imported its platform is fixed for the process, so a backend that is not
    the last candidate is first tried in a child interpreter.  The check
    renders one 8×8 frame of an empty world with ``mujoco.Renderer``.  The
    result is cached; if mujoco was imported before the first call (without
    ``MUJOCO_GL``), the platform it chose is only checked.

    Returns
    -------
    str
        The ``MUJOCO_GL`` in use (``"egl"`` or ``"osmesa"``, or the user's own).

    Raises
    ------
    RenderingUnavailableError
        If no backend makes a context; the message names the missing library.
    MissingExtraError
        If mujoco is not installed.
    """
    return _select()


@functools.lru_cache(maxsize=1)
def _select() -> str:
    user = os.environ.get("MUJOCO_GL")
    already = "mujoco" in sys.modules
    if user or already:
        # The platform is already fixed (by the user, or by an earlier import of mujoco).
        chosen = user or "glfw"
        problem = _context_problem(chosen)
        if problem is not None:
            hint = "" if user else " (mujoco was imported before select_gl_backend() could set MUJOCO_GL)"
            raise RenderingUnavailableError(
                f"offscreen rendering with MUJOCO_GL={chosen} is unavailable here{hint}: {problem}"
            )
        return chosen
    present = [c for c in GlBackend.ORDER if _library_present(c)]
    problems = [f"{c}: {_LIBRARY[c]} not found" for c in GlBackend.ORDER if c not in present]
    for position, candidate in enumerate(present):
        if position < len(present) - 1:
            # Importing mujoco fixes its platform for the process, so while another backend is left
            # a candidate is tried in a child process first.
            problem = _probe_in_child(candidate)
            if problem is not None:
                problems.append(f"{candidate}: {problem}")
                continue
        os.environ["MUJOCO_GL"] = candidate
        os.environ.setdefault("PYOPENGL_PLATFORM", candidate)
        problem = _context_problem(candidate)
        if problem is None:
            return candidate
        problems.append(f"{candidate}: {problem}")
        break
    raise RenderingUnavailableError(
        "no offscreen OpenGL here ("
        + "; ".join(problems)
        + "): install libEGL (e.g. libegl1) or libOSMesa (libosmesa6)"
    )


def _probe_in_child(backend: str) -> str | None:
    """:func:`_context_problem` of ``backend`` in a fresh interpreter (None when it renders)."""
    code = (
        "import sys\n"
        "from pnmpc.perception import render_backend as rb\n"
        "problem = rb._context_problem(sys.argv[1])\n"
        "print(problem or '', end='')\n"
    )
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        result = subprocess.run(
            [sys.executable, "-c", code, backend],
            env=env,
            capture_output=True,
            text=True,
            timeout=_PROBE_TIMEOUT_S,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"probe failed: {type(exc).__name__}"
    if result.returncode != 0:
        last = (result.stderr.strip().splitlines() or ["(no message)"])[-1]
        return f"probe exited with status {result.returncode}: {last}"
    return result.stdout.strip() or None


def _library_present(backend: str) -> bool:
    return ctypes.util.find_library(_SONAME[backend]) is not None or _loadable(_LIBRARY[backend])


def _loadable(soname: str) -> bool:
    try:
        ctypes.CDLL(soname)
    except OSError:
        return False
    return True


def _context_problem(backend: str) -> str | None:
    """None if a tiny offscreen frame can be rendered with ``backend``, else the reason in one line."""
    mujoco = _import_mujoco_module()
    # A failed GL context complains again from its __del__; that second message says nothing new.
    hook = sys.unraisablehook
    sys.unraisablehook = lambda _unraisable: None
    try:
        model = mujoco.MjModel.from_xml_string(_PROBE_MJCF)
        data = mujoco.MjData(model)
        renderer = mujoco.Renderer(model, _PROBE_PX, _PROBE_PX)
        try:
            renderer.update_scene(data)
            image = renderer.render()
        finally:
            renderer.close()
        if image.shape != (_PROBE_PX, _PROBE_PX, 3):
            raise RuntimeError(f"rendered a frame of shape {image.shape}")
    except Exception as exc:  # noqa: BLE001 - PyOpenGL, GLFW and mujoco raise many types here
        library = _LIBRARY.get(backend, f"the OpenGL library of MUJOCO_GL={backend}")
        first = (str(exc).strip().splitlines() or [""])[0]
        return f"{library}: {type(exc).__name__}: {first}"
    finally:
        gc.collect()
        sys.unraisablehook = hook
    return None


def _import_mujoco_module() -> Any:
    try:
        import mujoco  # type: ignore[import-untyped]
    except ImportError as exc:
        raise MissingExtraError(f"the MuJoCo engine needs mujoco: {_EXTRA_HINT}") from exc
    return mujoco


@functools.lru_cache(maxsize=1)
def rendering_skip_reason() -> str | None:
    """Why offscreen rendering cannot run here, or None when it can (cached, for ``pytest.skip``).

    Returns
    -------
    str or None
        The one-line message of the :class:`RenderingUnavailableError` or
        :class:`MissingExtraError` that :func:`select_gl_backend` raises here.
    """
    try:
        select_gl_backend()
    except (RenderingUnavailableError, MissingExtraError) as exc:
        return str(exc)
    return None


def import_mujoco() -> Any:
    """``mujoco``, imported after :func:`select_gl_backend` has chosen and checked the OpenGL platform.

    Raises
    ------
    MissingExtraError, RenderingUnavailableError
        As :func:`select_gl_backend`.
    """
    select_gl_backend()
    return _import_mujoco_module()


def fovy_deg(intrinsics: CameraIntrinsics) -> float:
    """MuJoCo ``fovy`` (deg) of a pinhole camera: ``2 atan(height / (2 fy))``.

    A ``fovy`` camera has square pixels and its principal point at the image
    centre, ``((W - 1) / 2, (H - 1) / 2)`` in OpenCV pixels; so the common
    ``cx = W / 2`` renders 0.5 px off.  :func:`camera_intrinsic_attributes`
    is exact and is what pnmpc's MJCF uses.

    Parameters
    ----------
    intrinsics : CameraIntrinsics

    Returns
    -------
    float
        Vertical field of view, deg.

    Raises
    ------
    CameraConfigError
        If ``|fx - fy| > FOCAL_ASPECT_TOL * fy``, or the principal point is more
        than :data:`PRINCIPAL_POINT_TOL_PX` from the image centre.
    """
    k = _intrinsics(intrinsics)
    if abs(k.fx - k.fy) > FOCAL_ASPECT_TOL * k.fy:
        raise CameraConfigError(
            f"a MuJoCo fovy camera has square pixels: fx = {k.fx} px and fy = {k.fy} px differ; "
            "use camera_intrinsic_attributes()"
        )
    off = max(abs(k.cx - (k.width - 1) / 2), abs(k.cy - (k.height - 1) / 2))
    if off > PRINCIPAL_POINT_TOL_PX:
        raise CameraConfigError(
            f"a MuJoCo fovy camera has its principal point at the image centre: (cx, cy) = ({k.cx}, {k.cy}) px "
            f"is {off:.3g} px from it (tolerance {PRINCIPAL_POINT_TOL_PX} px); use camera_intrinsic_attributes()"
        )
    return math.degrees(2.0 * math.atan(0.5 * k.height / k.fy))


def principal_offset_px(intrinsics: CameraIntrinsics) -> tuple[float, float]:
    """MuJoCo's ``principalpixel`` for OpenCV's ``(cx, cy)``: ``(W/2 - 1/2 - cx, H/2 - 1/2 - cy)``, px.

    Measured on MuJoCo 4.1 (``tests/test_apriltag.py`` pins it): the principal
    point of a camera with ``principalpixel = (px, py)`` is at OpenCV pixel
    ``(W/2 - 1/2 - px, H/2 - 1/2 - py)`` (pixel centres at integers).
    """
    k = _intrinsics(intrinsics)
    return (0.5 * k.width - 0.5 - k.cx, 0.5 * k.height - 0.5 - k.cy)


def camera_intrinsic_attributes(intrinsics: CameraIntrinsics) -> dict[str, str]:
    """MJCF ``<camera>`` attributes that render exactly these intrinsics (MuJoCo >= 3.2).

    Render with ``mujoco.Renderer(model, height, width)`` of the same size.
    ``sensorsize`` only switches MuJoCo to intrinsic mode: with ``focalpixel``
    and ``principalpixel`` given in pixels its value (1 mm pixels here) drops out.
    :func:`set_spec_camera_intrinsics` does the same on an ``MjSpec`` camera.

    Parameters
    ----------
    intrinsics : CameraIntrinsics

    Returns
    -------
    dict of str to str
        ``resolution``, ``sensorsize``, ``focalpixel``, ``principalpixel``,
        e.g. ``{"resolution": "640 480", "sensorsize": "0.64 0.48",
        "focalpixel": "286 286", "principalpixel": "-0.5 -0.5"}``.
    """
    k = _intrinsics(intrinsics)
    px, py = principal_offset_px(k)
    return {
        "resolution": f"{k.width} {k.height}",
        "sensorsize": f"{_fmt(k.width * _PIXEL_PITCH_M)} {_fmt(k.height * _PIXEL_PITCH_M)}",
        "focalpixel": f"{_fmt(k.fx)} {_fmt(k.fy)}",
        "principalpixel": f"{_fmt(px)} {_fmt(py)}",
    }


def set_spec_camera_intrinsics(camera: Any, intrinsics: CameraIntrinsics) -> None:
    """Set an ``MjSpec`` camera (``mujoco.MjsCamera``) to these intrinsics, as :func:`camera_intrinsic_attributes`."""
    k = _intrinsics(intrinsics)
    camera.resolution = [float(k.width), float(k.height)]
    camera.sensor_size = [k.width * _PIXEL_PITCH_M, k.height * _PIXEL_PITCH_M]
    camera.focal_pixel = [k.fx, k.fy]
    camera.principal_pixel = list(principal_offset_px(k))


def add_tag_material(spec: Any, name: str = "tag", tag_id: int = 0, pixels_per_cell: int = 32) -> str:
    """Add a tag36h11 texture and a matte material showing it to an ``MjSpec``; returns the material's name.

    The pixels go in directly (``MjSpec`` textures take a buffer: no PNG
    file).  Put the material on a box of half-size
    :func:`tag_geom_half_size` ``(tag_size_m)``; on its +z face the tag frame
    has the geom's x and y axes (see :mod:`pnmpc.perception.apriltag`).  The
    material has no specular highlight: a clipped white shrinks the black
    square (keep the lights' sum below 1 as well).

    Parameters
    ----------
    spec : mujoco.MjSpec
    name : str
        Name of the material; the texture is ``name + "_texture"``.
    tag_id, pixels_per_cell : int
        As :func:`pnmpc.perception.apriltag.tag_texture`.
    """
    from pnmpc.perception.apriltag import tag_texture

    mujoco = import_mujoco()
    image = tag_texture(tag_id, pixels_per_cell)
    texture = spec.add_texture(
        name=f"{name}_texture",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1],
        height=image.shape[0],
        nchannel=3,
    )
    texture.data = image.tobytes()
    material = spec.add_material(name=name, specular=0.0, shininess=0.0, reflectance=0.0)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}_texture"
    return name


def tag_geom_half_size(tag_size_m: float) -> float:
    """Half-edge of the textured square whose black square is ``tag_size_m`` wide: ``tag_size_m / 0.8 / 2``, m."""
    from pnmpc.perception.apriltag import BLACK_FRACTION

    return 0.5 * float(tag_size_m) / BLACK_FRACTION


def _intrinsics(value: Any) -> CameraIntrinsics:
    if not isinstance(value, CameraIntrinsics):
        raise CameraConfigError(f"intrinsics must be a pnmpc.CameraIntrinsics, got {type(value).__name__}")
    return value


def _fmt(x: float) -> str:
    return repr(float(x))


def mujoco_camera_rotation(R_BS: np.ndarray) -> np.ndarray:
    """Orientation in the body of the MuJoCo camera of a sensor with orientation ``R_BS``: ``R_BS @ R_SC``."""
    return np.asarray(R_BS, dtype=float) @ R_SC
