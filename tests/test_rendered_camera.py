"""The rendered camera (camera.model: rendered): MuJoCo images, AprilTag detection, in the closed loop."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest

if importlib.util.find_spec("mujoco") is None or importlib.util.find_spec("cv2") is None:
    pytest.skip("the [mujoco] extra is not installed", allow_module_level=True)

from pnmpc import Platform
from pnmpc.perception import VirtualCamera
from pnmpc.perception.render_backend import rendering_skip_reason
from pnmpc.platform import rotation_zyx

_SKIP = rendering_skip_reason()
pytestmark = pytest.mark.skipif(_SKIP is not None, reason=_SKIP or "")

TAG = 0.2  # m, edge of the black square (the scenarios' tag_size_m)


@pytest.fixture(scope="module")
def rig():
    """A quad_x MuJoCo plant with one tag, and its rendered camera at 60 Hz."""
    from pnmpc.perception.rendered import RenderedSource
    from pnmpc.sim.mujoco_plant import MujocoPlant

    quad = Platform.preset("quad_x")
    plant = MujocoPlant(quad, 0.005, n_tags=1, tag_size_m=TAG)
    s = quad.sensor
    source = RenderedSource(plant, plant.onboard, s.rotation, s.position, tag_size_m=TAG)
    return quad, plant, source


def _frame(rig, position, attitude=(0.0, 0.0, 0.0), tag=(0.0, 0.0, 0.0)):
    """Place vehicle and tag, capture one frame; return (measurements, the source, body, tag state)."""
    _quad, plant, source = rig
    plant.reset(position, attitude=attitude)
    source._next_capture = 0  # due now
    feats = np.array([[*tag, 0.0, 0.0, 0.0]])
    body = plant.body
    return source.poll(0.0, body, feats), source, body, feats


@pytest.mark.parametrize(
    "position, attitude",
    [((0.0, 0.0, 1.5), (0.0, 0.0, 0.0)), ((0.2, -0.15, 1.5), (0.05, -0.08, 0.6)), ((0.0, 0.1, 2.0), (0.0, 0.0, -1.0))],
)
def test_hover_over_the_tag_measures_its_position_within_2_cm(rig, position, attitude):
    meas, source, _body, feats = _frame(rig, position, attitude)
    assert len(meas) == 1
    m = meas[0]
    assert m.capture_time == 0.0 and m.feature_index == 0
    assert np.linalg.norm(m.position_W - feats[0, 0:3]) < 0.02
    # the covariance is a proper one, and its depth spread covers the error
    assert np.all(np.linalg.eigvalsh(m.covariance_W) > 0)
    values = dict(zip(source.log_columns, source.log_values()))
    assert values["frame"] == 1 and values["det1"] == 1
    assert values["det1_pos_err_m"] == pytest.approx(np.linalg.norm(m.position_W - feats[0, 0:3]))
    assert values["det1_rot_err_deg"] < 3.0  # the tag lies flat, along W's axes
    assert values["det1_reproj_px"] < 0.5


def test_the_projection_of_the_tag_corners_matches_the_rendered_image_within_1_px(rig):
    """Pinhole projection of the true corners (face 1 mm above the point) vs the corners found in the image."""
    quad, plant, _ = rig
    _meas, source, body, _feats = _frame(rig, (0.25, 0.1, 1.6), (0.1, 0.05, 0.4))
    det = source.last_detections[0]
    assert det is not None
    camera = VirtualCamera(plant.onboard, quad.sensor.rotation, quad.sensor.position)
    R = rotation_zyx(*body[6:9])
    h = TAG / 2
    # OpenCV's corner order: top-left, top-right, bottom-right, bottom-left of the tag image (+y up = W's +y)
    corners_W = [(-h, h), (h, h), (h, -h), (-h, -h)]
    expected = np.array([camera.project(body[0:3], R, [x, y, 0.001])[0] for x, y in corners_W])
    assert np.max(np.linalg.norm(det.corners_px - expected, axis=1)) < 1.0


# From 1.45 m the image's lower edge (v = 480 px) lies 240 / 286 * 1.449 = 1.216 m along -y_W.
@pytest.mark.parametrize("tag", [(2.0, 0.0, 0.0), (0.0, -1.216, 0.0), (0.0, -1.3, 0.0)])
def test_a_tag_outside_the_image_gives_no_detection(rig, tag):
    """Far outside, centred on the image's lower edge, and just past it: no measurement, logged as 0."""
    meas, source, _body, _feats = _frame(rig, (0.0, 0.0, 1.5), tag=tag)
    assert meas == []
    values = dict(zip(source.log_columns, source.log_values()))
    assert values["frame"] == 1 and values["det1"] == 0 and np.isnan(values["det1_u1"])


def test_a_region_read_back_alone_has_the_whole_frames_pixels(rig):
    """The camera reads back only its boxes: each region's pixels are those of the whole frame, which
    itself is what mujoco.Renderer gives (rows top-down), at the corners and edges of the image too."""
    _quad, _plant, source = rig
    _frame(rig, (0.1, -0.05, 1.2), (0.1, 0.05, 0.3))
    whole = source.last_image
    assert whole is not None and source.last_image is whole  # read once, then kept
    k = source.intrinsics
    assert whole.shape == (k.height, k.width, 3) and whole.std() > 10  # the tag and the ground, not blank
    for box in [
        (0, 0, 40, 30),
        (k.width - 17, k.height - 9, k.width, k.height),
        (200, 100, 331, 260),
        (5, 400, 6, 401),
    ]:
        u0, v0, u1, v1 = box
        np.testing.assert_array_equal(source._read(box), whole[v0:v1, u0:u1], err_msg=str(box))
    np.testing.assert_array_equal(source.render(), whole)  # the mujoco.Renderer image of the same scene
    assert source.last_image is whole  # an extra render() leaves the capture's image
    _frame(rig, (0.3, 0.2, 1.4))
    unread = source.render("chase")  # drawn over before last_image was asked for
    assert source.last_image is not None and not np.array_equal(source.last_image, unread)
    np.testing.assert_array_equal(source.last_image, source.render())  # still the capture's view


def test_a_large_tag_found_in_its_box_reads_back_every_pixel_its_edge_fit_needs(rig):
    """A 440 px tag whose predicted box is offset by 110 px: the box is conclusive, and the edge fit
    reads far beyond the box's guard; the region read back covers it, so the detection is the whole
    frame's, bit for bit (with a fixed 16 px margin it was lost: review of 20 December)."""
    import dataclasses as dc

    _quad, _plant, source = rig
    _frame(rig, (0.0, 0.0, 0.18))
    seen = source.last_detections[0]
    assert seen is not None and np.ptp(seen.corners_px[:, 0]) > 400
    shifted = dc.replace(seen, corners_px=seen.corners_px + [110.0, 0.0])

    def detect(last):
        source.last_detections[0], source._previous[0] = last, last
        _frame(rig, (0.0, 0.0, 0.18))
        return source.last_detections[0]

    boxed, whole = detect(shifted), detect(None)  # None: no box, the whole frame is read
    assert boxed is not None and whole is not None
    np.testing.assert_array_equal(boxed.corners_px, whole.corners_px)
    np.testing.assert_array_equal(boxed.position_S, whole.position_S)


def test_frames_are_rendered_only_at_the_camera_rate(rig):
    """60 Hz camera polled at 200 Hz for 0.5 s: 30 frames, each taken at the first poll at or after k / 60 s."""
    _quad, plant, source = rig
    plant.reset((0.0, 0.0, 1.5))
    source._next_capture, source._pending = 0, type(source._pending)()
    before = source.frames
    feats = np.zeros((1, 6))
    delivered = []
    for k in range(100):
        t = k * 0.005
        delivered += source.poll(t, plant.body, feats)
    assert source.frames - before == 30
    assert len(delivered) == 30
    for k, m in enumerate(delivered):
        assert k / 60 - 1e-9 <= m.capture_time < k / 60 + 0.005


def test_closed_loop_mujoco_rendered_keeps_the_tag_detected_in_the_fig6_scenario():
    """circle-hover (Fig. 6), shortened to 3 s, quad_x, on MuJoCo with the rendered camera.

    Required: the tag is detected in at least 85 % of all frames and in at least 97 % of the frames
    after the first 0.5 s (measured: 92 % and 99 %; the misses are the frames of 0.27-0.5 s, with the
    tag at the image border, c_beta 0.771-0.794 against cos(alpha) 0.766; position error median 1 mm), and never
    leaves the FoV cone.
    """
    from pnmpc.sim import Scenario, simulate
    from pnmpc.sim.parts import CameraModel, PlantEngine

    base = Scenario.load("circle-hover").with_overrides(duration=3.0)
    sc = dataclasses.replace(
        base,
        plant=dataclasses.replace(base.plant, engine=PlantEngine.MUJOCO),
        camera=dataclasses.replace(base.camera, model=CameraModel.RENDERED),
    )
    run = simulate(sc, progress=False, plots=False)
    s, log = run.summary, run.log
    assert s["status"] == "completed"
    assert s["plant_engine"] == "mujoco" and s["camera_model"] == "rendered"
    assert s["frames_rendered"] == 180
    assert s["detection_rate"] >= 0.85
    frames = (log["frame"] == 1) & (log["t"] >= 0.5)
    assert np.mean(log["det1"][frames] == 1) >= 0.97
    assert s["time_out_of_view_s"] == 0.0
    assert s["detection_position_error_m"]["median"] < 0.04


def test_a_fov_margin_keeps_the_whole_tag_in_the_image():
    """circle-hover, 3 s, MuJoCo and the rendered camera: with the tag's centre held inside the sensor's
    cone, its square is cut by the image's edge in some frames (the cone touches the image's short
    side); with the controller's cone 6 deg narrower (about atan(tag half-diagonal / depth) = 5.5 deg)
    every frame shows it.  The run's own figures keep the sensor's cone."""
    import math

    from pnmpc.sim import Scenario, simulate
    from pnmpc.sim.parts import CameraModel, PlantEngine

    base = Scenario.load("circle-hover").with_overrides(duration=3.0)
    sc = dataclasses.replace(
        base,
        plant=dataclasses.replace(base.plant, engine=PlantEngine.MUJOCO),
        camera=dataclasses.replace(base.camera, model=CameraModel.RENDERED),
    )
    narrowed = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, fov_margin_deg=6.0))
    plain, margin = simulate(sc, progress=False, plots=False), simulate(narrowed, progress=False, plots=False)
    assert plain.summary["detection_rate"] < 0.95  # measured 0.922 on 20 December
    assert margin.summary["detection_rate"] == 1.0
    for run, m in ((plain, 0.0), (margin, 6.0)):
        assert run.summary["fov_margin_deg"] == m
        assert run.summary["cos_alpha"] == pytest.approx(math.cos(sc.platform.sensor.fov_half_angle))


def test_video_shows_the_onboard_image_with_the_detection_beside_the_chase_camera(tmp_path):
    """0.5 s of circle-hover with --video's recorder: 15 frames at 30 fps, the detected tag outlined in green."""
    import imageio.v2 as imageio

    from pnmpc.sim import Scenario, simulate
    from pnmpc.sim.parts import CameraModel, PlantEngine

    base = Scenario.load("circle-hover").with_overrides(duration=0.5)
    sc = dataclasses.replace(
        base,
        plant=dataclasses.replace(base.plant, engine=PlantEngine.MUJOCO),
        camera=dataclasses.replace(base.camera, model=CameraModel.RENDERED),
    )
    run = simulate(sc, out_dir=tmp_path, progress=False, plots=False, video=True)
    assert run.summary["video_frames"] == 15
    reader = imageio.get_reader(str(tmp_path / "video.mp4"))
    assert reader.get_meta_data()["fps"] == pytest.approx(30.0)
    frames = [f for f in reader.iter_data()]
    assert len(frames) == 15
    first = frames[0]
    assert first.shape == (480, 640 + 480, 3)  # onboard 640 x 480 beside the 480 x 480 chase view
    onboard = first[:, :640].astype(int)
    green = (onboard[:, :, 1] > 180) & (onboard[:, :, 0] < 90) & (onboard[:, :, 2] < 90)
    assert green.sum() > 50  # the outline of the tag detected in the first frame
    assert run.log["det1"][0] == 1


def test_cli_video_of_a_builtin_engine_run(capsys, tmp_path):
    """`--video` on the built-in engine: the run is shown in a display-only MuJoCo scene (0.4 s: 12 frames)."""
    import json

    import imageio.v2 as imageio

    from pnmpc.cli import main

    code = main(["simulate", "increasing-speed", "--duration", "0.4", "--video", "--quiet", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and "video.mp4" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["plant_engine"] == "builtin" and summary["video_frames"] == 12
    frames = list(imageio.get_reader(str(tmp_path / "video.mp4")).iter_data())
    assert len(frames) == 12 and frames[0].shape == (480, 1120, 3)


def test_search_boxes_change_nothing_in_the_closed_loop(monkeypatch):
    """three-markers, 1 s on MuJoCo with the rendered camera at half size: the run that looks for the tags
    in predicted boxes logs bit for bit what the run searching the whole image for each tag logs (timing
    columns aside), and most frames need no whole-image pass."""
    from pnmpc.perception import apriltag
    from pnmpc.perception.rendered import RenderedSource
    from pnmpc.sim import Scenario, simulate
    from pnmpc.sim.parts import CameraModel, PlantEngine, rendered_intrinsics

    base = Scenario.load("three-markers").with_overrides(duration=1.0)
    sc = dataclasses.replace(
        base,
        plant=dataclasses.replace(base.plant, engine=PlantEngine.MUJOCO),
        camera=dataclasses.replace(base.camera, model=CameraModel.RENDERED, render_scale=0.5),
    )
    k = rendered_intrinsics(sc)
    passes = {"whole": 0, "box": 0}
    quads = apriltag.TagDetector._quads

    def counted(gray, aruco, offset):
        passes["whole" if gray.shape == (k.height, k.width) else "box"] += 1
        return quads(gray, aruco, offset)

    monkeypatch.setattr(apriltag.TagDetector, "_quads", staticmethod(counted))
    boxed = simulate(sc, progress=False, plots=False)
    with_boxes = dict(passes)
    passes.update(whole=0, box=0)
    monkeypatch.setattr(RenderedSource, "_predicted_box", lambda self, j, guard: None)
    whole = simulate(sc, progress=False, plots=False)
    frames = boxed.summary["frames_rendered"]
    assert frames == 60 and boxed.summary["detection_rate"] > 0.9
    assert passes == {"whole": frames, "box": 0}  # one pass a frame for all three tags
    assert with_boxes["whole"] <= 0.1 * frames and with_boxes["box"] >= 2.7 * frames
    timing = {"solve_ms", "feedback_ms", "step_ms"}
    for column, values in boxed.log.items():
        if column not in timing:
            assert np.array_equal(values, whole.log[column], equal_nan=values.dtype.kind == "f"), column
