"""The rendered camera's pieces: MuJoCo's camera against the pinhole model, and the AprilTag detector.

Scenes are built here (ground, a tag36h11 box of known size and pose, the
quad_x camera at a known pose, lights) and rendered with ``mujoco.Renderer``;
tests that render skip with :func:`rendering_skip_reason` where no offscreen
OpenGL exists.  Lighting keeps the tag's white below saturation (a clipped
white eats into the black square: 0.3 px, 2 cm of depth at 1.5 m).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

import pnmpc
from pnmpc.errors import CameraConfigError, TagDetectionError
from pnmpc.perception import VirtualCamera
from pnmpc.perception import render_backend as rb
from pnmpc.perception.apriltag import (
    BLACK_FRACTION,
    MAX_OBLIQUITY_DEG,
    TagDetector,
    refine_corners,
    tag_object_points,
    tag_texture,
    write_tag_texture,
)
from pnmpc.perception.tag_edges import _FRACTIONS
from pnmpc.platform import CameraIntrinsics

cv2 = pytest.importorskip("cv2")

SKIP = rb.rendering_skip_reason()
needs_rendering = pytest.mark.skipif(SKIP is not None, reason=f"offscreen rendering unavailable: {SKIP}")

SENSOR = pnmpc.Platform.preset("quad_x").sensor
K = SENSOR.intrinsics
TAG_SIZE = 0.2  # m, the built-in scenarios' camera.tag_size_m
TAG_TOP = 0.001  # m, height of the tag face (a 1 mm box on the ground)
HOVER = 1.5  # m, body height over the tag (the camera is 5 cm lower)


def _rot(axis: str, angle_deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _quat(R: np.ndarray) -> str:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return " ".join(repr(float(x)) for x in q)


def _vec(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def render(p_WS, R_WS, *, tag_pos=(0.0, 0.0, 0.0), tag_yaw_deg=0.0, spheres=(), intrinsics=K, tag=True):
    """One RGB frame of the camera at (p_WS, R_WS) (sensor frame S, OpenCV axes)."""
    mujoco = rb.import_mujoco()
    k = intrinsics
    cam_attrs = " ".join(f'{key}="{value}"' for key, value in rb.camera_intrinsic_attributes(k).items())
    half = rb.tag_geom_half_size(TAG_SIZE)
    tag_xml = (
        f'<body pos="{_vec(tag_pos)}" quat="{_quat(_rot("z", tag_yaw_deg))}">'
        f'<geom type="box" size="{half} {half} {TAG_TOP / 2}" pos="0 0 {TAG_TOP / 2}" material="tag"/></body>'
        if tag
        else ""
    )
    sphere_xml = "".join(
        f'<geom type="sphere" size="0.01" pos="{_vec(c)}" material="glow" contype="0" conaffinity="0"/>'
        for c in spheres
    )
    # Spheres are measured on black: no ground, no lights, only their own emission.
    lit = len(spheres) == 0
    xml = f"""<mujoco>
      <visual><global offwidth="{k.width}" offheight="{k.height}"/>
        <headlight ambient="{".15 .15 .15" if lit else "0 0 0"}" diffuse="{".15 .15 .15" if lit else "0 0 0"}"
                   specular="0 0 0"/></visual>
      <asset>
        <texture name="grid" type="2d" builtin="checker" rgb1=".45 .45 .45" rgb2=".55 .55 .55" width="64" height="64"/>
        <material name="ground" texture="grid" texrepeat="8 8" specular="0"/>
        <material name="glow" emission="1" rgba="1 1 1 1"/>
      </asset>
      <worldbody>
        {'<light pos="0 0 5" dir="0 0 -1" directional="true" diffuse=".4 .4 .4" specular="0 0 0"/>' if lit else ""}
        {'<geom type="plane" size="20 20 0.1" material="ground"/>' if lit else ""}
        {tag_xml}{sphere_xml}
        <camera name="onboard" pos="{_vec(p_WS)}" quat="{_quat(np.asarray(R_WS) @ rb.R_SC)}" {cam_attrs}/>
      </worldbody>
    </mujoco>"""
    spec = mujoco.MjSpec.from_string(xml)
    rb.add_tag_material(spec, "tag", tag_id=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, k.height, k.width) as renderer:
        renderer.update_scene(data, camera="onboard")
        return renderer.render().copy()


def vehicle_camera(p_WB, R_WB):
    """Sensor pose in W of quad_x's camera: p_WS = p_WB + R_WB r_S, R_WS = R_WB R_BS."""
    p_WB, R_WB = np.asarray(p_WB, float), np.asarray(R_WB, float)
    return p_WB + R_WB @ SENSOR.position, R_WB @ SENSOR.rotation


def tag_corners_W(tag_pos=(0.0, 0.0, 0.0), tag_yaw_deg=0.0) -> np.ndarray:
    """Corners of the black square in W, OpenCV order; on a box's +z face T's x, y are the geom's x, y."""
    return np.asarray(tag_pos) + (_rot("z", tag_yaw_deg) @ tag_object_points(TAG_SIZE).T).T + [0, 0, TAG_TOP]


# --------------------------------------------------------------------------- camera model and frames


def test_frame_mapping_and_fovy():
    """R_SC is a half turn about x; the down camera of quad_x is the MuJoCo camera of the body's -z."""
    assert np.allclose(rb.R_SC @ rb.R_SC, np.eye(3)) and np.isclose(np.linalg.det(rb.R_SC), 1.0)
    assert np.allclose(rb.mujoco_camera_rotation(SENSOR.rotation), np.eye(3), atol=1e-12)
    # fovy = 2 atan(H / 2 fy): 480 px, 286 px -> 80.004 deg.
    assert rb.fovy_deg(K) == pytest.approx(math.degrees(2 * math.atan(240 / 286)), abs=1e-12)
    attrs = rb.camera_intrinsic_attributes(K)
    assert attrs["focalpixel"] == "286.0 286.0" and attrs["principalpixel"] == "-0.5 -0.5"
    with pytest.raises(CameraConfigError, match="fx"):
        rb.fovy_deg(CameraIntrinsics(640, 480, 300.0, 286.0, 319.5, 239.5))
    with pytest.raises(CameraConfigError, match="principal point"):
        rb.fovy_deg(CameraIntrinsics(640, 480, 286.0, 286.0, 330.0, 239.5))
    with pytest.raises(CameraConfigError):
        rb.camera_intrinsic_attributes((640, 480, 286, 286, 320, 240))


def _child(code: str, **env: str) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    return subprocess.run(
        [sys.executable, "-c", code],
        env={**environment, **env},
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_no_gl_library_gives_one_line_error_naming_both():
    """Neither libEGL nor libOSMesa found (simulated): one line naming both; the tests' skip reason is it."""
    result = _child(
        "from pnmpc.perception import render_backend as rb\n"
        "rb._library_present = lambda backend: False\n"
        "print(rb.rendering_skip_reason())\n"
        "try:\n    rb.select_gl_backend()\n"
        "except rb.RenderingUnavailableError as e:\n    print(type(e).__name__, e)\n"
    )
    lines = result.stdout.strip().splitlines()
    assert result.returncode == 0 and len(lines) == 2, result.stderr
    assert "libEGL" in lines[0] and "libOSMesa" in lines[0]
    assert lines[1] == f"RenderingUnavailableError {lines[0]}"


def test_user_mujoco_gl_is_respected():
    """MUJOCO_GL=osmesa is kept: it renders, or the error names libOSMesa (not installed on the dev machine)."""
    result = _child(
        "import os\nfrom pnmpc.perception import render_backend as rb\n"
        "reason = rb.rendering_skip_reason()\n"
        "print(os.environ['MUJOCO_GL'], reason)\n",
        MUJOCO_GL="osmesa",
    )
    assert result.returncode == 0, result.stderr
    backend, reason = result.stdout.strip().split(" ", 1)
    assert backend == "osmesa"
    assert reason == "None" or ("MUJOCO_GL=osmesa" in reason and "libOSMesa" in reason)


@needs_rendering
def test_select_gl_backend_is_stable():
    backend = rb.select_gl_backend()
    assert backend == os.environ["MUJOCO_GL"] and rb.select_gl_backend() == backend


@needs_rendering
@pytest.mark.parametrize(
    "intrinsics",
    [K, CameraIntrinsics(640, 480, 300.0, 286.0, 340.0, 234.5)],
    ids=["quad_x", "fx!=fy,off-centre"],
)
def test_projection_matches_rendered_pixels(intrinsics):
    """Emissive 1 cm spheres render within 0.25 px (the test's bound; 1 px asked) of the pinhole projection.

    A tilted, yawed vehicle pins the rotation part of the S <-> MuJoCo mapping,
    off-axis points pin the focal lengths, and the second camera pins
    principalpixel's sign and half-pixel offset.
    """
    from scipy import ndimage

    R_WB = _rot("z", 25.0) @ _rot("y", 8.0) @ _rot("x", -6.0)
    p_WB = np.array([0.2, -0.1, HOVER])
    p_WS, R_WS = vehicle_camera(p_WB, R_WB)
    camera = VirtualCamera(intrinsics, SENSOR.rotation, SENSOR.position)
    points = np.array([[0.0, 0.0, 0.0], [0.6, 0.3, 0.0], [-0.5, -0.4, 0.2], [0.9, -0.5, 0.0], [-0.3, -0.6, 0.4]])
    expected = []
    for M in points:
        uv, depth, visible = camera.project(p_WB, R_WB, M)
        assert visible and depth > 0.5
        expected.append(uv)
    image = render(p_WS, R_WS, spheres=points, intrinsics=intrinsics, tag=False)[:, :, 0].astype(float)
    labels, count = ndimage.label(image > 10)
    assert count == len(points)
    rows_cols = ndimage.center_of_mass(image, labels, range(1, count + 1))
    rendered = np.array([[c, r] for r, c in rows_cols])  # OpenCV (u, v) = (column, row)
    for uv in expected:
        assert np.min(np.linalg.norm(rendered - uv, axis=1)) < 0.25


# --------------------------------------------------------------------------- rendered detection


@needs_rendering
@pytest.mark.parametrize(
    ("p_WB", "R_WB", "tag_yaw_deg"),
    [
        ((0.05, 0.03, HOVER), np.eye(3), 0.0),
        ((0.25, -0.15, HOVER), _rot("z", 30.0) @ _rot("x", 10.0), 40.0),
    ],
    ids=["level", "tilted-yawed"],
)
def test_hover_detection_gives_tag_pose(p_WB, R_WB, tag_yaw_deg):
    """1.5 m over the tag: position within 2 cm in W, corners within 0.5 px, RMS reprojection < 1 px."""
    p_WS, R_WS = vehicle_camera(p_WB, R_WB)
    image = render(p_WS, R_WS, tag_yaw_deg=tag_yaw_deg)
    detection = TagDetector(K, TAG_SIZE, tag_id=0).detect(image)
    assert detection is not None and detection.tag_id == 0
    truth_W = np.array([0.0, 0.0, TAG_TOP])
    position_W = p_WS + R_WS @ detection.position_S
    assert np.linalg.norm(position_W - truth_W) < 0.02
    assert detection.reprojection_error_px < 1.0
    # Tag frame in W: the box's frame (normal up, x along the yawed geom x) within 2 deg.
    R_WT = R_WS @ detection.rotation_S
    angle = math.degrees(math.acos(np.clip((np.trace(R_WT.T @ _rot("z", tag_yaw_deg)) - 1) / 2, -1, 1)))
    assert angle < 2.0
    # Corners, in order, against the pinhole projection of the true corners.
    camera = VirtualCamera(K, SENSOR.rotation, SENSOR.position)
    expected = np.array([camera.project(p_WB, R_WB, c)[0] for c in tag_corners_W(tag_yaw_deg=tag_yaw_deg)])
    assert np.max(np.linalg.norm(detection.corners_px - expected, axis=1)) < 0.5


@needs_rendering
def test_detection_across_field_of_view_and_with_pixel_noise():
    """Tag 32-44 deg off the axis (the 40 deg cone's edge): within 2 mm; with 5 grey levels of noise, within 1 cm.

    Measured (quiet rendering, no noise): 0.1-0.2 mm everywhere; noise sigma 5/255: 1-2.5 mm.
    """
    p_WS, R_WS = vehicle_camera((0.0, 0.0, HOVER), np.eye(3))
    detector = TagDetector(K, TAG_SIZE)
    for x, y in ((1.0, 0.0), (0.0, 0.9), (-1.2, -0.3), (1.4, 0.0)):
        detection = detector.detect(render(p_WS, R_WS, tag_pos=(x, y, 0.0), tag_yaw_deg=15.0))
        assert detection is not None
        assert np.linalg.norm(p_WS + R_WS @ detection.position_S - [x, y, TAG_TOP]) < 0.002
        off_axis = math.degrees(math.atan2(math.hypot(x, y), p_WS[2] - TAG_TOP))
        assert detection.obliquity_deg == pytest.approx(off_axis, abs=0.5)  # a level tag: obliquity = off-axis angle
    image = render(p_WS, R_WS, tag_pos=(0.3, 0.2, 0.0))
    rng = np.random.default_rng(1)
    for _ in range(5):
        noisy = np.clip(image + rng.normal(0.0, 5.0, image.shape), 0, 255).astype(np.uint8)
        detection = detector.detect(noisy)
        assert detection is not None
        assert np.linalg.norm(p_WS + R_WS @ detection.position_S - [0.3, 0.2, TAG_TOP]) < 0.01


@needs_rendering
def test_tag_outside_or_partly_outside_image_is_not_detected():
    """Camera 1.45 m up: the image spans |x| <= 1.45 * 320/286 = 1.62 m; the tag's half-width is 0.125 m."""
    p_WS, R_WS = vehicle_camera((0.0, 0.0, HOVER), np.eye(3))
    detector = TagDetector(K, TAG_SIZE)
    edge_x = (K.width - 0.5 - K.cx) / K.fx * (p_WS[2] - TAG_TOP)  # ground x under the image's right edge
    assert detector.detect(render(p_WS, R_WS, tag_pos=(2.5, 0.0, 0.0))) is None
    # Centre on the image edge: half the tag is cut off.
    assert detector.detect(render(p_WS, R_WS, tag_pos=(edge_x, 0.0, 0.0))) is None
    # Black square 2 px outside the edge, white margin gone: still refused.
    assert detector.detect(render(p_WS, R_WS, tag_pos=(edge_x - 0.1 + 2 * 1.45 / K.fx, 0.0, 0.0))) is None
    # Black square 15 px (3 cells) inside the edge: detected, where it is (the refusals above are not
    # blindness).  Within about 2 cells of the border OpenCV itself finds no quad (10 px here).
    inside = edge_x - 0.1 - 15 * 1.45 / K.fx
    detection = detector.detect(render(p_WS, R_WS, tag_pos=(inside, 0.0, 0.0)))
    assert detection is not None
    assert np.linalg.norm(p_WS + R_WS @ detection.position_S - [inside, 0.0, TAG_TOP]) < 0.03


@needs_rendering
def test_oblique_rendered_view_is_rejected_beyond_threshold():
    """Camera 0.9 m from the tag, looking at it from 60 deg (kept) and 75 deg (refused) off its normal."""
    detector = TagDetector(K, TAG_SIZE)
    permissive = TagDetector(K, TAG_SIZE, max_obliquity_deg=89.0)
    for angle, kept in ((60.0, True), (75.0, False)):
        a = math.radians(angle)
        p_WS = np.array([-0.9 * math.sin(a), 0.0, 0.9 * math.cos(a) + TAG_TOP])
        z = -p_WS / np.linalg.norm(p_WS)
        x = np.array([0.0, -1.0, 0.0])
        R_WS = np.column_stack([x, np.cross(z, x), z])
        image = render(p_WS, R_WS)
        seen = permissive.detect(image)
        assert seen is not None and seen.obliquity_deg == pytest.approx(angle, abs=1.5)
        assert (detector.detect(image) is not None) == kept == (angle <= MAX_OBLIQUITY_DEG)


# --------------------------------------------------------------------------- synthetic images


def synthetic_view(R_ST, t_S, background=128):
    """The tag drawn exactly by a homography (4x supersampled, area-averaged), and its true corners."""
    texture = cv2.cvtColor(tag_texture(0, 16), cv2.COLOR_RGB2GRAY)
    ppc = 16
    s = 4
    # Black-square corners in texture pixels (OpenCV: pixel centres at integers).
    src = np.array([[ppc, ppc], [9 * ppc, ppc], [9 * ppc, 9 * ppc], [ppc, 9 * ppc]], dtype=float) - 0.5
    M_S = (R_ST @ tag_object_points(TAG_SIZE).T).T + t_S
    Kmat = np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1.0]])
    uv = (Kmat @ M_S.T).T
    uv = uv[:, :2] / uv[:, 2:]
    to_fine = np.array([[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1.0]])
    H = to_fine @ cv2.getPerspectiveTransform(src.astype(np.float32), uv.astype(np.float32)).astype(float)
    # Outside the texture (its white margin) lies a grey background.
    fine = cv2.warpPerspective(
        texture,
        H,
        (K.width * s, K.height * s),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=background,
    )
    gray = cv2.resize(fine, (K.width, K.height), interpolation=cv2.INTER_AREA)
    return np.repeat(gray[:, :, None], 3, axis=2), uv


def test_synthetic_views_give_subpixel_corners_and_exact_pose():
    """Noise-free homography images: corners within 0.1 px, position within 2 mm, reprojection < 0.1 px."""
    detector = TagDetector(K, TAG_SIZE)
    for R_ST, t_S in [
        (np.diag([1.0, -1.0, -1.0]), np.array([0.1, -0.05, 1.2])),
        (_rot("x", 180 + 35) @ _rot("z", 20), np.array([-0.2, 0.1, 0.9])),
        (_rot("y", 25) @ _rot("x", 180 - 40) @ _rot("z", -70), np.array([0.3, 0.2, 1.6])),
    ]:
        image, truth = synthetic_view(R_ST, t_S)
        detection = detector.detect(image)
        assert detection is not None
        assert np.max(np.linalg.norm(detection.corners_px - truth, axis=1)) < 0.1
        assert np.linalg.norm(detection.position_S - t_S) < 0.002
        assert detection.reprojection_error_px < 0.1


def test_synthetic_oblique_and_small_views_are_rejected():
    detector = TagDetector(K, TAG_SIZE)
    permissive = TagDetector(K, TAG_SIZE, max_obliquity_deg=89.0)
    for angle in (50.0, 65.0, 68.0, 73.0):  # OpenCV finds no quad at all from about 74 deg here
        # Tag tilted about its x axis by `angle`, centred 1 m in front of the camera.
        image, truth = synthetic_view(np.diag([1.0, -1.0, -1.0]) @ _rot("x", angle), np.array([0.0, 0.0, 1.0]))
        seen = permissive.detect(image)
        assert seen is not None and seen.obliquity_deg == pytest.approx(angle, abs=0.5)
        # Sub-pixel also when foreshortened (measured 0.01-0.12 px; OpenCV's own corners are 1.8 px off).
        assert np.max(np.linalg.norm(seen.corners_px - truth, axis=1)) < 0.2
        assert (detector.detect(image) is not None) == (angle <= MAX_OBLIQUITY_DEG)
    # Too small: 0.2 m at 5 m is 11.4 px across (the threshold is 12 px); at 4 m (14.3 px) it is kept.
    # (Around 11 px OpenCV itself decodes only at some sub-pixel phases, so the threshold's own effect
    # is shown on a 17 px tag that OpenCV always reads: refused with a 20 px threshold.)
    level = np.diag([1.0, -1.0, -1.0])
    assert detector.detect(synthetic_view(level, np.array([0.0, 0.0, 5.0]))[0]) is None
    assert detector.detect(synthetic_view(level, np.array([0.0, 0.0, 4.0]))[0]) is not None
    mid, _ = synthetic_view(level, np.array([0.03, -0.02, 3.36]))
    assert detector.detect(mid) is not None
    assert TagDetector(K, TAG_SIZE, min_tag_size_px=20.0).detect(mid) is None


def _clip_convex(poly, n, c):
    """The part of a convex polygon (list of (x, y)) where ``n . p <= c``."""
    out = []
    for p, q in zip(poly, poly[1:] + poly[:1]):
        dp, dq = n[0] * p[0] + n[1] * p[1] - c, n[0] * q[0] + n[1] * q[1] - c
        if dp <= 0.0:
            out.append(p)
        if (dp <= 0.0) != (dq <= 0.0):
            t = dp / (dp - dq)
            out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return out


def area_coverage(quad, shape):
    """Exact fraction of each pixel (centre (j, i), side 1 px) inside a convex quadrilateral (its area, clipped)."""
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    inside = np.full(shape, np.inf)  # signed distance to the nearest side, > 0 inside
    centre = quad.mean(axis=0)
    for a, b in zip(quad, np.roll(quad, -1, axis=0)):
        n = np.array([b[1] - a[1], a[0] - b[0]]) / np.hypot(*(b - a))
        n = n if n @ (centre - a) > 0 else -n
        inside = np.minimum(inside, (xs - a[0]) * n[0] + (ys - a[1]) * n[1])
    coverage = (inside > 0).astype(float)
    for i, j in zip(*np.nonzero(np.abs(inside) < 0.75)):  # pixels within their half-diagonal of a side
        poly = [tuple(p) for p in quad]
        for n, c in (((-1, 0), 0.5 - j), ((1, 0), j + 0.5), ((0, -1), 0.5 - i), ((0, 1), i + 0.5)):
            poly = _clip_convex(poly, n, c)
        coverage[i, j] = 0.5 * abs(sum(p[0] * q[1] - q[0] * p[1] for p, q in zip(poly, poly[1:] + poly[:1])))
    return coverage


def test_edge_fit_finds_the_edges_of_an_area_averaged_square():
    """refine_corners on a dark quadrilateral whose pixels hold exactly the covered area (anti-aliasing).

    Rotated (13 and -35 deg) and in perspective (no two sides parallel; a keystone), the corners
    1-2 px off: two passes (as TagDetector.detect_gray runs them) give the true corners within
    0.05 px.  Measured here: at most 0.025 px over 60 random 1-2 px starts, what the bilinear
    sampling of oblique edges and the uint8 grey levels leave; an edge moved by one profile
    sample (0.125 px, a sum over the wrong samples) or a corner left where it started fails.
    Occluded or flat edges: an occluder over 8 of an edge's 16 profiles leaves the other 8,
    enough for the fit (the refused ones are left out: still within 0.05 px); over 9, or
    most of the edge, a dark stripe beside it (two crossings of the half level), or a grey
    step of 8 levels (below the 10 required) gives None.
    """
    shape = (150, 170)
    dark, light = 30.0, 210.0
    squares = [
        np.array([[52.3, 31.7], [121.9, 48.2], [108.6, 116.1], [38.4, 102.8]]),
        np.array([[50.92, 70.12], [89.26, 43.28], [121.21, 84.38], [78.62, 114.21]]),
    ]
    radius = np.array([1.0, 1.5, 2.0, 1.2])
    for truth in squares:
        coverage = area_coverage(truth, shape)
        image = np.round(light - (light - dark) * coverage).astype(np.uint8)
        for k in range(4):
            angle = np.radians([30.0, 150.0, 250.0, 330.0]) + k * math.pi / 2
            start = truth + radius[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
            once = refine_corners(image, start)
            assert once is not None
            twice = refine_corners(image, once)
            assert twice is not None
            np.testing.assert_allclose(twice, truth, rtol=0, atol=0.05)
        flat = np.round(128.0 - 8.0 * coverage).astype(np.uint8)
        assert refine_corners(flat, truth) is None

    # The largest accepted move of a corner (3 px): the whole square shifted by 2.5 px is found,
    # by 3.5 px it is refused (its edges are still inside the profiles, which reach 6 px here).
    shift = np.array([1.0, 0.0])
    found = refine_corners(image, squares[1] + 2.5 * shift)
    assert found is not None
    np.testing.assert_allclose(refine_corners(image, found), squares[1], rtol=0, atol=0.05)  # two passes
    assert refine_corners(image, squares[1] + 3.5 * shift) is None

    # An occluder of uniform grey straddling side 1 (corner 1 to corner 2) between profiles:
    # these lie at tag_edges._FRACTIONS of the side (k = 0..15), so the bar from between k0 - 1
    # and k0 to between 14 and 15 covers 15 - k0 of them.
    truth = squares[0]
    coverage = area_coverage(truth, shape)
    a, side = truth[1], truth[2] - truth[1]
    across = 10.0 * np.array([side[1], -side[0]]) / np.linalg.norm(side)

    def occluded(f0, f1, inner=-1.0, outer=1.0, grey=120.0):
        """The square with a bar of `grey` over the side from f0 to f1 of it, inner to outer times 10 px out."""
        bar = np.array([a + f0 * side + inner * across, a + f1 * side + inner * across])
        bar = np.concatenate([bar, [a + f1 * side + outer * across, a + f0 * side + outer * across]])
        over = area_coverage(bar, shape)
        return np.round((1.0 - over) * (light - (light - dark) * coverage) + over * grey).astype(np.uint8)

    def between(k):
        return 0.5 * (_FRACTIONS[k - 1] + _FRACTIONS[k])

    eight = refine_corners(occluded(between(7), between(15)), truth)
    assert eight is not None
    np.testing.assert_allclose(eight, truth, rtol=0, atol=0.05)
    assert refine_corners(occluded(between(6), between(15)), truth) is None
    # A dark stripe 1.5-3 px beyond the side: the light ends stay light, but a profile crosses twice.
    assert refine_corners(occluded(between(6), between(15), 0.15, 0.3, dark), truth) is None
    start = truth + radius[:, None] * np.column_stack([np.cos([0.5, 2.0, 3.5, 5.0]), np.sin([0.5, 2.0, 3.5, 5.0])])
    assert refine_corners(occluded(0.1, 0.9), start) is None


# --------------------------------------------------------------------------- texture and inputs


def test_tag_texture_layout_and_png(tmp_path):
    image = tag_texture(7, 8)
    assert image.shape == (80, 80, 3) and image.dtype == np.uint8
    gray = image[:, :, 0]
    assert np.all(gray[:8] == 255) and np.all(gray[-8:] == 255) and np.all(gray[:, :8] == 255)
    assert np.all(gray[8:16, 8:72] == 0) and np.all(gray[8:72, 8:16] == 0)  # black border cells
    assert 8 / 10 == BLACK_FRACTION
    # Decodes as its own id (on a larger white canvas, as the detector needs some surround).
    canvas = np.full((K.height, K.width, 3), 255, np.uint8)
    big = tag_texture(7, 20)
    canvas[40:240, 40:240] = big
    detection = TagDetector(K, TAG_SIZE).detect(canvas)
    assert detection is not None and detection.tag_id == 7
    assert TagDetector(K, TAG_SIZE, tag_id=8).detect(canvas) is None
    path = write_tag_texture(tmp_path / "tag.png", 7, 8)
    assert np.array_equal(cv2.imread(str(path))[:, :, ::-1], image)
    with pytest.raises(TagDetectionError, match=r"\.png"):
        write_tag_texture(tmp_path / "tag.jpg")
    with pytest.raises(TagDetectionError, match="cannot write"):
        write_tag_texture(tmp_path / "missing" / "tag.png")


@pytest.mark.parametrize("value", [0, -1.0, float("nan"), float("inf"), 1e6, "0.2", True])
def test_tag_size_bounds(value):
    with pytest.raises(TagDetectionError, match="tag_size_m"):
        TagDetector(K, value)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"pixels_per_cell": 0}, "pixels_per_cell"),
        ({"pixels_per_cell": 1000}, "pixels_per_cell"),
        ({"pixels_per_cell": 2.5}, "pixels_per_cell"),
        ({"tag_id": 587}, "tag_id"),
        ({"tag_id": -1}, "tag_id"),
    ],
)
def test_texture_bounds(kwargs, name):
    with pytest.raises(TagDetectionError, match=name):
        tag_texture(**kwargs)


def test_detector_threshold_and_image_bounds():
    with pytest.raises(TagDetectionError, match="max_obliquity_deg"):
        TagDetector(K, TAG_SIZE, max_obliquity_deg=90.0)
    with pytest.raises(TagDetectionError, match="intrinsics"):
        TagDetector((640, 480), TAG_SIZE)
    detector = TagDetector(K, TAG_SIZE)
    for bad in (np.zeros((480, 640), np.uint8), np.zeros((240, 320, 3), np.uint8), np.zeros((480, 640, 3))):
        with pytest.raises(TagDetectionError, match="image must be uint8 of shape"):
            detector.detect(bad)
    assert detector.detect(np.full((480, 640, 3), 128, np.uint8)) is None


# --------------------------------------------------------------------------- search box, shared pass


def _same(a, b) -> bool:
    """Two detections are the same bit for bit (or both None)."""
    if a is None or b is None:
        return a is None and b is None
    return (
        a.tag_id == b.tag_id
        and np.array_equal(a.corners_px, b.corners_px)
        and np.array_equal(a.position_S, b.position_S)
        and np.array_equal(a.rotation_S, b.rotation_S)
        and a.reprojection_error_px == b.reprojection_error_px
    )


@needs_rendering
def test_subpixel_refinement_is_opencvs_bit_for_bit():
    """TagDetector refines only the chosen quad, itself: the corners are those of cv2.aruco's CORNER_REFINE_SUBPIX."""
    detector = TagDetector(K, TAG_SIZE, tag_id=0)
    p = cv2.aruco.DetectorParameters()
    for name in (
        "cornerRefinementWinSize",
        "relativeCornerRefinmentWinSize",
        "minDistanceToBorder",
        "minMarkerPerimeterRate",
        "detectInvertedMarker",
    ):
        setattr(p, name, getattr(detector._params, name))
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    opencv = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), p)
    for p_WB, R_WB, yaw in (
        ((0.05, 0.03, HOVER), np.eye(3), 0.0),
        ((0.4, -0.3, 1.1), _rot("x", 15.0), 35.0),
        ((-0.6, 0.2, 2.2), _rot("y", -8.0), 70.0),
    ):
        gray = detector.gray(render(*vehicle_camera(p_WB, R_WB), tag_yaw_deg=yaw))
        corners, ids, _ = opencv.detectMarkers(gray)
        ((tag_id, quad),) = detector.find(gray)
        assert ids.ravel().tolist() == [tag_id] == [0]
        assert np.array_equal(detector._subpix(gray, quad), np.asarray(corners[0], dtype=float).reshape(4, 2))


@needs_rendering
def test_a_search_box_gives_the_whole_images_detection_bit_for_bit():
    """Boxes around the tag, off it, cutting it, clipped by the image edge: the same detection, or a fall-back.

    A box is conclusive only when the quad lies ``box_guard_px`` inside it; otherwise find() says None
    and detect() searches the whole image, so the result is always the whole image's.
    """
    detector = TagDetector(K, TAG_SIZE, tag_id=0)
    p_WS, R_WS = vehicle_camera((0.0, 0.0, HOVER), _rot("x", 5.0))
    edge_x = (K.width - 0.5 - K.cx) / K.fx * (p_WS[2] - TAG_TOP)
    conclusive = 0
    for tag_pos in ((0.1, 0.05, 0.0), (edge_x - 0.1 - 15 * 1.45 / K.fx, 0.0, 0.0), (-0.7, 0.6, 0.0)):
        image = render(p_WS, R_WS, tag_pos=tag_pos, tag_yaw_deg=20.0)
        gray = detector.gray(image)
        whole = detector.detect(image)
        assert whole is not None
        lo, hi = whole.corners_px.min(axis=0), whole.corners_px.max(axis=0)
        for margin in (detector.box_guard_px + 1, 40, 200):
            for shift in ((0, 0), (9, -7), (-25, 0), (300, 300)):
                box = (*np.floor(lo - margin + shift).astype(int), *np.ceil(hi + margin + shift).astype(int))
                found = detector.find(gray, box)
                inside = bool(
                    np.all(lo >= np.array(box[:2]) + detector.box_guard_px)
                    and np.all(hi <= np.minimum(box[2:], (K.width, K.height)) - 1 - detector.box_guard_px)
                )
                # Conclusive exactly when the tag lies guard_px inside the box's sides that are not the image's.
                if found is not None:
                    conclusive += 1
                    assert [i for i, _ in found] == [0]
                elif inside and box[2] < K.width and box[0] > 0:
                    raise AssertionError(f"box {box} holds the tag well inside but was not conclusive")
                assert _same(detector.detect(image, box), whole)
    assert conclusive >= 12  # most boxes that hold the tag did the work without the whole-image pass
    # A box without the tag is not conclusive; detection falls back to the whole image.
    assert detector.find(gray, (0, 0, 60, 60)) is None


@needs_rendering
def test_one_whole_image_pass_serves_every_tag():
    """Three tags: detect_gray(quads=find(gray)) is each tag's own detection, bit for bit; an absent id is None."""
    mujoco = rb.import_mujoco()
    p_WS, R_WS = vehicle_camera((0.0, 0.0, HOVER), np.eye(3))
    spec = mujoco.MjSpec.from_string(
        f"""<mujoco><visual><global offwidth="{K.width}" offheight="{K.height}"/>
        <headlight ambient=".15 .15 .15" diffuse=".15 .15 .15" specular="0 0 0"/></visual>
        <worldbody><light pos="0 0 5" dir="0 0 -1" directional="true" diffuse=".4 .4 .4" specular="0 0 0"/>
        <camera name="onboard" pos="{_vec(p_WS)}" quat="{_quat(np.asarray(R_WS) @ rb.R_SC)}"
          {" ".join(f'{a}="{v}"' for a, v in rb.camera_intrinsic_attributes(K).items())}/></worldbody></mujoco>"""
    )
    half = rb.tag_geom_half_size(TAG_SIZE)
    for j, (x, y) in enumerate(((-0.5, 0.2), (0.3, -0.1), (0.6, 0.5))):
        rb.add_tag_material(spec, f"tag{j}", tag_id=j)
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX, size=[half, half, TAG_TOP / 2], pos=[x, y, TAG_TOP / 2], material=f"tag{j}"
        )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, K.height, K.width) as renderer:
        renderer.update_scene(data, camera="onboard")
        image = renderer.render().copy()
    detectors = [TagDetector(K, TAG_SIZE, tag_id=j) for j in range(4)]
    gray = detectors[0].gray(image)
    quads = detectors[0].find(gray)
    assert sorted(i for i, _ in quads) == [0, 1, 2]
    for j, detector in enumerate(detectors):
        shared = detector.detect_gray(gray, quads=quads)
        assert (shared is None) == (j == 3)
        assert _same(shared, detector.detect(image))


# --------------------------------------------------------------------------- timing (reported, loosely bounded)


def _median_time(fn, n: int) -> float:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


@needs_rendering
def test_detection_and_rendering_speed(capsys):
    """Median detection time per 640x480 frame, and bare-renderer frames per second at 640x480 and 320x240."""
    mujoco = rb.import_mujoco()
    p_WS, R_WS = vehicle_camera((0.05, 0.03, HOVER), np.eye(3))
    image = render(p_WS, R_WS)
    detector = TagDetector(K, TAG_SIZE)
    assert detector.detect(image) is not None
    detect_s = _median_time(lambda: detector.detect(image), 100)
    half = CameraIntrinsics(320, 240, 143.0, 143.0, 160.0, 120.0)
    fps = {}
    for k in (K, half):
        xml = f"""<mujoco><visual><global offwidth="{k.width}" offheight="{k.height}"/></visual>
          <asset><texture name="g" type="2d" builtin="checker" rgb1=".4 .4 .4" rgb2=".6 .6 .6" width="64" height="64"/>
          <material name="g" texture="g" texrepeat="8 8"/></asset>
          <worldbody><light pos="0 0 5" dir="0 0 -1" directional="true"/><geom type="plane" size="20 20 .1" material="g"/>
          <camera name="c" pos="0 0 1.45" {" ".join(f'{a}="{v}"' for a, v in rb.camera_intrinsic_attributes(k).items())}/>
          </worldbody></mujoco>"""
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, k.height, k.width) as renderer:

            def frame(renderer=renderer, data=data):
                renderer.update_scene(data, camera="c")
                renderer.render()

            frame()
            fps[k.width] = 1.0 / _median_time(frame, 60)
    load = os.getloadavg()
    with capsys.disabled():
        print(
            f"\n[apriltag timing] detection {detect_s * 1e3:.2f} ms/frame (640x480, median of 100); "
            f"renderer {fps[640]:.1f} fps at 640x480, {fps[320]:.1f} fps at 320x240 (median of 60); "
            f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores"
        )
    assert detect_s < 0.05 and fps[640] > 1.0  # sanity bounds only: the machine is shared
