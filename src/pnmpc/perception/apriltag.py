"""AprilTag (tag36h11) texture and detector: OpenCV ``cv2.aruco`` detection and ``solvePnP`` pose.

Tag frame T (OpenCV's marker frame): origin at the tag centre, x to the right
and y up *in the tag image as drawn by* :func:`tag_texture`, z out of the
printed face (towards a camera that sees it).  ``tag_size_m`` is the edge of
the black square (OpenCV's ``markerLength``); the texture adds one white cell
of margin on each side, so the textured square is ``tag_size_m / 0.8`` wide.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pnmpc.platform import CameraIntrinsics

__all__ = ["TagDetection", "TagDetector", "tag_texture", "write_tag_texture"]

#: Cells across the texture: 6 data + 2 black border + 2 white margin.
TEXTURE_CELLS = 10
#: Fraction of the texture width that the black square covers.
BLACK_FRACTION = 0.8


def tag_texture(tag_id: int = 0, pixels_per_cell: int = 32) -> NDArray[np.uint8]:
    """tag36h11 ``tag_id`` as an RGB image, shape (10 ppc, 10 ppc, 3), uint8, with one white cell of margin."""
    raise NotImplementedError


def write_tag_texture(path: str | Path, tag_id: int = 0, pixels_per_cell: int = 32) -> Path:
    """Write :func:`tag_texture` as a PNG file (for an MJCF ``<texture file=...>``); returns the path."""
    raise NotImplementedError


@dataclass(frozen=True, eq=False)
class TagDetection:
    """One detected tag.

    Attributes
    ----------
    tag_id : int
    corners_px : ndarray, shape (4, 2)
        Corners of the black square, px (OpenCV pixel centres at integers),
        in OpenCV's order: tag top-left, top-right, bottom-right, bottom-left.
    position_S : ndarray, shape (3,)
        Tag centre in the sensor frame S, m.
    rotation_S : ndarray, shape (3, 3)
        Orientation of the tag frame T in S (maps T coordinates to S).
    reprojection_error_px : float
        RMS distance of the 4 detected corners from the reprojected pose, px.
    """

    tag_id: int
    corners_px: NDArray[np.float64]
    position_S: NDArray[np.float64]
    rotation_S: NDArray[np.float64]
    reprojection_error_px: float


class TagDetector:
    """Detect one tag36h11 tag in an RGB image and estimate its pose in S.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
        The camera's pinhole model (no distortion).
    tag_size_m : float
        Edge of the black square, m.
    tag_id : int, optional
        Only this tag is reported; any tag36h11 tag if None.
    """

    def __init__(self, intrinsics: CameraIntrinsics, tag_size_m: float, tag_id: int | None = None) -> None:
        raise NotImplementedError

    def detect(self, image_rgb: NDArray[np.uint8]) -> TagDetection | None:
        """The tag in ``image_rgb`` (shape (height, width, 3), uint8), or None (a dropout)."""
        raise NotImplementedError
