"""Sub-pixel corners of a tag's black square from its four fitted edges (:func:`refine_corners`).

Used by :class:`pnmpc.perception.apriltag.TagDetector` after OpenCV's
sub-pixel corner refinement, whose corners lie 0.2-0.6 px inside a rendered
tag's square.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["read_reach_px", "refine_corners"]

# Profiles per edge, their half-length in cells, samples per px, least grey-level step (of 255)
# across the edge, and largest accepted move of a corner.
_EDGE_SAMPLES = 16
_EDGE_REACH_CELLS = 0.7
_EDGE_OVERSAMPLE = 8
_EDGE_MIN_CONTRAST = 10.0
_EDGE_MAX_SHIFT_PX = 3.0

# Where the profiles cross an edge, as fractions f of its length from its first corner.
_FRACTIONS = np.linspace(0.15, 0.85, _EDGE_SAMPLES)
# Per profile (row): 1, f and f^2; the line fit's sums over an edge's profiles are products with it.
_POWERS = np.stack([np.ones(_EDGE_SAMPLES), _FRACTIONS, _FRACTIONS**2], axis=1)


class _Layout(NamedTuple):
    """The constants of :func:`refine_corners` for given samples per profile on each edge.

    The profiles lie in one ``(4, 16, width)`` array (edge, profile, sample),
    ``width`` being the longest edge's samples; a shorter edge's profiles repeat
    their last sample up to it.  Shared between calls, hence read-only.
    """

    width: int
    basis: NDArray[np.float64]  # (4, 3, 16 width): per sample, 1, its profile's f and its index (the last's beyond)
    dark: NDArray[np.bool_]  # (4, 1, width): each edge's first quarter of samples
    light: NDArray[np.bool_]  # (4, 1, width): its last quarter
    quarter: NDArray[np.float32]  # (4, 1, 1): samples per quarter
    pairs: NDArray[np.bool_]  # (4, 1, width - 1): its pairs of adjacent samples


@functools.lru_cache(maxsize=8)  # a tag spans a few sample counts at a time; a large one costs ~1 MB
def _layout(samples: tuple[int, ...]) -> _Layout:
    """The :class:`_Layout` of profiles with ``samples[e]`` samples on edge e."""
    width = max(samples)
    n = np.array(samples)[:, None, None]
    column = np.arange(width)
    quarter = np.maximum(1, n // 4)
    basis = np.empty((4, 3, _EDGE_SAMPLES, width))
    basis[:, 0] = 1.0
    basis[:, 1] = _FRACTIONS[:, None]
    basis[:, 2] = np.minimum(column, n - 1)
    layout = _Layout(
        width=width,
        basis=basis.reshape(4, 3, -1),
        dark=column < quarter,
        light=(n - quarter <= column) & (column < n),
        quarter=quarter.astype(np.float32),
        pairs=column[:-1] < n - 1,
    )
    for array in layout[1:]:
        array.setflags(write=False)
    return layout


@functools.cache
def _imports() -> tuple[int, Any]:
    """``apriltag.BLACK_CELLS`` and OpenCV, looked up once (``apriltag`` imports this module)."""
    from .apriltag import BLACK_CELLS, _cv2

    return BLACK_CELLS, _cv2()


def _pad_px(extent_px: float, black_cells: int) -> float:
    """How far beyond a quad's bounding box (its larger side ``extent_px``) one pass reads, px."""
    # The profiles reach at most 0.7 of a cell beyond an edge; 4 px more for the interpolation.
    return _EDGE_REACH_CELLS * extent_px / black_cells + 4.0


def read_reach_px(extent_px: float, passes: int) -> float:
    """How far beyond a starting quad's bounding box ``passes`` passes of :func:`refine_corners` read, px.

    Each pass reads :func:`_pad_px` around its start and moves the corners by at
    most :data:`_EDGE_MAX_SHIFT_PX`, so pass ``k`` starts up to ``k`` shifts away
    from the first one's start, with an extent up to twice that larger.
    """
    moved = _EDGE_MAX_SHIFT_PX * max(passes - 1, 0)
    return moved + _pad_px(extent_px + 2.0 * moved, _imports()[0])


def refine_corners(gray: NDArray[np.uint8], quad: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Corners of the black square as the intersections of its four fitted edges, px.

    ``cornerSubPix`` (and OpenCV's other corner refinements) leave the corners
    of a rendered tag 0.2-0.6 px inside the square (measured on MuJoCo frames,
    ``tests/test_apriltag.py``), which at 1.5 m is a 1.5-2 cm depth error.
    Here each edge is located where it is defined: on
    :data:`_EDGE_SAMPLES` profiles across it (over 15-85 % of its length, away
    from the corners), each ``±0.7`` cell long so that it stays within the
    black border inside and the white margin outside, the edge is placed so
    that the light length beyond it equals the integral of the profile's
    normalised grey level (dark end 0, light end 1; trapezoids on a 1/8 px grid
    of bilinear samples), which pixel-area averaging preserves.  A total-least-squares
    line through those points, and adjacent lines intersected, give corners
    unbiased by blur and anti-aliasing (about 0.1 px on a rendered frame).

    The four edges are processed together (this runs 2-3 times per tag and
    frame, and NumPy's cost per call, not its arithmetic, is what counts):
    each edge's geometry is computed on Python floats; the sample points of
    all four, linear in the profile's fraction f of the edge and the sample's
    index k on the profile, are one matrix product of the edges' coefficients
    with a cached basis (1, f, k) (:class:`_Layout`), sampled by one
    ``cv2.remap``; the sums over a profile are masked reductions (each adds in
    ``np.sum``'s order over that profile alone).  An edge point lies on its
    profile, so the line is fitted in the edge's own frame (along it, across
    it): through the clean points' mean, along the principal axis of their
    2x2 scatter matrix, whose angle has a closed form; adjacent lines are
    intersected by Cramer's rule.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    quad : ndarray, shape (4, 2)
        Initial corners in OpenCV's order (within a pixel or so).

    Returns
    -------
    ndarray, shape (4, 2), or None
        None when an edge has too few clean profiles (low contrast, occlusion),
        is shorter than 1 px, when adjacent fitted edges are (nearly) parallel,
        or when a corner would move more than :data:`_EDGE_MAX_SHIFT_PX`; the
        caller then keeps the initial corners.  Also None for non-finite corners.
    """
    black_cells, cv2 = _imports()
    start = np.asarray(quad, dtype=float).tolist()
    if not all(math.isfinite(c) for corner in start for c in corner):
        return None
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = start
    xlo, xhi, ylo, yhi = min(x0, x1, x2, x3), max(x0, x1, x2, x3), min(y0, y1, y2, y3), max(y0, y1, y2, y3)
    pad = _pad_px(max(xhi - xlo, yhi - ylo), black_cells)  # only the tag's surroundings are sampled
    u0, v0 = max(math.floor(xlo - pad), 0), max(math.floor(ylo - pad), 0)
    u1, v1 = min(math.ceil(xhi + pad) + 1, gray.shape[1]), min(math.ceil(yhi + pad) + 1, gray.shape[0])
    image = gray[v0:v1, u0:u1].astype(np.float32)
    q = [(x0 - u0, y0 - v0), (x1 - u0, y1 - v0), (x2 - u0, y2 - v0), (x3 - u0, y3 - v0)]
    cx = (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4
    cy = (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4
    sides = [(q[(i + 1) % 4][0] - q[i][0], q[(i + 1) % 4][1] - q[i][1]) for i in range(4)]
    lengths = [math.hypot(sx, sy) for sx, sy in sides]

    edges = []  # per edge: first corner, side, outward normal, length, reach, half the step
    coefficients = []  # per edge, x then y: a sample point's origin, side and step along the normal
    samples = []
    for i in range(4):
        (ax, ay), (sx, sy), length = q[i], sides[i], lengths[i]
        if length < 1.0:
            return None
        ox, oy = sy / length, -sx / length
        if ox * (ax - cx) + oy * (ay - cy) < 0.0:
            ox, oy = -ox, -oy
        # A cell measured across this edge: along the two adjacent sides (foreshortened in an oblique view).
        across = min(lengths[i - 1], lengths[(i + 1) % 4])
        reach = max(1.5, _EDGE_REACH_CELLS * across / black_cells)
        n = math.ceil(2.0 * reach * _EDGE_OVERSAMPLE) + 1
        step = 2.0 * reach / (n - 1)
        # Sample k of the profile at fraction f: first corner + f side + (k step - reach) normal.
        coefficients += [ax - reach * ox, sx, step * ox, ay - reach * oy, sy, step * oy]
        edges.append((ax, ay, sx, sy, ox, oy, length, reach, 0.5 * step))
        samples.append(n)
    layout = _layout(tuple(samples))
    # The x and the y of the sample points, each with a row per profile (cv2.remap takes fewer than
    # 2^15 columns).
    points = np.empty((2, 4, _EDGE_SAMPLES * layout.width))
    np.matmul(np.array(coefficients).reshape(4, 2, 3), layout.basis, out=points.transpose(1, 0, 2))
    maps = points.astype(np.float32).reshape(2, 4 * _EDGE_SAMPLES, layout.width)
    profiles = cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    profiles = profiles.reshape(4, _EDGE_SAMPLES, layout.width)

    # Dark and light ends: means of the first and last quarter of each profile.
    dark = np.add.reduce(profiles, axis=2, where=layout.dark, keepdims=True) / layout.quarter
    light = np.add.reduce(profiles, axis=2, where=layout.light, keepdims=True) / layout.quarter
    # A clean profile has enough contrast and one crossing of the half level (not noise, not occluded).
    below = profiles < (dark + light) * 0.5
    crossings = np.add.reduce(below[:, :, :-1] > below[:, :, 1:], axis=2, dtype=np.uint16)  # cannot wrap
    span = light - dark
    clean = (span[:, :, 0] >= _EDGE_MIN_CONTRAST) & (crossings == 1)  # (4, 16)
    # The edge sits where the light length beyond it equals the light fraction of the profile:
    # pixels average the light over their area, so this holds whatever the sub-pixel phase
    # (a half-level crossing of interpolated pixels is off by up to 0.09 px).  (The floor on the
    # span only spares a flat profile, not clean, a division by zero.)
    level = profiles - dark
    level /= np.maximum(span, _EDGE_MIN_CONTRAST)
    np.clip(level, 0.0, 1.0, out=level)
    # That length is half the step times s, the sum of level[k] + level[k + 1] (trapezoids).
    sums = np.add.reduce(level[:, :, 1:] + level[:, :, :-1], axis=2, where=layout.pairs)
    s = np.multiply(sums, clean, dtype=float)  # (4, 16), 0 where not clean

    # Total-least-squares line through an edge's clean points, in the edge's frame: the point of
    # the profile at fraction f is f length along the edge and d = reach - half step * s across it.
    # The line passes through their mean, along the principal axis of their scatter matrix
    # [[tt, td], [td, dd]], at the angle atan2(2 td, tt - dd) / 2 from the edge.
    # Per edge, the sums over its clean profiles of 1, f, f^2, then s, s f (s f^2), then s^2 (s^2 f, s^2 f^2):
    moments = np.matmul([clean, s, s * s], _POWERS).tolist()
    lines = []
    for edge, (n, f1, f2), (s1, sf, _), (s2, _, _) in zip(edges, *moments):
        if n < _EDGE_SAMPLES // 2:  # too few clean profiles
            return None
        ax, ay, sx, sy, ox, oy, length, reach, half_step = edge
        mf, ms = f1 / n, s1 / n
        tt = (f2 - f1 * mf) * length * length
        td = -(sf - f1 * ms) * length * half_step
        dd = (s2 - s1 * ms) * half_step * half_step
        angle = 0.5 * math.atan2(2.0 * td, tt - dd)
        # The line's normal, -sin(angle) along the edge plus cos(angle) across it, and its mean point.
        cos, sin = math.cos(angle), math.sin(angle)
        nx, ny = cos * ox - sin * sx / length, cos * oy - sin * sy / length
        md = reach - half_step * ms
        lines.append((nx, ny, nx * (ax + mf * sx + md * ox) + ny * (ay + mf * sy + md * oy)))
    corners = []
    for i in range(4):
        (n1x, n1y, c1), (n2x, n2y, c2) = lines[i - 1], lines[i]
        det = n1x * n2y - n1y * n2x
        if abs(det) < 1e-6:
            return None
        x, y = (c1 * n2y - n1y * c2) / det, (n1x * c2 - c1 * n2x) / det
        if max(abs(x - q[i][0]), abs(y - q[i][1])) > _EDGE_MAX_SHIFT_PX:
            return None
        corners.append((x + u0, y + v0))
    return np.array(corners)
