"""Tests of the virtual camera and the feature predictor (pnmpc.perception)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pnmpc.errors import PnmpcError
from pnmpc.perception import (
    CameraConfigError,
    CameraIntrinsics,
    CameraTimeError,
    FeaturePredictor,
    MotionModel,
    PredictorConfigError,
    PredictorNotInitializedError,
    VirtualCamera,
)
from pnmpc.sim.motions import CircleMotion

ALPHA = math.radians(40.0)
# Down-looking camera: rotation_rpy_deg [180, 0, 0] -> R_BS = Rx(180 deg).
R_DOWN = np.diag([1.0, -1.0, -1.0])
R_S_BODY = np.array([0.0, 0.0, -0.05])


def rz(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def make_camera(**kwargs) -> VirtualCamera:
    kwargs.setdefault("rng", np.random.default_rng(0))
    return VirtualCamera(CameraIntrinsics.from_fov(ALPHA), R_DOWN, R_S_BODY, **kwargs)


# --------------------------------------------------------------------- intrinsics
def test_from_fov_inscribes_cone_in_short_half_dimension():
    k = CameraIntrinsics.from_fov(ALPHA, width=640, height=480)
    f = 240.0 / math.tan(ALPHA)
    assert_allclose([k.fx, k.fy, k.cx, k.cy], [f, f, 320.0, 240.0], rtol=1e-12)
    assert (k.width, k.height) == (640, 480)
    # A ray at exactly alpha along y lands on the top/bottom image edge.
    assert_allclose(k.fy * math.tan(ALPHA) + k.cy, 480.0, rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"latency_s": -0.01}, "latency_s"),
        ({"pixel_noise_px": -1.0}, "pixel_noise_px"),
        ({"dropout_probability": 1.0}, "dropout_probability"),
        ({"dropout_probability": -0.1}, "dropout_probability"),
        ({"tag_size_m": 0.0}, "tag_size_m"),
    ],
)
def test_camera_rejects_bad_config(kwargs, name):
    with pytest.raises(CameraConfigError, match=name) as info:
        make_camera(**kwargs)
    assert isinstance(info.value, ValueError) and isinstance(info.value, PnmpcError)


def test_camera_rejects_non_rotation_and_bad_fov():
    with pytest.raises(CameraConfigError, match="R_BS"):
        VirtualCamera(CameraIntrinsics.from_fov(ALPHA), 2.0 * np.eye(3), np.zeros(3))
    with pytest.raises(CameraConfigError, match="fov_half_angle_rad"):
        CameraIntrinsics.from_fov(math.pi / 2)


def test_platform_and_camera_share_one_intrinsics_record():
    import pnmpc

    assert pnmpc.CameraIntrinsics is CameraIntrinsics
    k = CameraIntrinsics(320, 240, 200.0, 200.0, 160.0, 120.0)
    assert VirtualCamera(k, R_DOWN, np.zeros(3)).intrinsics is k

    class Record:  # same fields, but not the record: refused with a clear message
        width, height, fx, fy, cx, cy = 320, 240, 200.0, 200.0, 160.0, 120.0

    with pytest.raises(CameraConfigError, match=r"intrinsics must be a pnmpc.CameraIntrinsics, got Record"):
        VirtualCamera(Record(), R_DOWN, np.zeros(3))


# --------------------------------------------------------------------- projection
def test_marker_below_level_vehicle_projects_to_principal_point():
    cam = make_camera()
    h = 2.0
    uv, depth, visible = cam.project([0.0, 0.0, h], np.eye(3), [0.0, 0.0, 0.0])
    assert visible
    assert_allclose(uv, [320.0, 240.0], atol=1e-9)
    assert_allclose(depth, h - 0.05, rtol=1e-12)  # sensor sits 5 cm below O_B


def test_offset_marker_projects_with_frame_signs():
    cam = make_camera()
    k = cam.intrinsics
    h, dx, dy = 2.0, 0.3, 0.2
    Z = h - 0.05
    # Down camera: x_S = x_B (forward = image right), y_S = -y_B (left = image up).
    uv, _, visible = cam.project([0.0, 0.0, h], np.eye(3), [dx, 0.0, 0.0])
    assert visible
    assert_allclose(uv, [k.cx + k.fx * dx / Z, k.cy], atol=1e-9)
    uv, _, _ = cam.project([0.0, 0.0, h], np.eye(3), [0.0, dy, 0.0])
    assert_allclose(uv, [k.cx, k.cy - k.fy * dy / Z], atol=1e-9)
    # Yaw +90 deg: world +x is the body's -y (right), i.e. image down.
    uv, _, _ = cam.project([0.0, 0.0, h], rz(math.pi / 2), [dx, 0.0, 0.0])
    assert_allclose(uv, [k.cx, k.cy + k.fy * dx / Z], atol=1e-9)


def test_rolled_vehicle_shifts_marker_by_tan_roll():
    cam = VirtualCamera(CameraIntrinsics.from_fov(ALPHA), R_DOWN, np.zeros(3))
    k = cam.intrinsics
    phi, h = math.radians(10.0), 1.5
    # Roll +phi lifts the left side, tilting the optical axis to +y_W; the
    # marker straight below moves to v = cy + fy tan(phi) at depth h cos(phi).
    uv, depth, visible = cam.project([0.0, 0.0, h], rx(phi), [0.0, 0.0, 0.0])
    assert visible
    assert_allclose(uv, [k.cx, k.cy + k.fy * math.tan(phi)], atol=1e-9)
    assert_allclose(depth, h * math.cos(phi), rtol=1e-12)


def test_marker_behind_or_outside_is_not_visible():
    cam = make_camera()
    uv, depth, visible = cam.project([0.0, 0.0, 2.0], np.eye(3), [0.0, 0.0, 3.0])
    assert not visible and depth < 0.0 and np.all(np.isnan(uv))
    # 40 deg half-angle cone fits the 480 px height; 45 deg off-axis along x
    # is still inside the wider 640 px image, 55 deg is outside.
    h = 2.0 - 0.05
    _, _, visible = cam.project([0.0, 0.0, 2.0], np.eye(3), [h * math.tan(math.radians(45)), 0, 0])
    assert visible
    _, _, visible = cam.project([0.0, 0.0, 2.0], np.eye(3), [h * math.tan(math.radians(55)), 0, 0])
    assert not visible
    _, _, visible = cam.project([0.0, 0.0, 2.0], np.eye(3), [0, h * math.tan(math.radians(41)), 0])
    assert not visible
    assert cam.poll(0.0, [0.0, 0.0, 2.0], np.eye(3), [0.0, 0.0, 3.0]) == []


# --------------------------------------------------------------------- timing
def test_60hz_capture_count_latency_and_capture_pose():
    latency = 0.05
    cam = make_camera(rate_hz=60.0, latency_s=latency)
    dt = 1.0 / 200.0
    got = []
    for i in range(200 + 20):  # 1.1 s of polls, so captures in [0, 1) are all delivered
        t = i * dt
        p = np.array([0.1 * t, 0.0, 2.0])  # the pose changes every poll
        for m in cam.poll(t, p, rz(0.2 * t), [0.1 * t + 0.05, 0.0, 0.0]):
            assert t + 1e-12 >= m.delivery_time  # never delivered early
            assert t - m.delivery_time < dt  # ... and at the first poll after
            got.append(m)
    in_first_second = [m for m in got if m.capture_time < 1.0]
    assert len(in_first_second) == 60
    cap = np.array([m.capture_time for m in in_first_second])
    k = np.arange(60)
    # Captured at the first 200 Hz poll at or after each instant k/60.
    assert np.all(cap >= k / 60.0 - 1e-9) and np.all(cap - k / 60.0 < dt)
    assert_allclose([m.delivery_time - m.capture_time for m in got], latency, atol=1e-12)
    for m in got:
        assert_allclose(m.p_WB, [0.1 * m.capture_time, 0.0, 2.0], atol=1e-12)
        assert_allclose(m.R_WB, rz(0.2 * m.capture_time), atol=1e-12)
        # Noise-free: the measurement maps back exactly to the capture-time feature.
        M_W, cov_W = cam.measurement_to_world(m)
        assert_allclose(M_W, [0.1 * m.capture_time + 0.05, 0.0, 0.0], atol=1e-12)
        assert_allclose(cov_W, np.zeros((3, 3)), atol=1e-15)


def test_slow_polling_gives_one_frame_per_poll_and_time_must_not_decrease():
    cam = make_camera(rate_hz=60.0)
    n = sum(len(cam.poll(0.1 * i, [0, 0, 2.0], np.eye(3), [0, 0, 0])) for i in range(10))
    assert n == 10  # 10 Hz polling of a 60 Hz camera: no burst of stale frames
    with pytest.raises(CameraTimeError):
        cam.poll(0.5, [0, 0, 2.0], np.eye(3), [0, 0, 0])


def test_dropout_rate():
    cam = make_camera(dropout_probability=0.3, rng=np.random.default_rng(1))
    n_frames = 6000
    n = sum(len(cam.poll(i / 60.0, [0, 0, 2.0], np.eye(3), [0, 0, 0])) for i in range(n_frames))
    # Binomial std of the kept fraction is sqrt(0.21 / 6000) = 0.006; allow 4 sigma.
    assert_allclose(n / n_frames, 0.7, atol=0.024)


def test_several_features_in_one_poll():
    cam = make_camera()
    M = np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 0.0], [0.0, 0.0, 5.0]])  # last is behind
    meas = cam.poll(0.0, [0.0, 0.0, 2.0], np.eye(3), M)
    assert [m.feature_index for m in meas] == [0, 1]
    for m in meas:
        assert_allclose(cam.measurement_to_world(m)[0], M[m.feature_index], atol=1e-12)


# --------------------------------------------------------------------- noise model
def test_noise_sample_covariance_matches_model():
    sigma_px = 1.0
    cam = make_camera(pixel_noise_px=sigma_px, rng=np.random.default_rng(42))
    k = cam.intrinsics
    p_WB = np.array([0.0, 0.0, 2.05])
    M_W = np.array([0.6, 0.3, 0.0])  # off-axis, so lateral and depth errors couple
    M_S = cam.to_camera_frame(p_WB, np.eye(3), M_W)
    uv_true, Z, _ = cam.project(p_WB, np.eye(3), M_W)
    n = 20000
    samples = np.array([cam.poll(i / 60.0, p_WB, np.eye(3), M_W)[0].position_S for i in range(n)])
    model = cam.measurement_covariance_S(Z, uv_true)
    assert_allclose(model[2, 2], (Z**2 * sigma_px / (k.fx * 0.1)) ** 2, rtol=1e-12)
    sample = np.cov(samples.T)
    # Std error of a sample variance is sqrt(2/n) = 1 %; allow 5 %.
    assert_allclose(np.diag(sample), np.diag(model), rtol=0.05)
    corr = lambda c: c / np.sqrt(np.outer(np.diag(c), np.diag(c)))  # noqa: E731
    # Std error of a correlation coefficient is <= 1/sqrt(n) = 0.007; allow 0.035.
    assert_allclose(corr(sample), corr(model), atol=0.035)
    # Back-projection at the noisy depth is unbiased: E[x_n' Z'] = x_n Z.
    std = np.sqrt(np.diag(model) / n)
    assert np.all(np.abs(samples.mean(axis=0) - M_S) < 4.0 * std)


# --------------------------------------------------------------------- predictor
def simulate_tracking(truth, predictor, *, t_end, h=2.0, noise=0.5, latency=0.05, seed=0, on_step=None):
    """Camera at 60 Hz over a hovering vehicle feeding ``predictor``; 200 Hz control clock."""
    cam = make_camera(rate_hz=60.0, latency_s=latency, pixel_noise_px=noise, rng=np.random.default_rng(seed))
    p_WB = np.array([0.0, 0.0, h])
    dt = 1.0 / 200.0
    for i in range(int(round(t_end / dt)) + 1):
        t = i * dt
        for m in cam.poll(t, p_WB, np.eye(3), truth(t)[:3]):
            predictor.update(m.capture_time, *cam.measurement_to_world(m))
        if on_step is not None:
            on_step(i, t)
    return predictor


M0 = np.array([-0.3, 0.1, 0.0])
V0 = np.array([0.3, -0.1, 0.05])


def cv_truth(t):
    t = np.asarray(t, dtype=float)
    return np.concatenate([M0 + V0 * t[..., None], np.broadcast_to(V0, t.shape + (3,))], axis=-1)


def test_predictor_tracks_constant_velocity_with_latency_and_noise():
    f = simulate_tracking(cv_truth, FeaturePredictor(MotionModel.CONSTANT_VELOCITY, 0.01), t_end=2.0)
    assert f.fused_count == 118 and f.rejected_count == 0  # captures k/60 <= 1.95 s
    pred = f.predict([2.5])[0]
    err = pred - cv_truth(2.5)
    # Depth noise at Z = 2 m is 7 cm per frame (lateral: 4 mm); 0.5 s ahead the
    # error is dominated by z. Over 29 other seeds the worst was 0.08 m, 0.06 m/s.
    assert np.linalg.norm(err[:3]) < 0.10  # m
    assert np.linalg.norm(err[0:2]) < 0.05  # m, horizontal (worst seen: 0.034)
    assert np.linalg.norm(err[3:]) < 0.10  # m/s
    sd = np.sqrt(np.diag(f.covariance_at(2.5)))
    assert np.all(np.abs(err) < 3.0 * sd)


def test_predictor_covariance_is_consistent_nees():
    # NEES of the 6-dof state at t = 2 s over independent runs. The truth has no
    # process noise, so a small q is the matched model. chi2(6) has mean 6 and
    # the mean of 6 runs has std 1.4. Two effects push it off 6: q > 0 makes
    # the filter conservative (lower), and the depth-dependent covariance,
    # evaluated at the measured depth, weights near readings more (about -1 cm
    # of z bias at 2 m, higher). Eight other seed groups gave 3.0 to 6.7.
    nees = []
    inside = []

    for seed in range(6):
        f = FeaturePredictor(MotionModel.CONSTANT_VELOCITY, 1e-4)
        record = []

        def on_step(i, t, f=f, record=record):
            if t > 0.5 and i % 10 == 0:
                e = f.predict([t])[0] - cv_truth(t)
                record.append(np.abs(e) < 3.0 * np.sqrt(np.diag(f.covariance_at(t))))

        simulate_tracking(cv_truth, f, t_end=2.0, seed=seed, on_step=on_step)
        e = f.predict([2.0])[0] - cv_truth(2.0)
        nees.append(e @ np.linalg.solve(f.covariance_at(2.0), e))
        inside.append(np.mean(record))
    assert 2.0 < np.mean(nees) < 10.0
    # Per component, errors lie within 3 sigma at >= 95 % of the checked steps.
    assert np.min(inside) >= 0.95


def test_covariance_grows_without_measurements():
    f = simulate_tracking(cv_truth, FeaturePredictor(MotionModel.CONSTANT_VELOCITY, 0.01), t_end=1.0)
    t0 = f.time
    ts = t0 + np.linspace(0.0, 1.0, 101)
    var = np.array([np.diag(f.covariance_at(t)) for t in ts])
    assert np.all(np.diff(var, axis=0) > 0.0)  # every position and velocity variance
    # The mean keeps extrapolating at constant velocity.
    pred = f.predict(ts)
    assert_allclose(pred[:, :3], pred[0, :3] + (ts - t0)[:, None] * pred[0, 3:], atol=1e-12)
    assert f.time == t0  # queries do not change the filter


@pytest.mark.parametrize(
    ("model", "q", "rms_tol", "max_tol"),
    [
        # CV cannot represent the 2 m/s^2 centripetal acceleration: even with
        # perfect data its 0.3 s extrapolation misses by ~0.13 m.
        (MotionModel.CONSTANT_VELOCITY, 1.0, 0.20, 0.35),
        (MotionModel.CONSTANT_ACCELERATION, 2.0, 0.12, 0.25),
    ],
)
def test_predictor_on_circle_has_bounded_horizon_error(model, q, rms_tol, max_tol):
    circle = CircleMotion([0.0, 0.0, 0.0], radius=0.5, speed_mps=1.0)  # a = 2 m/s^2
    f = FeaturePredictor(model, q)
    horizon_t = 0.015 * np.arange(21)  # N = 20 nodes over 0.3 s
    errors = []

    def on_step(i, t):
        if t >= 1.0 and i % 4 == 0:
            pred = f.predict_horizon(t, 0.015, 20)
            errors.append(np.linalg.norm(pred[:, :3] - circle.state(t + horizon_t)[:, :3], axis=1))

    simulate_tracking(circle.state, f, t_end=3.0, h=1.0, on_step=on_step)
    errors = np.array(errors)
    assert np.sqrt(np.mean(errors[:, -1] ** 2)) < rms_tol  # m, at the horizon end
    assert errors.max() < max_tol  # m, anywhere on the horizon


def test_constant_acceleration_beats_constant_velocity_on_circle_noise_free():
    circle = CircleMotion([0.0, 0.0, 0.0], radius=0.5, speed_mps=1.0)
    worst = {}
    for model in MotionModel:
        f = FeaturePredictor(model, 2.0)
        errs = []

        def on_step(i, t, f=f, errs=errs):
            if t >= 1.0 and i % 4 == 0:
                pred = f.predict_horizon(t, 0.015, 20)
                errs.append(
                    np.max(np.linalg.norm(pred[:, :3] - circle.state(t + 0.015 * np.arange(21))[:, :3], axis=1))
                )

        simulate_tracking(circle.state, f, t_end=2.0, h=1.0, noise=0.0, on_step=on_step)
        worst[model] = max(errs)
    # Pure extrapolation + 50 ms latency: CV ~0.13 m, CA ~0.04 m (jerk v w^2 = 4 m/s^3).
    assert worst[MotionModel.CONSTANT_VELOCITY] < 0.15
    assert worst[MotionModel.CONSTANT_ACCELERATION] < 0.05


def test_out_of_order_measurement_is_fused_at_capture_time():
    rng = np.random.default_rng(3)
    times = np.arange(20) / 60.0
    zs = cv_truth(times)[:, :3] + 0.01 * rng.standard_normal((20, 3))
    R = 1e-4 * np.eye(3)
    ordered = FeaturePredictor(MotionModel.CONSTANT_ACCELERATION, 1.0)
    for t, z in zip(times, zs):
        ordered.update(t, z, R)
    shuffled = FeaturePredictor(MotionModel.CONSTANT_ACCELERATION, 1.0)
    order = [0, 1, 2, 5, 3, 4, 6, 9, 7, 8] + list(range(10, 20))
    order[12], order[15] = order[15], order[12]
    for j in order:
        assert shuffled.update(times[j], zs[j], R)
    assert shuffled.reordered_count == 7  # 3, 4, 7, 8, 13, 14, 12
    assert shuffled.time == ordered.time
    assert_allclose(shuffled.state, ordered.state, rtol=1e-9, atol=1e-12)
    assert_allclose(shuffled.covariance_at(0.5), ordered.covariance_at(0.5), rtol=1e-9, atol=1e-15)


def test_too_old_measurement_is_rejected_and_counted():
    f = FeaturePredictor(history_length=4)
    for j in range(10):
        f.update(j * 0.1, [0.1 * j, 0.0, 0.0], 1e-4 * np.eye(3))
    before = f.state
    assert not f.update(0.25, [0.0, 0.0, 0.0], 1e-4 * np.eye(3))  # older than the 4 kept
    assert f.rejected_count == 1
    assert_allclose(f.state, before, atol=0.0)
    assert f.update(0.75, [0.75, 0.0, 0.0], 1e-4 * np.eye(3))  # inside the history
    assert f.reordered_count == 1


def test_predictor_api_shapes_and_errors():
    f = FeaturePredictor(MotionModel.CONSTANT_ACCELERATION, 1.0)
    with pytest.raises(PredictorNotInitializedError):
        f.predict([0.0])
    f.initialize(1.0, [1.0, 2.0, 3.0], 0.01 * np.eye(3), velocity=[0.5, 0.0, 0.0])
    out = f.predict_horizon(1.0, 0.05, 20)
    assert out.shape == (21, 6) and f.covariance_at(2.0).shape == (9, 9)
    assert_allclose(out[-1], [1.5, 2.0, 3.0, 0.5, 0.0, 0.0], atol=1e-12)
    with pytest.raises(PredictorConfigError, match="process_noise"):
        FeaturePredictor(process_noise=0.0)
    with pytest.raises(PredictorConfigError, match="model"):
        FeaturePredictor("constant_velocity")  # type: ignore[arg-type]
    with pytest.raises(PredictorConfigError, match="cov_W"):
        f.update(1.1, [0.0, 0.0, 0.0], -np.eye(3))


# --------------------------------------------------------------------- loop helpers
def test_capture_due_says_exactly_when_poll_captures():
    """Over polls at 200 Hz of a 60 Hz camera, including times an ulp before each k / 60."""
    cam = make_camera(rate_hz=60.0, latency_s=0.0, pixel_noise_px=0.0)
    times = sorted({*(k / 200.0 for k in range(200)), *(np.nextafter(k / 60.0, -1.0) for k in range(1, 60))})
    captures = 0
    for t in times:
        due = cam.capture_due(t)
        # The marker below the camera is in view and the latency is 0: a capture is delivered at once.
        delivered = cam.poll(t, np.array([0.0, 0.0, 1.5]), np.eye(3), np.zeros(3))
        assert due == (len(delivered) == 1), t
        captures += due
    assert captures == 60  # one frame per capture instant in [0, 1) s


def test_predict_into_a_strided_view_equals_a_new_array():
    f = FeaturePredictor(MotionModel.CONSTANT_ACCELERATION, 10.0)
    f.initialize(0.0, [0.1, -0.2, 0.3], 0.01 * np.eye(3), velocity=[1.0, 0.5, -0.2])
    f.update(0.02, [0.12, -0.19, 0.29], 1e-4 * np.eye(3))
    nodes = 0.03 + 0.025 * np.arange(21)
    horizon = np.full((21, 2, 6), np.nan)
    got = f.predict(nodes, out=horizon[:, 1, :])
    assert np.shares_memory(got, horizon)
    np.testing.assert_array_equal(horizon[:, 1, :], f.predict(nodes))
    assert np.isnan(horizon[:, 0, :]).all()  # the other feature's slot is untouched
    for bad in (np.empty((20, 6)), np.empty((21, 6), dtype=np.float32), [[0.0] * 6] * 21):
        with pytest.raises(PredictorConfigError, match="out must be a float64 array of shape"):
            f.predict(nodes, out=bad)
