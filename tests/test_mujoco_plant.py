"""The MuJoCo plant (plant.engine: mujoco) against the built-in one, and its own physics."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

if importlib.util.find_spec("mujoco") is None:  # not importorskip: mujoco must be imported after MUJOCO_GL is set
    pytest.skip("the [mujoco] extra is not installed", allow_module_level=True)

from pnmpc import Platform
from pnmpc.sim.mujoco_plant import MujocoPlant
from pnmpc.sim.plant import Gust, Plant, PlantDisturbances

TC = 0.005  # s, control period


def _hover_torque(platform):
    w = platform.speed_from_thrust(platform.hover_thrusts())
    return platform.drag_coefficients * w**2


def _torque_sequence(platform, steps):
    """Hover torques with a different +-5 % sine on each motor (1, 2, ... Hz): every axis moves."""
    tau_h = _hover_torque(platform)
    n = platform.n_rotors
    return [tau_h * (1.0 + 0.05 * np.sin(2 * np.pi * k * TC * np.arange(1, n + 1))) for k in range(steps)]


@pytest.mark.parametrize("name", ["quad_x", "hex_tilted"])
def test_both_engines_agree_on_a_torque_sequence_from_hover(name):
    """Same torques for 1 s from hover: the two engines' trajectories agree within 1 mm and 1 mrad.

    The sequence moves the vehicle by decimetres and tilts it by up to 15 deg, so a wrong axis,
    spin sign, reaction moment or inertia would show far above the tolerance (the two integrate
    the same equations with RK4 at 1 kHz; they differ by ~1e-6 here).
    """
    platform = Platform.preset(name)
    builtin, mj = Plant(platform, TC), MujocoPlant(platform, TC)
    for p in (builtin, mj):
        p.reset((0.0, 0.0, 1.5))
    travel = 0.0
    for tau in _torque_sequence(platform, 200):
        builtin.step(tau)
        mj.step(tau)
        travel = max(travel, float(np.linalg.norm(builtin.body[0:3] - [0, 0, 1.5])))
    a, b = builtin.body, mj.body
    assert travel > 0.1  # the sequence does move it
    assert np.linalg.norm(a[0:3] - b[0:3]) < 1e-3
    assert np.linalg.norm(a[3:6] - b[3:6]) < 1e-3
    assert np.max(np.abs(a[6:9] - b[6:9])) < 1e-3
    assert np.max(np.abs(a[9:12] - b[9:12])) < 1e-3
    np.testing.assert_allclose(mj.rotor_speeds, builtin.rotor_speeds, rtol=1e-9)


def test_tilted_hexarotor_pushes_sideways_at_level_attitude():
    """hex_tilted (rank G = 6): thrusts for weight + 2 N along y_B and no moment accelerate it at 2/m
    m/s^2 sideways while it stays level, in MuJoCo too."""
    hexa = Platform.preset("hex_tilted")
    G = hexa.allocation_matrix()
    assert np.linalg.matrix_rank(G) == 6
    lateral = 2.0  # N
    wrench = np.array([0.0, lateral, hexa.mass * hexa.gravity, 0.0, 0.0, 0.0])
    gamma = np.linalg.solve(G, wrench)
    lo, hi = hexa.thrust_bounds
    assert np.all(gamma > lo) and np.all(gamma < hi)
    w = np.sqrt(gamma / hexa.thrust_coefficients)
    tau = hexa.drag_coefficients * w**2  # steady: the speeds hold
    plant = MujocoPlant(hexa, TC)
    plant.reset((0.0, 0.0, 2.0), rotor_speeds=w)
    T = 0.5
    for _ in range(int(round(T / TC))):
        plant.step(tau)
    body = plant.body
    expected_y = 0.5 * lateral / hexa.mass * T**2  # 0.0625 m
    assert body[1] == pytest.approx(expected_y, rel=0.01)
    assert abs(body[0]) < 1e-4 and abs(body[2] - 2.0) < 1e-4
    assert np.max(np.abs(body[6:9])) < 1e-4  # level: no tilt was needed


def test_landed_start_rests_on_the_ground():
    """Standing on its feet with the motors at idle, the vehicle stays put (contact holds its weight)."""
    quad = Platform.preset("quad_x")
    plant = MujocoPlant(quad, TC)
    z0 = plant.resting_height
    w_idle = np.full(quad.n_rotors, quad.speed_bounds[0][0])
    plant.reset((0.3, -0.2, z0), rotor_speeds=w_idle)
    idle = quad.drag_coefficients * w_idle**2
    for _ in range(200):
        plant.step(idle)
    body = plant.body
    assert body[2] == pytest.approx(z0, abs=3e-3)  # a few mm of soft-contact penetration
    assert np.linalg.norm(body[0:2] - [0.3, -0.2]) < 1e-3
    assert np.linalg.norm(body[3:6]) < 1e-2 and np.max(np.abs(body[6:9])) < 1e-2
    # and it lifts off with full torque
    for _ in range(100):
        plant.step(np.full(quad.n_rotors, quad.torque_bounds[1][0]))
    assert plant.body[2] > z0 + 0.1


def test_mismatch_and_gust_apply_to_the_mujoco_plant():
    """20 % heavier, other inertia, c_f -10 %, c_tau +10 %, J_r +30 %, drag, rotor gyroscopics and a 3 N
    gust along x: same response in both engines (within 1 mm over 0.5 s)."""
    quad = Platform.preset("quad_x")
    dist = PlantDisturbances(
        mass_scale=1.2,
        inertia_scale=(1.1, 0.9, 1.0),
        linear_drag=(0.2, 0.2, 0.1),
        thrust_coefficient_scale=0.9,
        drag_coefficient_scale=1.1,
        rotor_inertia_scale=1.3,
        rotor_inertia_effects=True,
        gust=Gust(0.1, 0.2, (3.0, 0.0, 0.0)),
    )
    builtin, mj = Plant(quad, TC, disturbances=dist), MujocoPlant(quad, TC, disturbances=dist)
    assert mj.model.body_mass[mj._body_id] == pytest.approx(1.2 * quad.mass)
    np.testing.assert_allclose(builtin.thrusts, quad.hover_thrusts())  # the nominal hover forces at the start
    np.testing.assert_allclose(mj.thrusts, quad.hover_thrusts())
    np.testing.assert_allclose(mj.rotor_speeds, quad.speed_from_thrust(quad.hover_thrusts()) / np.sqrt(0.9))
    for p in (builtin, mj):
        p.reset((0.0, 0.0, 1.5))
    for tau in _torque_sequence(quad, 100):
        builtin.step(tau)
        mj.step(tau)
    a, b = builtin.body, mj.body
    assert abs(a[2] - 1.5) > 0.05  # the extra mass shows
    assert a[0] > 0.02  # the gust shows
    assert np.linalg.norm(a[0:3] - b[0:3]) < 1e-3
    assert np.max(np.abs(a[6:12] - b[6:12])) < 2e-3


def test_cli_simulate_engine_mujoco(capsys, tmp_path):
    """`pnmpc simulate ... --engine mujoco` flies on MuJoCo (0.5 s of increasing-speed, pinhole camera)."""
    import json

    from pnmpc.cli import main

    code = main(
        ["simulate", "increasing-speed", "--engine", "mujoco", "--duration", "0.5", "--quiet", "--out", str(tmp_path)]
    )
    capsys.readouterr()
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["plant_engine"] == "mujoco" and summary["camera_model"] == "pinhole"
    assert summary["status"] == "completed" and summary["min_c_beta"] > 0.95


def test_rendered_camera_needs_the_mujoco_engine(tmp_path):
    """camera.model: rendered with the built-in engine is refused, naming the key."""
    from pnmpc.errors import ScenarioError
    from pnmpc.sim import Scenario

    spec = {
        "name": "r",
        "platform": "quad_x",
        "duration_s": 1.0,
        "control_rate_hz": 200,
        "camera": {"model": "rendered"},
        "features": [{"motion": "static", "position": [0, 0, 0]}],
        "reference": {"type": "hover", "position": [0, 0, 1.5]},
    }
    with pytest.raises(ScenarioError, match=r"camera.model.*plant.engine: mujoco"):
        Scenario.from_dict(spec)
    spec["plant"] = {"engine": "mujoco"}
    sc = Scenario.from_dict(spec)
    assert sc.plant.engine.value == "mujoco" and sc.camera.model.value == "rendered"
    spec["plant"] = {"engine": "bullet"}
    with pytest.raises(ScenarioError, match=r"plant.engine.*builtin, mujoco"):
        Scenario.from_dict(spec)


def test_closed_loop_takes_off_from_the_ground():
    """Landed start (standing on its feet) under the hover point: the NMPC lifts it to 1.5 m and holds it.

    circle-hover's controller with a static marker below; 2.5 s. The ground holds the vehicle (never
    below its resting height by more than a few mm) and it ends within 5 cm of the hover point.
    """
    import dataclasses

    from pnmpc.sim import Scenario, StaticMotion, simulate
    from pnmpc.sim.mjcf import feet_height
    from pnmpc.sim.parts import PlantEngine
    from pnmpc.sim.scenario import InitialState

    base = Scenario.load("circle-hover").with_overrides(duration=2.5)
    z0 = feet_height(base.platform)
    sc = dataclasses.replace(
        base,
        features=(StaticMotion((0.0, 0.0, 0.0)),),
        plant=dataclasses.replace(base.plant, engine=PlantEngine.MUJOCO),
        initial=InitialState(position=(0.0, 0.0, z0)),
    )
    run = simulate(sc, progress=False, plots=False)
    assert run.summary["status"] == "completed"
    z = run.log["pz"]
    assert z[0] == pytest.approx(z0, abs=1e-3)
    assert z.min() > z0 - 5e-3
    end = np.array([run.log[c][-1] for c in ("px", "py", "pz")])
    assert np.linalg.norm(end - [0.0, 0.0, 1.5]) < 0.05
