"""Offscreen OpenGL for MuJoCo, and the MuJoCo camera that matches a pinhole sensor.

MuJoCo picks its OpenGL platform from the environment variable ``MUJOCO_GL``
when it is *first imported*, so :func:`select_gl_backend` must run before any
``import mujoco`` (it imports mujoco itself, after setting the variable).

Camera frames
-------------
pnmpc's sensor frame S (``CONVENTIONS.md``) is OpenCV's camera frame: x to the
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
:func:`camera_intrinsic_attributes`.  :func:`fovy_deg` gives the older
``fovy`` for a centred, square-pixel camera.
"""

from __future__ import annotations

import functools
import math
import os
from typing import Any

import numpy as np

from pnmpc.errors import CameraConfigError, MissingExtraError, RenderingUnavailableError
from pnmpc.platform import CameraIntrinsics

__all__ = [
    "R_SC",
    "GlBackend",
    "camera_intrinsic_attributes",
    "fovy_deg",
    "import_mujoco",
    "mujoco_camera_rotation",
    "rendering_skip_reason",
    "select_gl_backend",
]

#: Rotation between the sensor frame S (OpenCV: y down, z forward) and a MuJoCo camera frame (y up, looks along -z).
R_SC = np.diag([1.0, -1.0, -1.0])
R_SC.setflags(write=False)

#: Largest relative difference of fx and fy that :func:`fovy_deg` accepts (a fovy camera has square pixels).
FOCAL_ASPECT_TOL = 1e-6


class GlBackend:
    """The ``MUJOCO_GL`` values tried, in order (a user's own ``MUJOCO_GL`` is respected)."""

    EGL = "egl"
    OSMESA = "osmesa"


def select_gl_backend() -> str:
    """Choose MuJoCo's offscreen OpenGL platform and check that it makes a context.

    Returns
    -------
    str
        The ``MUJOCO_GL`` in use (``"egl"`` or ``"osmesa"``, or the user's own).

    Raises
    ------
    RenderingUnavailableError
        If no tried backend makes a context (the message names the missing library).
    MissingExtraError
        If mujoco is not installed.
    """
    raise NotImplementedError


def rendering_skip_reason() -> str | None:
    """Why offscreen rendering cannot run here, or None when it can (cached, for ``pytest.skip``)."""
    raise NotImplementedError


def import_mujoco() -> Any:
    """``mujoco``, imported after :func:`select_gl_backend` (raises MissingExtraError / RenderingUnavailableError)."""
    raise NotImplementedError


def fovy_deg(intrinsics: CameraIntrinsics) -> float:
    """MuJoCo ``fovy`` (deg) of a pinhole camera: ``2 atan(height / (2 fy))``.

    Refuses ``fx != fy`` (relative tolerance :data:`FOCAL_ASPECT_TOL`) with a
    :class:`CameraConfigError`; use :func:`camera_intrinsic_attributes` then.
    """
    raise NotImplementedError


def camera_intrinsic_attributes(intrinsics: CameraIntrinsics) -> dict[str, str]:
    """MJCF ``<camera>`` attributes (as strings) that render exactly these intrinsics.

    Returns ``{"resolution": "W H", "sensorsize": ..., "focalpixel": "fx fy",
    "principalpixel": ...}``; see the module docstring.
    """
    raise NotImplementedError


def mujoco_camera_rotation(R_BS: np.ndarray) -> np.ndarray:
    """Orientation in the body of the MuJoCo camera of a sensor with orientation ``R_BS``: ``R_BS @ R_SC``."""
    return np.asarray(R_BS, dtype=float) @ R_SC
