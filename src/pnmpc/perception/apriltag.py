"""AprilTag (tag36h11) texture and detector: OpenCV ``cv2.aruco`` detection and ``solvePnP`` pose.

Tag frame T (OpenCV's marker frame): origin at the tag centre, x to the right
and y up *in the tag image as drawn by* :func:`tag_texture`, z out of the
printed face (towards a camera that sees it).  ``tag_size_m`` is the edge of
the black square (OpenCV's ``markerLength``); the texture adds one white cell
of margin on each side, so the textured square is ``tag_size_m / 0.8`` wide.

Pixels follow OpenCV: the centre of pixel (row i, column j) is ``(u, v) = (j, i)``.

Speed: :meth:`TagDetector.find` can search a box of the image only (the
corners it gives are then those of the whole image, bit for bit, or it says
the box is not conclusive), and one whole-image :meth:`TagDetector.find`
serves several detectors (:meth:`TagDetector.detect_gray` with ``quads``).

In MuJoCo (checked in ``tests/test_apriltag.py``): a 2-D texture
(:func:`pnmpc.perception.render_backend.add_tag_material` puts
``tag_texture()`` into an ``MjSpec`` from a buffer; :func:`write_tag_texture`
writes a PNG for a file-based MJCF) on a box geom of half-size
``tag_size_m / 0.8 / 2`` shows the tag on each face; on the box's +z face the
tag frame T has the geom's x and y axes, so a mocap body's yaw is the tag's.
Keep the tag's white below saturation (e.g. directional light 0.4, headlight
0.15 ambient and diffuse, material ``specular=0``): a clipped white eats into
the black square by 0.3 px per edge, a 2 % (3 cm at 1.5 m) depth error.

A detection is refused (``None``, a real dropout) when

* no tag36h11 tag (of the wanted id) is found;
* a corner lies within :data:`BORDER_MARGIN_PX` of the image border (the tag
  is partly outside the image; OpenCV's own ``minDistanceToBorder`` check is
  set to the same margin).  In practice OpenCV already finds no quad when the
  black square comes within about 2 cells of the border (10 px for a 0.2 m
  tag seen from 1.45 m by quad_x's camera; measured in ``tests/test_apriltag.py``);
* the tag is too small: the square root of its area in the image is below
  :data:`MIN_TAG_SIZE_PX` (1.5 px per cell of the 8-cell black square).  On
  noise-free synthetic fronto-parallel views OpenCV read a 14 px tag (depth
  error 0.3 %); at 11-12 px it reads the tag at some sub-pixel positions and
  not at others (1.2 % depth error when it does), and below 10 px only now and
  then (5 % at 8 px);
* the view is too oblique: the angle between the tag's normal and the line of
  sight exceeds :data:`MAX_OBLIQUITY_DEG`.  Noise-free rendered views from
  0.9 m still give the tag within 1 mm up to 77 deg and OpenCV finds no quad
  from 78 deg, so the margin is kept for real images (noise, blur, lighting),
  where the corner error grows as the foreshortened cells shrink;
* the pose does not explain the corners: RMS reprojection error above
  :data:`MAX_REPROJECTION_ERROR_PX`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pnmpc._bounds import Bound, bound, check_number
from pnmpc.errors import MissingExtraError, TagDetectionError, short_repr
from pnmpc.platform import CameraIntrinsics

__all__ = [
    "BLACK_FRACTION",
    "BORDER_MARGIN_PX",
    "MAX_OBLIQUITY_DEG",
    "MAX_REPROJECTION_ERROR_PX",
    "MIN_TAG_SIZE_PX",
    "TEXTURE_CELLS",
    "TagDetection",
    "TagDetector",
    "refine_corners",
    "tag_object_points",
    "tag_texture",
    "write_tag_texture",
]

#: Cells across the texture: 6 data + 2 black border + 2 white margin.
TEXTURE_CELLS = 10
#: Cells across the black square (6 data + 2 border).
BLACK_CELLS = 8
#: Fraction of the texture width that the black square covers.
BLACK_FRACTION = BLACK_CELLS / TEXTURE_CELLS

#: Default thresholds of :class:`TagDetector` (see the module docstring).
MIN_TAG_SIZE_PX = 12.0
MAX_OBLIQUITY_DEG = 70.0
BORDER_MARGIN_PX = 2.0
MAX_REPROJECTION_ERROR_PX = 2.0

# Ranges of this module's own inputs (the tag size is the scenario's camera.tag_size_m).
_PIXELS_PER_CELL = Bound(1, 256, "px", integer=True)  # a texture of at most 2560 px across
_TAG_ID = Bound(0, 586, "", integer=True)  # tag36h11 has 587 codes
_MIN_TAG_SIZE = Bound(4.0, 1e4, "px")
_OBLIQUITY = Bound(0.0, 90.0, "deg", lo_open=True, hi_open=True)
_BORDER = Bound(0.0, 1e3, "px")
_REPROJECTION = Bound(0.0, 1e3, "px", lo_open=True)

# Edge fit (pnmpc.perception.tag_edges.refine_corners): passes, each from the previous fit's corners,
# until no corner moves more than:
_EDGE_PASSES = 3
_EDGE_CONVERGED_PX = 0.02

# Each corner's successor around a quadrilateral.
_NEXT = np.array([1, 2, 3, 0])

_EXTRA_HINT = "install the optional extra: pip install 'pnmpc[mujoco]'"


def _cv2() -> Any:
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - the extra is installed in the test environment
        raise MissingExtraError(f"AprilTag detection needs OpenCV (opencv-python-headless): {_EXTRA_HINT}") from exc
    if not hasattr(cv2, "aruco"):  # pragma: no cover
        raise MissingExtraError(f"this OpenCV build has no cv2.aruco: {_EXTRA_HINT}")
    return cv2


def _dictionary(cv2: Any) -> Any:
    return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


def _checked(name: str, value: Any, b: Bound) -> float:
    number, reason = check_number(value, b)
    if number is None:
        raise TagDetectionError(f"{name} {reason}, got {short_repr(value)}")
    return number


def tag_texture(tag_id: int = 0, pixels_per_cell: int = 32) -> NDArray[np.uint8]:
    """tag36h11 ``tag_id`` as an RGB image with one white cell of margin.

    Parameters
    ----------
    tag_id : int
        Code of the tag36h11 family, in [0, 586].
    pixels_per_cell : int
        Texture pixels per tag cell, in [1, 256].

    Returns
    -------
    ndarray, shape (10 ppc, 10 ppc, 3), uint8
        Black (0) and white (255); the black square spans the central 8/10 of
        the width.  Row 0 is the top of the tag (the +y edge of the tag frame).

    Raises
    ------
    TagDetectionError
        If an argument is out of range.
    """
    tag_id = int(_checked("tag_id", tag_id, _TAG_ID))
    ppc = int(_checked("pixels_per_cell", pixels_per_cell, _PIXELS_PER_CELL))
    cv2 = _cv2()
    inner = cv2.aruco.generateImageMarker(_dictionary(cv2), tag_id, BLACK_CELLS * ppc, borderBits=1)
    gray = np.full((TEXTURE_CELLS * ppc, TEXTURE_CELLS * ppc), 255, dtype=np.uint8)
    gray[ppc:-ppc, ppc:-ppc] = inner
    return np.repeat(gray[:, :, None], 3, axis=2)


def write_tag_texture(path: str | Path, tag_id: int = 0, pixels_per_cell: int = 32) -> Path:
    """Write :func:`tag_texture` as a PNG file, for an MJCF ``<texture type="2d" file=...>``.

    ``MjSpec`` can also take the pixels directly (``spec.add_texture(...,
    nchannel=3).data = tag_texture().tobytes()``), which needs no file.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TagDetectionError
        If the path does not end in ``.png``, cannot be written, or an argument is out of range.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise TagDetectionError(f"{path}: the tag texture is written as PNG; give a path ending in .png")
    image = tag_texture(tag_id, pixels_per_cell)
    ok, encoded = _cv2().imencode(".png", image[:, :, ::-1])
    if not ok:  # pragma: no cover - encoding a small uint8 image does not fail
        raise TagDetectionError(f"{path}: the tag texture could not be encoded as PNG")
    try:
        path.write_bytes(encoded.tobytes())
    except OSError as exc:
        raise TagDetectionError(f"{path}: cannot write the tag texture: {exc.strerror or exc}") from exc
    return path


def tag_object_points(tag_size_m: float) -> NDArray[np.float64]:
    """Corners of the black square in the tag frame T, shape (4, 3), m, in OpenCV's order.

    Top-left, top-right, bottom-right, bottom-left of the tag image:
    ``[-s/2, s/2, 0], [s/2, s/2, 0], [s/2, -s/2, 0], [-s/2, -s/2, 0]`` (the
    order ``SOLVEPNP_IPPE_SQUARE`` requires and ``cv2.aruco`` reports).
    """
    h = 0.5 * float(tag_size_m)
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True, eq=False)
class TagDetection:
    """One detected tag.

    Attributes
    ----------
    tag_id : int
    corners_px : ndarray, shape (4, 2)
        Corners of the black square, px, in the order of :func:`tag_object_points`.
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

    @property
    def obliquity_deg(self) -> float:
        """Angle between the tag's normal and the line of sight from the tag to the camera, deg."""
        return _obliquity_deg(self.position_S, self.rotation_S)


def _obliquity_deg(position_S: NDArray[np.float64], rotation_S: NDArray[np.float64]) -> float:
    to_camera = -position_S / np.linalg.norm(position_S)
    cosine = float(rotation_S[:, 2] @ to_camera)
    return math.degrees(math.acos(max(min(cosine, 1.0), -1.0)))  # np.clip's result, NaN included


class TagDetector:
    """Detect one tag36h11 tag in an RGB image and estimate its pose in S.

    Detector parameters (chosen for rendered and real onboard images alike):

    * ``cornerRefinementMethod = CORNER_REFINE_SUBPIX``: the corners of the
      contour polygon are whole pixels; ``cornerSubPix`` brings them within a
      few tenths of a pixel (half-window ``min(5 px, 0.3 cell)``, so it never
      reaches the code cells), a good start for :func:`refine_corners`, whose
      edge fit then removes the remaining inward bias; the pose is only as
      good as the corners (0.3 px on a 40 px tag is 1.5 cm at 1.5 m);
    * ``minDistanceToBorder = border_margin_px`` and ``minMarkerPerimeterRate``
      low enough that OpenCV does not hide a tag our own thresholds accept;
    * ``detectInvertedMarker = False``: a white-on-black square is not our tag.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
        The camera's pinhole model (no distortion); images must be
        ``(intrinsics.height, intrinsics.width, 3)``.
    tag_size_m : float
        Edge of the black square, m, in the range of ``camera.tag_size_m``.
    tag_id : int, optional
        Only this tag is reported; any tag36h11 tag (the largest) if None.
    min_tag_size_px, max_obliquity_deg, border_margin_px, max_reprojection_error_px : float
        Rejection thresholds (module docstring).

    Raises
    ------
    TagDetectionError
        If an argument is out of range.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        tag_size_m: float,
        tag_id: int | None = None,
        *,
        min_tag_size_px: float = MIN_TAG_SIZE_PX,
        max_obliquity_deg: float = MAX_OBLIQUITY_DEG,
        border_margin_px: float = BORDER_MARGIN_PX,
        max_reprojection_error_px: float = MAX_REPROJECTION_ERROR_PX,
    ) -> None:
        if not isinstance(intrinsics, CameraIntrinsics):
            raise TagDetectionError(f"intrinsics must be a pnmpc.CameraIntrinsics, got {type(intrinsics).__name__}")
        self._intrinsics = intrinsics
        self._tag_size_m = _checked("tag_size_m", tag_size_m, bound("camera.tag_size_m"))
        self._tag_id = None if tag_id is None else int(_checked("tag_id", tag_id, _TAG_ID))
        self._min_size = _checked("min_tag_size_px", min_tag_size_px, _MIN_TAG_SIZE)
        self._max_obliquity = _checked("max_obliquity_deg", max_obliquity_deg, _OBLIQUITY)
        self._border = _checked("border_margin_px", border_margin_px, _BORDER)
        self._max_reprojection = _checked("max_reprojection_error_px", max_reprojection_error_px, _REPROJECTION)
        k = intrinsics
        self._K = np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])
        self._dist = np.zeros(5)
        self._object = tag_object_points(self._tag_size_m)

        cv2 = self._cv2 = _cv2()
        p = cv2.aruco.DetectorParameters()
        # CORNER_REFINE_SUBPIX is applied here (_subpix, as OpenCV does it, to the chosen quad only):
        # cv2.aruco's own quads are then whole-pixel contour corners, the same in a crop (find(box=...)).
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        # Half-window = min(5 px, 0.3 cell) (OpenCV >= 4.9): the window never reaches the code cells.
        p.cornerRefinementWinSize = 5
        p.relativeCornerRefinmentWinSize = 0.3
        p.minDistanceToBorder = math.floor(self._border)
        # OpenCV's size gate is a perimeter relative to the larger image side; keep it below ours.
        p.minMarkerPerimeterRate = min(0.03, 0.5 * 4.0 * self._min_size / max(k.width, k.height))
        p.detectInvertedMarker = False
        self._aruco = cv2.aruco.ArucoDetector(_dictionary(cv2), p)
        # A second detector for crops (find(box=...)), whose perimeter gates follow the crop's size.
        self._params, self._min_rate, self._max_rate = p, p.minMarkerPerimeterRate, p.maxMarkerPerimeterRate
        self._crop_aruco = cv2.aruco.ArucoDetector(_dictionary(cv2), p)
        #: Least distance (px) of a quad from a crop's side for the crop to be conclusive (:meth:`find`):
        #: half the largest adaptive-threshold window, the sub-pixel corner window, and 2 px.
        self.box_guard_px = p.adaptiveThreshWinSizeMax // 2 + 1 + p.cornerRefinementWinSize + 2

    def read_margin_px(self, box: Any) -> int:
        """Pixels beyond ``box`` (u0, v0, u1, v1) that a detection conclusive in it may read.

        For reading back only a region of a frame: the quad lies at least
        :attr:`box_guard_px` inside the box, ``cornerSubPix`` moves its corners
        by at most its half-window, and the edge fit then reads
        :func:`~pnmpc.perception.tag_edges.read_reach_px` beyond them (the quad's
        extent bounded by the box's).
        """
        u0, v0, u1, v1 = (int(x) for x in box)
        subpix = self._params.cornerRefinementWinSize
        reach = subpix + read_reach_px(max(u1 - u0, v1 - v0) + 2.0 * subpix, _EDGE_PASSES)
        return max(0, math.ceil(reach) + 1 - self.box_guard_px)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The camera's pinhole model."""
        return self._intrinsics

    @property
    def tag_size_m(self) -> float:
        """Edge of the black square, m."""
        return self._tag_size_m

    def gray(self, image_rgb: Any) -> NDArray[np.uint8]:
        """``image_rgb`` (height, width, 3) uint8 as grey levels (height, width), what the detection works on.

        Raises
        ------
        TagDetectionError
            If the image does not have the camera's shape, or is not uint8.
        """
        image = np.asarray(image_rgb)
        k = self._intrinsics
        if image.shape != (k.height, k.width, 3) or image.dtype != np.uint8:
            raise TagDetectionError(
                f"image must be uint8 of shape ({k.height}, {k.width}, 3) (the camera's intrinsics), "
                f"got {image.dtype} of shape {image.shape}"
            )
        return self._cv2.cvtColor(image, self._cv2.COLOR_RGB2GRAY)

    def detect(self, image_rgb: NDArray[np.uint8], box: Any = None) -> TagDetection | None:
        """The tag in ``image_rgb``, or None (a dropout: not found, or refused by a threshold).

        Parameters
        ----------
        image_rgb : ndarray, shape (height, width, 3), uint8
            The onboard image, RGB, row 0 at the top.
        box : (u0, v0, u1, v1) of int, optional
            Where the tag is expected (columns ``u0:u1``, rows ``v0:v1``, px):
            ``cv2.aruco`` first looks there only (:meth:`find`), and in the
            whole image when that is not conclusive.  The result is the
            whole image's.

        Returns
        -------
        TagDetection or None

        Raises
        ------
        TagDetectionError
            If the image does not have the camera's shape, or is not uint8.
        """
        return self.detect_gray(self.gray(image_rgb), box)

    def find(self, gray: NDArray[np.uint8], box: Any = None) -> list[tuple[int, NDArray[np.float64]]] | None:
        """Every tag36h11 quad ``cv2.aruco`` finds, as ``(tag_id, corners (4, 2) px)`` in image pixels.

        With ``box`` (u0, v0, u1, v1), only the crop ``gray[v0:v1, u0:u1]``
        is searched, with the perimeter gates of the whole image, and the
        corners are shifted back by whole pixels.  Its result is the whole
        image's for a quad that lies at least :attr:`box_guard_px` inside every
        side of the box that is not the image's own edge (the adaptive
        threshold's window and the sub-pixel corner window see the same
        pixels); the crop is *not conclusive* (None) when no quad of the
        wanted tag lies that far inside it.
        """
        if box is None:
            return self._quads(gray, self._aruco, (0, 0))
        h, w = gray.shape
        u0, v0, u1, v1 = (int(x) for x in box)
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
        if u1 - u0 < 2 * self.box_guard_px or v1 - v0 < 2 * self.box_guard_px:
            return None
        side = max(u1 - u0, v1 - v0)
        p = self._params
        full = max(w, h)
        # OpenCV truncates rate * max(cols, rows) to whole pixels: give the crop the whole image's gates.
        p.minMarkerPerimeterRate = (int(self._min_rate * full) + 0.5) / side
        p.maxMarkerPerimeterRate = (int(self._max_rate * full) + 0.5) / side
        self._crop_aruco.setDetectorParameters(p)
        quads = self._quads(gray[v0:v1, u0:u1], self._crop_aruco, (u0, v0))
        g = self.box_guard_px
        ulo, vlo = u0 + g if u0 > 0 else -math.inf, v0 + g if v0 > 0 else -math.inf
        uhi, vhi = u1 - 1 - g if u1 < w else math.inf, v1 - 1 - g if v1 < h else math.inf
        wanted = [q for i, q in quads if self._tag_id is None or i == self._tag_id]
        if not wanted or not all(ulo <= u <= uhi and vlo <= v <= vhi for q in wanted for u, v in q.tolist()):
            return None
        return quads

    @staticmethod
    def _quads(gray: NDArray[np.uint8], aruco: Any, offset: tuple[int, int]) -> list[tuple[int, NDArray[np.float64]]]:
        corners, ids, _ = aruco.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return []
        shift = np.array(offset, dtype=float)
        return [(int(i), np.asarray(c, dtype=float).reshape(4, 2) + shift) for i, c in zip(ids.ravel(), corners)]

    def detect_gray(
        self,
        gray: NDArray[np.uint8],
        box: Any = None,
        quads: list[tuple[int, NDArray[np.float64]]] | None = None,
    ) -> TagDetection | None:
        """:meth:`detect` on a grey image (:meth:`gray`).

        ``quads`` (the whole image's :meth:`find`) skips the search: one
        ``cv2.aruco`` pass serves the detectors of several tags.
        """
        if quads is None:
            quads = self.find(gray, box) if box is not None else None
            if quads is None:
                quads = self.find(gray)
        candidates = [(i, q) for i, q in quads if self._tag_id is None or i == self._tag_id]
        if not candidates:
            return None
        tag_id, quad = max(candidates, key=lambda item: _area(item[1]))
        quad = self._subpix(gray, quad)
        if not self._inside(quad) or math.sqrt(_area(quad)) < self._min_size:
            return None
        # The profiles are centred on the current corners: a start 2 px off (OpenCV's corners in an
        # oblique view) leaves the edge near a profile's end, so the fit is repeated from its result.
        for _ in range(_EDGE_PASSES):
            refined = refine_corners(gray, quad)
            if refined is None or not self._inside(refined):
                break
            moved = max(map(abs, (refined - quad).ravel().tolist()))
            quad = refined
            if moved < _EDGE_CONVERGED_PX:
                break
        return self._pose(tag_id, quad)

    def _subpix(self, gray: NDArray[np.uint8], quad: NDArray[np.float64]) -> NDArray[np.float64]:
        """OpenCV's ``CORNER_REFINE_SUBPIX`` of one quad (``ArucoDetector`` 4.9-5.1, bit for bit).

        Half-window ``min(cornerRefinementWinSize, round(relativeCornerRefinmentWinSize * cell))``,
        the cell being the mean side over 8 (float32, as OpenCV computes it).
        """
        p, cv2 = self._params, self._cv2
        q = quad.astype(np.float32)
        d = q - q[_NEXT]
        sides = np.float32(0.0)
        for side in np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]):  # float32, added in OpenCV's order
            sides += side
        cell = sides / np.float32(4 * BLACK_CELLS)
        win = min(max(1, int(np.rint(np.float32(p.relativeCornerRefinmentWinSize) * cell))), p.cornerRefinementWinSize)
        criteria = (
            cv2.TERM_CRITERIA_MAX_ITER | cv2.TERM_CRITERIA_EPS,
            p.cornerRefinementMaxIterations,
            p.cornerRefinementMinAccuracy,
        )
        return np.asarray(cv2.cornerSubPix(gray, q, (win, win), (-1, -1), criteria), dtype=float).reshape(4, 2)

    def _inside(self, quad: NDArray[np.float64]) -> bool:
        k, m = self._intrinsics, self._border
        # Pixel centres run from 0 to width - 1; the image edge is half a pixel beyond.
        lo, u_hi, v_hi = m - 0.5, k.width - 0.5 - m, k.height - 0.5 - m
        return all(lo <= u <= u_hi and lo <= v <= v_hi for u, v in quad.tolist())

    def _pose(self, tag_id: int, quad: NDArray[np.float64]) -> TagDetection | None:
        cv2 = self._cv2
        ok, rvec, tvec = cv2.solvePnP(self._object, quad, self._K, self._dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            return None
        rotation, _ = cv2.Rodrigues(rvec)
        position = np.asarray(tvec, dtype=float).reshape(3)
        x, y, z = position.tolist()
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and z > 0.0):
            return None
        projected, _ = cv2.projectPoints(self._object, rvec, tvec, self._K, self._dist)
        # RMS over the corners of the distance to the reprojection (summed in NumPy's order).
        (e0, e1), (e2, e3), (e4, e5), (e6, e7) = (projected.reshape(4, 2) - quad).tolist()
        rms = math.sqrt((e0 * e0 + e1 * e1 + (e2 * e2 + e3 * e3) + (e4 * e4 + e5 * e5) + (e6 * e6 + e7 * e7)) / 4)
        if rms > self._max_reprojection or _obliquity_deg(position, rotation) > self._max_obliquity:
            return None
        return TagDetection(
            tag_id=tag_id,
            corners_px=quad,
            position_S=position,
            rotation_S=np.asarray(rotation, dtype=float),
            reprojection_error_px=rms,
        )


def _area(quad: NDArray[np.float64]) -> float:
    """Area of a quadrilateral (shoelace), px^2."""
    x, y = quad[:, 0], quad[:, 1]
    return 0.5 * abs(float(x @ y[_NEXT] - y @ x[_NEXT]))


from .tag_edges import read_reach_px, refine_corners  # noqa: E402 - tag_edges uses this module's constants
