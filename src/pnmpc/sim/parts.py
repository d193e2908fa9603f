"""The parts :func:`pnmpc.sim.simulate` is assembled from, and the factories that build them.

The closed loop needs two things from the outside world, each behind a small
protocol so that the loop does not care which implementation it runs:

* a :class:`PlantProtocol`: the vehicle.  ``reset`` it, ``step`` it with motor
  torques held for one control period, read its state (``body``,
  ``true_state``, ``measured_state``).  Implementations: the built-in CasADi
  plant (:class:`pnmpc.sim.plant.Plant`, ``plant.engine: builtin``) and the
  MuJoCo plant (:class:`pnmpc.sim.mujoco_plant.MujocoPlant`, ``plant.engine:
  mujoco``).
* a :class:`FeatureSource`: the camera and what turns its images into
  feature positions.  ``poll`` it at time ``t`` with the true body state and
  true feature states; it returns the measurements delivered by then, each in
  W with its capture time and covariance.  Implementations: the pinhole camera
  (:class:`PinholeSource`, ``camera.model: pinhole``) and the rendered camera
  with AprilTag detection (:class:`pnmpc.perception.rendered.RenderedSource`,
  ``camera.model: rendered``).

A source may log a few columns of its own per control step
(:attr:`FeatureSource.log_columns`, appended to ``log.csv``; NaN on steps
without a frame).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from ..errors import ScenarioError
from ..perception import CameraIntrinsics, VirtualCamera
from ..platform import Platform, rotation_zyx
from .plant import Plant, PlantStep

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = [
    "CameraModel",
    "FeatureMeasurement",
    "FeatureSource",
    "PinholeSource",
    "PlantEngine",
    "PlantProtocol",
    "make_feature_source",
    "make_plant",
]


class PlantEngine(enum.Enum):
    """Which physics integrates the vehicle (``plant.engine``)."""

    BUILTIN = "builtin"  # the controller's own CasADi model, RK4 (pnmpc.sim.plant)
    MUJOCO = "mujoco"  # an independent rigid-body engine (pnmpc.sim.mujoco_plant)


class CameraModel(enum.Enum):
    """How features are measured (``camera.model``)."""

    PINHOLE = "pinhole"  # project the true marker position and add noise
    RENDERED = "rendered"  # render the onboard image (MuJoCo) and detect the AprilTag in it


@dataclass(frozen=True, eq=False)
class FeatureMeasurement:
    """One measured feature position, expressed in W.

    Attributes
    ----------
    feature_index : int
        Which feature (0-based).
    capture_time : float
        Time of the exposure, s (the predictor fuses it at this time).
    position_W : ndarray (3,)
        Measured position in W, m.
    covariance_W : ndarray (3, 3)
        Its covariance in W, m^2.
    """

    feature_index: int
    capture_time: float
    position_W: np.ndarray
    covariance_W: np.ndarray


@runtime_checkable
class PlantProtocol(Protocol):
    """The vehicle the closed loop flies (motor torques in, state out)."""

    substep_s: float  # physics step, s
    true_platform: Platform  # the platform with the plant's mismatch applied (the platform itself when nominal)

    @property
    def t(self) -> float:
        """Plant time, s."""
        ...

    @property
    def body(self) -> np.ndarray:
        """True ``[p, v, eta, omega]`` (12,), ``docs/formats.md`` frames."""
        ...

    def reset(
        self,
        position: Sequence[float] = ...,
        *,
        velocity: Sequence[float] = ...,
        attitude: Sequence[float] = ...,
        angular_rate: Sequence[float] = ...,
        rotor_speeds: Sequence[float] | None = None,
        t: float = 0.0,
    ) -> None:
        """Set the state; the rotor speeds default to those of the hover forces."""
        ...

    def step(self, torque: np.ndarray) -> PlantStep:
        """Hold ``torque`` (n,), N m (saturated first), for one control period."""
        ...

    def true_state(self) -> np.ndarray:
        """``[p, v, eta, omega, gamma]`` (12 + n,), no noise."""
        ...

    def measured_state(self) -> np.ndarray:
        """Like :meth:`true_state`, with the state-estimate noise added."""
        ...


@runtime_checkable
class FeatureSource(Protocol):
    """The camera and its feature extraction, polled every control step."""

    log_columns: tuple[str, ...]  # extra log.csv columns this source fills (may be empty)

    def poll(self, t: float, body: np.ndarray, features: np.ndarray) -> list[FeatureMeasurement]:
        """Advance to time ``t``; return the measurements delivered by then, oldest first.

        Parameters
        ----------
        t : float
            Current time, s (non-decreasing).
        body : ndarray (12,)
            True ``[p, v, eta, omega]`` at ``t``.
        features : ndarray (P, 6)
            True ``[M_j, M_j_dot]`` in W at ``t``.
        """
        ...

    def log_values(self) -> np.ndarray:
        """Values of :attr:`log_columns` for the last poll (NaN where no frame was taken)."""
        ...


_NO_VALUES = np.zeros(0)
_NO_VALUES.setflags(write=False)
_UNUSED_ATTITUDE = np.full((3, 3), np.nan)  # NaN: a use at a step without a capture would show
_UNUSED_ATTITUDE.setflags(write=False)


class PinholeSource:
    """The pinhole :class:`~pnmpc.perception.VirtualCamera` as a :class:`FeatureSource`.

    Parameters
    ----------
    camera : VirtualCamera
        The camera polled (kept as :attr:`camera`; its capture clock advances with each poll).
    """

    log_columns: tuple[str, ...] = ()

    def __init__(self, camera: VirtualCamera) -> None:
        self.camera = camera

    def poll(self, t: float, body: np.ndarray, features: np.ndarray) -> list[FeatureMeasurement]:
        """Advance the camera to ``t``; return the measurements delivered by then, in W, oldest first.

        Parameters
        ----------
        t : float
            Current time, s; must not decrease between calls (:class:`~pnmpc.errors.CameraTimeError`).
        body : ndarray, shape (12,)
            True ``[p, v, eta, omega]`` at ``t`` (m, m/s, rad, rad/s); only ``p`` and ``eta`` are used.
        features : ndarray, shape (P, 6)
            True ``[M_j, M_j_dot]`` in W at ``t`` (m, m/s); only the positions are used.
        """
        # The attitude is used only at a capture (a delivered measurement carries its own pose).
        R = rotation_zyx(*body[6:9]) if self.camera.capture_due(t) else _UNUSED_ATTITUDE
        out = []
        for m in self.camera.poll(t, body[0:3], R, features[:, 0:3]):
            M_W, cov_W = self.camera.measurement_to_world(m)
            out.append(FeatureMeasurement(m.feature_index, m.capture_time, M_W, cov_W))
        return out

    def log_values(self) -> np.ndarray:
        return _NO_VALUES


def sensor_intrinsics(scenario: Scenario) -> CameraIntrinsics:
    """The platform's camera intrinsics (or ones whose view fits the FoV cone)."""
    s = scenario.platform.sensor
    return s.intrinsics if s.intrinsics is not None else CameraIntrinsics.from_fov(s.fov_half_angle)


def rendered_intrinsics(scenario: Scenario) -> CameraIntrinsics:
    """The sensor's intrinsics scaled by ``camera.render_scale`` (the rendered image).

    Pixel centres sit at integers (OpenCV), so the principal point scales
    about the image corner ``(-1/2, -1/2)``.
    """
    k, s = sensor_intrinsics(scenario), scenario.camera.render_scale
    if s == 1.0:
        return k
    return CameraIntrinsics(
        width=max(1, round(k.width * s)),
        height=max(1, round(k.height * s)),
        fx=k.fx * s,
        fy=k.fy * s,
        cx=(k.cx + 0.5) * s - 0.5,
        cy=(k.cy + 0.5) * s - 0.5,
    )


def pinhole_camera(scenario: Scenario, rng: np.random.Generator) -> VirtualCamera:
    """The scenario's pinhole camera."""
    s = scenario.platform.sensor
    c = scenario.camera
    return VirtualCamera(
        sensor_intrinsics(scenario),
        s.rotation,
        s.position,
        rate_hz=c.rate_hz,
        latency_s=c.latency_s,
        pixel_noise_px=c.pixel_noise,
        dropout_probability=c.dropout,
        tag_size_m=c.tag_size_m,
        rng=rng,
    )


def make_plant(scenario: Scenario, rng: np.random.Generator) -> PlantProtocol:
    """The scenario's plant (``plant.engine``), reset to the initial state."""
    cfg = scenario.plant
    if cfg.engine is PlantEngine.MUJOCO:
        from .mujoco_plant import MujocoPlant  # lazy: needs the [mujoco] extra

        plant: PlantProtocol = MujocoPlant.from_scenario(scenario, rng=rng)
    else:
        plant = Plant(
            scenario.platform,
            scenario.control_period_s,
            substep_s=cfg.substep_s,
            disturbances=cfg.disturbances,
            rng=rng,
        )
    body0 = scenario.initial_body_state()
    plant.reset(body0[0:3], velocity=body0[3:6], attitude=body0[6:9], angular_rate=body0[9:12])
    return plant


def make_feature_source(scenario: Scenario, plant: PlantProtocol, rng: np.random.Generator) -> FeatureSource:
    """The scenario's feature source (``camera.model``)."""
    if scenario.camera.model is CameraModel.RENDERED:
        if scenario.plant.engine is not PlantEngine.MUJOCO:
            raise ScenarioError(
                f"{scenario.source}: key 'camera.model': rendered needs plant.engine: mujoco "
                f"(the images come from its scene; --engine mujoco)"
            )
        # lazy: needs the [mujoco] extra
        from ..perception.rendered import RenderedSource

        return RenderedSource.from_scenario(scenario, plant, rng=rng)
    return PinholeSource(pinhole_camera(scenario, rng))
