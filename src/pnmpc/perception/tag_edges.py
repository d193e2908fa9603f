"""Sub-pixel corners of a tag's black square from its four fitted edges (:func:`refine_corners`).

Used by :class:`pnmpc.perception.apriltag.TagDetector` after OpenCV's
sub-pixel corner refinement, whose corners lie 0.2-0.6 px inside a rendered
tag's square.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["refine_corners"]

# Profiles per edge, their half-length in cells, samples per px, least grey-level step (of 255)
# across the edge, and largest accepted move of a corner.
_EDGE_SAMPLES = 16
_EDGE_REACH_CELLS = 0.7
_EDGE_OVERSAMPLE = 8
_EDGE_MIN_CONTRAST = 10.0
_EDGE_MAX_SHIFT_PX = 3.0

# Where the profiles cross an edge, as fractions of its length from its first corner, shape (16, 1).
_FRACTIONS = np.linspace(0.15, 0.85, _EDGE_SAMPLES)[:, None]


class _Layout(NamedTuple):
    """Where :func:`refine_corners` keeps the four edges' profiles: one (16, 4, width) array.

    Per edge (axis 1), along axis 2: a spare column (set to zero: each per-edge sum starts on it),
    the edge's samples, then copies of its last sample up to ``width`` (that of the longest profile).
    The arrays index that layout flattened to (16, 4 width), or its pairs of adjacent columns
    flattened to (16, 4 (width - 1)); they are shared between calls, hence read-only.
    """

    width: int
    index: NDArray[np.float64]  # (width,): the sample's index in its profile, -1 for the spare column
    last: tuple[NDArray[np.intp], NDArray[np.intp]]  # (edge, column) of each edge's last sample
    ends: NDArray[np.intp]  # columns, per edge: spare, dark quarter, spare, light quarter
    ends_at: NDArray[np.intp]  # where each quarter's sum starts in `ends` (on a spare column)
    quarters: NDArray[np.float32]  # samples per quarter: edge 0 dark, edge 0 light, edge 1 dark, ...
    # Pairs: per edge, the one that starts on its spare column, and the one after its last pair of
    # samples (which begins a segment of its own).
    pairs_at: NDArray[np.intp]


@functools.lru_cache(maxsize=64)
def _layout(samples: tuple[int, ...]) -> _Layout:
    """The :class:`_Layout` of profiles with ``samples[e]`` samples on edge e."""
    width = max(samples) + 1
    ends: list[int] = []
    ends_at: list[int] = []
    quarters: list[int] = []
    for e, n in enumerate(samples):
        first, quarter = e * width, max(1, n // 4)
        ends_at += [len(ends), len(ends) + quarter + 1]
        ends += [first, *range(first + 1, first + 1 + quarter), first, *range(first + 1 + n - quarter, first + 1 + n)]
        quarters += [quarter, quarter]
    pairs = len(samples) * (width - 1)
    pairs_at = [c for e, n in enumerate(samples) for c in (e * (width - 1), e * (width - 1) + n) if c < pairs]
    layout = _Layout(
        width=width,
        index=np.arange(-1.0, width - 1),
        last=(np.arange(len(samples)), np.array(samples)),
        ends=np.array(ends),
        ends_at=np.array(ends_at),
        quarters=np.array(quarters, dtype=np.float32),
        pairs_at=np.array(pairs_at),
    )
    for array in (layout.index, *layout.last, layout.ends, layout.ends_at, layout.quarters, layout.pairs_at):
        array.setflags(write=False)
    return layout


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
    each edge's geometry is computed on Python floats; the profiles of all
    four lie in one ``(16, 4, width)`` array (:class:`_Layout`), sampled by
    one ``cv2.remap``; the per-edge sums are ``np.add.reduceat`` segments that
    start on a zero, so that each adds in the order ``np.sum`` over that edge
    alone would (the edge points are those of a loop over the edges, bit for
    bit).  The line through an edge's points passes through their mean along
    the principal axis of their 2x2 scatter matrix, whose angle has a closed
    form, and adjacent lines are intersected by Cramer's rule.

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
        caller then keeps the initial corners.
    """
    from .apriltag import BLACK_CELLS, _cv2

    cv2 = _cv2()
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = np.asarray(quad, dtype=float).tolist()
    xlo, xhi, ylo, yhi = min(x0, x1, x2, x3), max(x0, x1, x2, x3), min(y0, y1, y2, y3), max(y0, y1, y2, y3)
    # Only the tag's surroundings are sampled (the profiles reach at most 0.7 of a side beyond it).
    pad = 0.7 * max(xhi - xlo, yhi - ylo) / BLACK_CELLS + 4.0
    u0, v0 = max(math.floor(xlo - pad), 0), max(math.floor(ylo - pad), 0)
    u1, v1 = min(math.ceil(xhi + pad) + 1, gray.shape[1]), min(math.ceil(yhi + pad) + 1, gray.shape[0])
    image = gray[v0:v1, u0:u1].astype(np.float32)
    q = [(x0 - u0, y0 - v0), (x1 - u0, y1 - v0), (x2 - u0, y2 - v0), (x3 - u0, y3 - v0)]
    cx = (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4
    cy = (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4
    sides = [(q[(i + 1) % 4][0] - q[i][0], q[(i + 1) % 4][1] - q[i][1]) for i in range(4)]
    # The lengths as np.linalg.norm gives them (a BLAS dot, whose rounding x * x + y * y does not always have).
    side_array = np.array(sides)
    lengths = [math.sqrt(s2) for s2 in np.vecdot(side_array, side_array).tolist()]

    edges = []  # per edge: first corner, side, outward normal, offset step and start, reach, half the step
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
        reach = max(1.5, _EDGE_REACH_CELLS * across / BLACK_CELLS)
        n = math.ceil(2.0 * reach * _EDGE_OVERSAMPLE) + 1
        # The offsets along the normal are np.linspace(-reach, reach, n)'s: k * step - reach, the last reach.
        step = (reach - -reach) / (n - 1)
        edges.append((ax, ay, sx, sy, ox, oy, step, -reach, reach, 0.5 * ((step + -reach) - -reach)))
        samples.append(n)
    layout = _layout(tuple(samples))
    g = np.array(edges).T  # (10, 4)
    # The padding columns repeat the last sample (so its profile never crosses the half level there).
    offsets = np.minimum(layout.index * g[6, :, None] + g[7, :, None], g[8, :, None])  # (4, width)
    offsets[layout.last] = g[8]
    # Sample points: where the profile crosses the edge, plus the offset along the normal (float64, then
    # float32 for cv2.remap, as np.linspace's offsets would give them).
    base = g[0:2, None, :] + _FRACTIONS * g[2:4, None, :]  # (2, 16, 4)
    maps = np.empty((2, _EDGE_SAMPLES, 4, layout.width), dtype=np.float32)
    np.add(base[..., None], (offsets * g[4:6, :, None])[:, None], out=maps, casting="unsafe")
    columns = 4 * layout.width
    profiles = cv2.remap(
        image,
        maps[0].reshape(_EDGE_SAMPLES, columns),
        maps[1].reshape(_EDGE_SAMPLES, columns),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    by_edge = profiles.reshape(_EDGE_SAMPLES, 4, layout.width)
    by_edge[:, :, 0] = 0.0

    # Dark and light ends: means of the first and last quarter of each profile.
    means = np.add.reduceat(profiles.take(layout.ends, axis=1), layout.ends_at, axis=1) / layout.quarters
    dark, light = means[:, 0::2, None], means[:, 1::2, None]  # (16, 4, 1)
    half = dark + light
    half *= 0.5
    # A clean profile has enough contrast and one crossing of the half level (not noise, not occluded).
    below = by_edge < half
    crossings = np.add.reduce(np.greater(below[:, :, 1:-1], below[:, :, 2:]).view(np.uint8), axis=2)
    span = light - dark
    clean = (span[..., 0] >= _EDGE_MIN_CONTRAST) & (crossings == 1)
    n_clean = np.add.reduce(clean, axis=0)
    if min(n_clean.tolist()) < _EDGE_SAMPLES // 2:
        return None
    # The edge sits where the light length beyond it equals the light fraction of the profile:
    # pixels average the light over their area, so this holds whatever the sub-pixel phase
    # (a half-level crossing of interpolated pixels is off by up to 0.09 px).  (The floor on the
    # span only spares a flat profile, already refused, a division by zero.)
    level = by_edge - dark
    level /= np.maximum(span, _EDGE_MIN_CONTRAST)
    np.clip(level, 0.0, 1.0, out=level)
    # Trapezoids: the sum of (level[k] + level[k + 1]) times half the step (0.5 scales exactly).
    pairs = level[:, :, 1:] + level[:, :, :-1]
    pairs[:, :, 0] = 0.0
    sums = np.add.reduceat(pairs.reshape(_EDGE_SAMPLES, -1), layout.pairs_at, axis=1)[:, 0::2]
    pts = base + (g[8] - sums * g[9]) * g[4:6, None, :]  # (2, 16, 4)

    # Total-least-squares line through each edge's clean points: through their mean, along the
    # principal axis of their scatter matrix [[sxx, sxy], [sxy, syy]] (the first right singular
    # vector of the centred points), at the angle atan2(2 sxy, sxx - syy) / 2.
    mean = np.add.reduce(pts * clean, axis=1) / n_clean
    centred = pts - mean[:, None, :]
    centred *= clean
    (sxx, sxy), (_, syy) = np.add.reduce(centred[:, None] * centred[None, :], axis=2).tolist()
    mx, my = mean.tolist()
    lines = []
    for e in range(4):
        angle = 0.5 * math.atan2(2.0 * sxy[e], sxx[e] - syy[e])
        nx, ny = -math.sin(angle), math.cos(angle)
        lines.append((nx, ny, nx * mx[e] + ny * my[e]))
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
