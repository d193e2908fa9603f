"""Sub-pixel corners of a tag's black square from its four fitted edges (:func:`refine_corners`).

Used by :class:`pnmpc.perception.apriltag.TagDetector` after OpenCV's
sub-pixel corner refinement, whose corners lie 0.2-0.6 px inside a rendered
tag's square.
"""

from __future__ import annotations

import math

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

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    quad : ndarray, shape (4, 2)
        Initial corners in OpenCV's order (within a pixel or so).

    Returns
    -------
    ndarray, shape (4, 2), or None
        None when an edge has too few clean profiles (low contrast, occlusion);
        the caller then keeps the initial corners.
    """
    from .apriltag import BLACK_CELLS, _cv2

    cv2 = _cv2()
    # Only the tag's surroundings are sampled (the profiles reach at most 0.7 of a side beyond it).
    pad = 0.7 * float(np.max(np.ptp(quad, axis=0))) / BLACK_CELLS + 4.0
    lo = np.maximum(np.floor(quad.min(axis=0) - pad), 0).astype(int)
    hi = np.minimum(np.ceil(quad.max(axis=0) + pad) + 1, [gray.shape[1], gray.shape[0]]).astype(int)
    image = gray[lo[1] : hi[1], lo[0] : hi[0]].astype(np.float32)
    quad = quad - lo
    centre = quad.mean(axis=0)
    lines = []
    fractions = np.linspace(0.15, 0.85, _EDGE_SAMPLES)
    for i in range(4):
        a, b = quad[i], quad[(i + 1) % 4]
        side = b - a
        length = float(np.linalg.norm(side))
        if length < 1.0:
            return None
        tangent = side / length
        outward = np.array([tangent[1], -tangent[0]])
        if outward @ (a - centre) < 0.0:
            outward = -outward
        # A cell measured across this edge: along the two adjacent sides (foreshortened in an oblique view).
        across = min(float(np.linalg.norm(quad[i - 1] - a)), float(np.linalg.norm(quad[(i + 2) % 4] - b)))
        reach = max(1.5, _EDGE_REACH_CELLS * across / BLACK_CELLS)
        offsets = np.linspace(-reach, reach, math.ceil(2.0 * reach * _EDGE_OVERSAMPLE) + 1)
        points = a + fractions[:, None, None] * side + offsets[None, :, None] * outward
        profiles = cv2.remap(
            image,
            points[..., 0].astype(np.float32),
            points[..., 1].astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        quarter = max(1, len(offsets) // 4)
        dark = profiles[:, :quarter].mean(axis=1, keepdims=True)
        light = profiles[:, -quarter:].mean(axis=1, keepdims=True)
        half = 0.5 * (dark + light)
        # A clean profile has enough contrast and one crossing of the half level (not noise, not occluded).
        crossings = np.count_nonzero((profiles[:, :-1] < half) & (profiles[:, 1:] >= half), axis=1)
        clean = ((light - dark)[:, 0] >= _EDGE_MIN_CONTRAST) & (crossings == 1)
        if np.count_nonzero(clean) < _EDGE_SAMPLES // 2:
            return None
        # The edge sits where the light length beyond it equals the light fraction of the profile:
        # pixels average the light over their area, so this holds whatever the sub-pixel phase
        # (a half-level crossing of interpolated pixels is off by up to 0.09 px).
        level = np.clip((profiles[clean] - dark[clean]) / (light[clean] - dark[clean]), 0.0, 1.0)
        light_length = np.sum(0.5 * (level[:, 1:] + level[:, :-1]), axis=1) * (offsets[1] - offsets[0])
        pts = a + fractions[clean, None] * side + (offsets[-1] - light_length)[:, None] * outward
        mean = pts.mean(axis=0)
        direction = np.linalg.svd(pts - mean)[2][0]
        normal = np.array([-direction[1], direction[0]])
        lines.append((normal, float(normal @ mean)))
    corners = np.empty((4, 2))
    for i in range(4):
        (n1, c1), (n2, c2) = lines[i - 1], lines[i]
        system = np.array([n1, n2])
        if abs(np.linalg.det(system)) < 1e-6:
            return None
        corners[i] = np.linalg.solve(system, np.array([c1, c2]))
    if np.max(np.abs(corners - quad)) > _EDGE_MAX_SHIFT_PX:
        return None
    return corners + lo
