"""The seam of the closed loop: simulate() takes a plant and a feature source through small protocols."""

from __future__ import annotations

import dataclasses

import numpy as np

from pnmpc.sim import Scenario, simulate
from pnmpc.sim.parts import (
    FeatureSource,
    PinholeSource,
    PlantProtocol,
    make_feature_source,
    make_plant,
)
from pnmpc.sim.plant import Plant


class _BlindSource:
    """A camera that never sees anything."""

    log_columns: tuple[str, ...] = ()

    def __init__(self):
        self.polls = []

    def poll(self, t, body, features):
        self.polls.append(t)
        return []

    def log_values(self):
        return np.zeros(0)


def _short():
    return dataclasses.replace(Scenario.load("increasing-speed"), duration_s=0.3)


def test_the_builtin_parts_satisfy_the_protocols():
    sc = _short()
    rng = np.random.default_rng(0)
    plant = make_plant(sc, rng)
    source = make_feature_source(sc, plant, rng)
    assert isinstance(plant, Plant) and isinstance(plant, PlantProtocol)
    assert isinstance(source, PinholeSource) and isinstance(source, FeatureSource)
    np.testing.assert_array_equal(plant.body, sc.initial_body_state())
    assert isinstance(_BlindSource(), FeatureSource)


def test_parts_given_explicitly_run_the_same_loop_bit_for_bit():
    """The default parts, built by the caller with the loop's own seeds, give the same log exactly."""
    sc = _short()
    a = simulate(sc, progress=False, plots=False, seed=3)
    cam_seq, plant_seq = np.random.SeedSequence(3).spawn(2)
    sc3 = sc.with_overrides(seed=3)
    plant = make_plant(sc3, np.random.default_rng(plant_seq))
    source = make_feature_source(sc3, plant, np.random.default_rng(cam_seq))
    b = simulate(sc3, progress=False, plots=False, plant=plant, source=source)
    for key, col in a.log.items():
        if key.endswith("_ms"):
            continue
        np.testing.assert_array_equal(col, b.log[key], err_msg=key)


def test_a_custom_source_is_polled_every_step_and_its_silence_is_a_dropout():
    sc = _short()
    blind = _BlindSource()
    run = simulate(sc, progress=False, plots=False, source=blind)
    K = sc.n_steps
    assert len(blind.polls) == K and blind.polls[1] == sc.control_period_s
    assert np.all(run.log["n_meas"] == 0)
    np.testing.assert_allclose(run.log["meas_age1"], run.log["t"])  # never measured since t = 0
    assert run.summary["camera_measurements"] == 0


def test_logged_rotor_speeds_are_the_plants_under_a_thrust_coefficient_mismatch():
    """The log's speed columns are the plant's rotor speeds, also when its c_f is 20 % off the model's."""
    from pnmpc.sim.plant import PlantDisturbances

    sc = _short()
    sc = dataclasses.replace(
        sc, plant=dataclasses.replace(sc.plant, disturbances=PlantDisturbances(thrust_coefficient_scale=1.2))
    )
    plant = make_plant(sc, np.random.default_rng(0))
    seen = []
    true_state = plant.true_state

    def spy():  # the loop reads the true state once a step, at the time of the row it logs
        seen.append(plant.rotor_speeds.copy())
        return true_state()

    plant.true_state = spy
    run = simulate(sc, progress=False, plots=False, plant=plant)
    n = sc.platform.n_rotors
    logged = np.column_stack([run.log[f"speed{i + 1}"] for i in range(n)])
    np.testing.assert_allclose(logged, np.array(seen), rtol=1e-12)
    model_cf = np.column_stack([run.log[f"f{i + 1}"] for i in range(n)]) / sc.platform.thrust_coefficients
    assert np.all(np.abs(logged - np.sqrt(model_cf)) > 1.0)  # rad/s: the model's c_f would be visibly wrong


def test_pinhole_source_equals_the_camera_fed_the_true_attitude_at_every_step():
    """The source skips the attitude matrix at steps without a capture; the measurements must not change."""
    from pnmpc.perception import CameraIntrinsics, VirtualCamera
    from pnmpc.platform_parts import rotation_zyx

    def camera():
        return VirtualCamera(
            CameraIntrinsics.from_fov(0.7),
            np.diag([1.0, -1.0, -1.0]),
            np.zeros(3),
            rate_hz=60.0,
            latency_s=0.01,
            pixel_noise_px=0.5,
            rng=np.random.default_rng(3),
        )

    source, reference = PinholeSource(camera()), camera()
    features = np.array([[0.1, -0.05, 0.0, 0.0, 0.0, 0.0], [-0.2, 0.1, 0.0, 0.0, 0.0, 0.0]])
    got = want = 0
    for k in range(200):
        t = k / 200.0
        body = np.zeros(12)
        body[0:3] = [0.05 * np.sin(t), 0.0, 1.5]
        body[6:9] = [0.1 * np.sin(3 * t), -0.05 * np.cos(2 * t), 0.3 * t]
        mine = source.poll(t, body, features)
        theirs = reference.poll(t, body[0:3], rotation_zyx(*body[6:9]), features[:, 0:3])
        assert len(mine) == len(theirs)
        for m, r in zip(mine, theirs):
            M_W, cov_W = reference.measurement_to_world(r)
            assert (m.feature_index, m.capture_time) == (r.feature_index, r.capture_time)
            np.testing.assert_array_equal(m.position_W, M_W)
            np.testing.assert_array_equal(m.covariance_W, cov_W)
        got, want = got + len(mine), want + len(theirs)
    assert got == want > 100  # two features seen in most of the 60 frames a second
