"""The sections of a scenario file as frozen records, each field declared with its range once.

Every field of these records is declared with :func:`pnmpc._fields.quantity`,
:func:`~pnmpc._fields.choice` or :func:`~pnmpc._fields.flag`, and checked by
:func:`pnmpc._fields.check_fields` when the record is built, from Python or
from a file: ``CameraConfig(rate_hz=0)`` and ``camera: {rate_hz: 0}`` are
refused with the same range and unit.  A field is a key of its section in the
file (:mod:`pnmpc.sim._scenario_parser` reads the keys from the records), so a
new key is one line here, e.g. ``model: CameraModel = choice(CameraModel, default=CameraModel.PINHOLE)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._fields import check_fields, choice, flag, not_a_key, quantity, record, record_error
from ..errors import ControllerArgumentError, ScenarioError
from ..options import (
    DEFAULT_COMPILE_FLAGS,
    CBetaWeightLaw,
    CostWeights,
    FormulationOptions,
    FovConstraint,
    InputBounds,
    InputVariable,
    NLPSolver,
    NMPCOptions,
    QPSolver,
)
from ..perception import MotionModel
from .parts import CameraModel, PlantEngine
from .plant import DEFAULT_SUBSTEP_S, PlantDisturbances
from .reference import (
    FollowCentroidReference,
    FollowFeatureReference,
    HoverReference,
    ReferenceType,
)

__all__ = [
    "SCENARIO_SLACK_L1",
    "SCENARIO_SLACK_L2",
    "SCENARIO_TERMINAL_SCALE",
    "CameraConfig",
    "ControllerConfig",
    "InitialState",
    "PlantConfig",
    "PredictorConfig",
    "ReferenceConfig",
]


@record
class CameraConfig:
    """Virtual camera settings (see :class:`pnmpc.perception.VirtualCamera`), the ``camera`` section.

    Attributes
    ----------
    rate_hz : float
        Frame rate, Hz.
    latency_s : float
        Capture-to-delivery delay, s.
    pixel_noise : float
        Standard deviation of the pixel noise, px.
    dropout : float
        Probability of losing a frame, in [0, 1).
    tag_size_m : float
        Side of the marker, m: sets the depth noise (pinhole), and is the edge of the rendered
        tag's black square (rendered).
    model : CameraModel
        ``pinhole`` (projection of the true marker, with noise) or ``rendered`` (MuJoCo images and
        AprilTag detection; needs ``plant.engine: mujoco``).
    render_scale : float
        The rendered image is the platform's intrinsics scaled by this factor (0.5: 320 x 240 for a
        640 x 480 sensor); rendered only.
    """

    rate_hz: float = quantity("camera.rate_hz", default=60.0)
    latency_s: float = quantity("camera.latency_s", default=0.0)
    pixel_noise: float = quantity("camera.pixel_noise", default=0.0)
    dropout: float = quantity("camera.dropout", default=0.0)
    tag_size_m: float = quantity("camera.tag_size_m", default=0.1)
    model: CameraModel = choice(CameraModel, default=CameraModel.PINHOLE)
    render_scale: float = quantity("camera.render_scale", default=1.0)

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)


@record
class PredictorConfig:
    """Feature predictor settings (see :class:`pnmpc.perception.FeaturePredictor`), the ``predictor`` section.

    Attributes
    ----------
    model : MotionModel
    process_noise : float
        Spectral density ``q`` of the white acceleration (CV, m^2/s^3) or jerk
        (CA, m^2/s^5).
    initial_position_std_m : float
        Prior standard deviation of the feature position before the first
        measurement, m.  The prior mean is the true initial position.
    lost_after_s : float
        A feature without a measurement for this long is *lost*: its preview
        is frozen at the position extrapolated ``lost_after_s`` past the last
        measurement, with zero velocity, until it is seen again (s).
        Without this, a lost feature's extrapolation (quadratic for the CA
        model) would drag the reference away.  The loop uses at least two
        frame periods plus the camera latency.
    preview_s : float
        How far ahead the prediction is trusted (s): nodes beyond
        ``t + preview_s`` hold the feature where it was predicted then, at rest.
    """

    # CA sees a marker's turn-arounds coming.
    model: MotionModel = choice(MotionModel, default=MotionModel.CONSTANT_ACCELERATION)
    process_noise: float = quantity("predictor.process_noise", default=100.0)
    initial_position_std_m: float = quantity("predictor.initial_position_std_m", default=1.0)
    lost_after_s: float = quantity("predictor.lost_after_s", default=0.25)
    # A 3 m/s back-and-forth is mispredicted beyond ~0.3-0.4 s.
    preview_s: float = quantity("predictor.preview_s", default=0.4)

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)


# Scenario defaults differ from the NMPC's in two places, tuned on the
# docs/formats.md example (a 3 m/s back-and-forth marker under a 1 s horizon):
# a stiff FoV slack, so that the soft constraint is effectively hard when a
# marker runs away, and a light terminal cost, because the terminal node sits
# on the least reliable part of the marker's prediction.  The NMPC keeps the
# softer slack (fewer IPM iterations) for callers that build it directly.
SCENARIO_SLACK_L1 = 5000.0
SCENARIO_SLACK_L2 = 100.0
SCENARIO_TERMINAL_SCALE = 0.5


#: Least half-angle, deg, that ``controller.fov_margin_deg`` leaves to the controller's cone.
MIN_CONTROLLER_FOV_DEG = 5.0


@record
class ControllerConfig:
    """NMPC settings, the ``controller`` section; :meth:`nmpc_kwargs` maps them to :class:`pnmpc.NMPC` arguments.

    ``None`` means "the NMPC's default".  The slack penalties and the terminal
    weight default to the scenario values above.  ``weights`` and
    ``c_beta_weight`` are the option records (their own checks), and
    ``slack_l1``/``slack_l2`` and ``qp_mu0`` have the ranges of :class:`pnmpc.options.RuntimeOptions`,
    ``qp_tol`` that of :class:`pnmpc.options.FormulationOptions`.

    Attributes
    ----------
    horizon_steps : int
        Number N of shooting intervals (file key ``controller.horizon_steps``, docs/formats.md).
    horizon_s : float
        Horizon length T, s; :meth:`horizon_for` may lengthen it (file key ``controller.horizon_s``, docs/formats.md).
    horizon_motor_factor : float
        Least horizon, in time constants of the slowest rotor at hover (0: ``horizon_s`` as given; :meth:`horizon_for`)
        (file key ``controller.horizon_motor_factor``, docs/formats.md).
    perception : bool
        False drops the FoV constraint and the ``c_beta`` cost, the ablation
        (file key ``controller.perception``, docs/formats.md).
    fov_margin_deg : float
        How much the controller's cone is narrower than the sensor's, deg (:meth:`controller_platform`)
        (file key ``controller.fov_margin_deg``, docs/formats.md).
    input_bounds : InputBounds
        ``MOTOR_TORQUE`` (eq. 9 at the current rotor speeds) or ``CONSTANT`` (eq. 14f, frozen at hover)
        (file key ``controller.input_bounds``, docs/formats.md).
    input_variable : InputVariable or None
        The OCP's decision variable; None: the natural one for ``input_bounds``
        (file key ``controller.input_variable``, docs/formats.md).
    fov_constraint : FovConstraint
        ``SOFT`` (exact L1 penalty on a slack) or ``HARD`` (eq. 14g as written)
        (file key ``controller.fov_constraint``, docs/formats.md).
    qp_solver : QPSolver or None
        QP solver of each SQP iteration; None: the NMPC's (file key ``controller.qp_solver``, docs/formats.md).
    nlp_solver : NLPSolver or None
        ``SQP_RTI`` (one SQP iteration a step) or ``SQP`` (to convergence); None: the NMPC's
        (file key ``controller.nlp_solver``, docs/formats.md).
    slack_l1 : float or None
        L1 penalty of the soft FoV constraint's slack (exact once above the constraint's multiplier); None: the NMPC's
        (file key ``controller.slack_l1``, docs/formats.md).
    slack_l2 : float or None
        L2 penalty of the same slack; None: the NMPC's (file key ``controller.slack_l2``, docs/formats.md).
    qp_mu0 : float or None
        HPIPM's initial barrier parameter, set at run time (no rebuild); None: the NMPC's
        (file key ``controller.qp_mu0``, docs/formats.md).
    qp_tol : float or None
        HPIPM's tolerance (with ``HPIPMMode.SPEED_ABS``, the duality measure at which it stops), compiled into
        the solver; None: the NMPC's (file key ``controller.qp_tol``, docs/formats.md).
    weights : CostWeights or None
        Diagonal weights of the output error (eq. 14a); None: the NMPC's (file key ``controller.weights``,
        docs/formats.md).
    c_beta_weight : CBetaWeightLaw or None
        Adaptive weight law of the ``c_beta`` cost (eq. 12); None: the NMPC's
        (file key ``controller.c_beta_weight``, docs/formats.md).
    """

    horizon_steps: int = quantity("controller.horizon_steps", default=20)
    horizon_s: float = quantity("controller.horizon_s", default=1.0)
    # The horizon is at least this many rotor time constants at hover (N fixed; 0: as
    # given): a plan shorter than the motors' response cannot see the thrust change it
    # commands, and a slow-motor quadrotor flipped in increasing-speed with 0.5 s
    # against its 1 s motors (docs/design.md).
    horizon_motor_factor: float = quantity("controller.horizon_motor_factor", default=1.0)
    perception: bool = flag(default=True)
    # The controller's cone is the sensor's narrowed by this: a tag whose centre is in the cone can
    # still be cut by the image's edge (the cone touches the image's short side), and the detector
    # then loses it; about atan(tag half-diagonal / depth) keeps the whole tag in the image.
    fov_margin_deg: float = quantity("controller.fov_margin_deg", default=0.0)
    input_bounds: InputBounds = choice(InputBounds, default=InputBounds.MOTOR_TORQUE)
    # None: the natural one for input_bounds.
    input_variable: InputVariable | None = choice(InputVariable, default=None, optional=True)
    fov_constraint: FovConstraint = choice(FovConstraint, default=FovConstraint.SOFT)
    qp_solver: QPSolver | None = choice(QPSolver, default=None, optional=True)
    nlp_solver: NLPSolver | None = choice(NLPSolver, default=None, optional=True)
    slack_l1: float | None = quantity("options.slack_l1", default=SCENARIO_SLACK_L1, optional=True)
    slack_l2: float | None = quantity("options.slack_l2", default=SCENARIO_SLACK_L2, optional=True)
    # HPIPM's initial barrier; None: the NMPC's.  A stiff slack wants a larger one (docs/design.md).
    qp_mu0: float | None = quantity("options.qp_mu0", default=None, optional=True)
    # HPIPM's tolerance; None: the NMPC's.  Part of the solver's build (a new value compiles a new one).
    qp_tol: float | None = quantity("options.qp_tol", default=None, optional=True)
    weights: CostWeights | None = CostWeights(terminal_scale=SCENARIO_TERMINAL_SCALE)
    c_beta_weight: CBetaWeightLaw | None = None

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)
        self._check_option({"input_bounds": self.input_bounds, "input_variable": self.input_variable}, "input_bounds")
        for name, kind in (("weights", CostWeights), ("c_beta_weight", CBetaWeightLaw)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise record_error(
                    self, name, f"must be a {kind.__name__} or None, got {type(value).__name__}", error=ScenarioError
                )

    def _check_option(self, options: dict[str, Any], name: str) -> None:
        # On base options with the compile flags given, so that $PNMPC_COMPILE_FLAGS is checked where
        # the solver is built, under its own name, and never blamed on this key.
        base = NMPCOptions(formulation=FormulationOptions(compile_flags=DEFAULT_COMPILE_FLAGS))
        try:
            NMPCOptions.from_kwargs(options, base)
        except ControllerArgumentError as exc:
            reason = str(exc).removeprefix(f"option {name!r}").lstrip(": ")
            raise record_error(self, name, reason, error=ScenarioError) from None

    def horizon_for(self, platform) -> float:
        """``horizon_s``, lengthened to ``horizon_motor_factor`` rotor time constants at hover, s.

        The lengthening stops at ``min(MAX_HORIZON_S, horizon_steps * MAX_SHOOTING_INTERVAL_S)``
        (:mod:`pnmpc.controller`); ``horizon_s`` itself is never shortened.

        Parameters
        ----------
        platform : Platform
            Whose slowest rotor time constant at the hover forces (:meth:`pnmpc.Platform.motor_time_constants`)
            is used.
        """
        slowest = float(np.max(platform.motor_time_constants(platform.hover_thrusts())))
        from ..controller import MAX_HORIZON_S, MAX_SHOOTING_INTERVAL_S

        longest = min(MAX_HORIZON_S, self.horizon_steps * MAX_SHOOTING_INTERVAL_S)
        return max(self.horizon_s, min(self.horizon_motor_factor * slowest, longest))

    def controller_platform(self, platform):
        """The platform the NMPC is built for: ``platform`` with its cone narrowed by ``fov_margin_deg``.

        The plant, the camera and the run's figures keep the sensor's own cone.

        Parameters
        ----------
        platform : Platform
            The scenario's platform; returned as it is when ``fov_margin_deg`` is 0.

        Returns
        -------
        Platform

        Raises
        ------
        ScenarioError
            If the margin leaves less than :data:`MIN_CONTROLLER_FOV_DEG` of the sensor's half-angle.
        """
        if self.fov_margin_deg == 0.0:
            return platform
        sensor = platform.sensor
        alpha = math.degrees(sensor.fov_half_angle)
        limit = alpha - MIN_CONTROLLER_FOV_DEG
        if self.fov_margin_deg > limit:
            raise ScenarioError(
                f"key 'controller.fov_margin_deg': must be in [0, {limit:.4g}] deg for platform "
                f"'{platform.name}' (its half-angle {alpha:.4g} deg less {MIN_CONTROLLER_FOV_DEG:g}), "
                f"got {self.fov_margin_deg:g}"
            )
        narrowed = replace(sensor, fov_half_angle=sensor.fov_half_angle - math.radians(self.fov_margin_deg))
        return replace(platform, sensor=narrowed)

    def nmpc_kwargs(self, control_period_s: float, platform=None) -> dict[str, Any]:
        """Keyword arguments of ``pnmpc.NMPC(platform, n_features=P, **kwargs)``.

        With ``platform``, the horizon is :meth:`horizon_for` it; without, ``horizon_s``.

        Parameters
        ----------
        control_period_s : float
            The run's control period, s (``1 / control_rate_hz``), passed on as it is.
        platform : Platform, optional
            The platform whose rotor time constants set the horizon (:meth:`horizon_for`); None: ``horizon_s``.

        Returns
        -------
        dict of str -> Any
            The fields that are None (the NMPC's default) are left out.
        """
        kw: dict[str, Any] = {
            "horizon_steps": self.horizon_steps,
            "horizon_s": self.horizon_s if platform is None else self.horizon_for(platform),
            "control_period_s": control_period_s,
            "perception": self.perception,
            "input_bounds": self.input_bounds,
            "fov_constraint": self.fov_constraint,
        }
        for name in (
            "input_variable",
            "qp_solver",
            "nlp_solver",
            "slack_l1",
            "slack_l2",
            "qp_mu0",
            "qp_tol",
            "weights",
            "c_beta_weight",
        ):
            value = getattr(self, name)
            if value is not None:
                kw[name] = value
        return kw


#: Largest initial roll or pitch, rad: the Euler angles are singular at 90 deg.
MAX_INITIAL_TILT_RAD = math.radians(80)


@record
class InitialState:
    """Initial plant state, the ``initial`` section.  ``position=None``: the reference's first point.

    The file may give ``attitude_deg`` instead of ``attitude``.

    Attributes
    ----------
    position : tuple of 3 float or None, m
    velocity : tuple of 3 float, m/s
    attitude : tuple of 3 float or None, rad (roll, pitch, yaw); None: level
        with the reference's yaw.  Roll and pitch within (-80, 80) deg.
    """

    position: tuple[float, float, float] | None = quantity("initial.position", default=None, length=3, optional=True)
    velocity: tuple[float, float, float] = quantity("initial.velocity", default=(0.0, 0.0, 0.0), length=3)
    attitude: tuple[float, float, float] | None = quantity("initial.attitude", default=None, length=3, optional=True)

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)
        if self.attitude is not None and max(abs(self.attitude[0]), abs(self.attitude[1])) >= MAX_INITIAL_TILT_RAD:
            limit = math.degrees(MAX_INITIAL_TILT_RAD)
            reason = f"roll and pitch must be within (-{limit:g}, {limit:g}) deg"
            raise record_error(self, "attitude", reason, error=ScenarioError)


@record
class PlantConfig:
    """Plant engine, integration step and disturbances, the ``plant`` section.

    The section's other keys are the fields of
    :class:`pnmpc.sim.plant.PlantDisturbances`.

    Attributes
    ----------
    substep_s : float
        Longest physics sub-step, s: each control period is split into equal sub-steps no longer than this
        (file key ``plant.substep_s``, docs/formats.md).
    disturbances : PlantDisturbances
        Model mismatch, drag, gust and estimate noise of either engine, read from the section's other keys.
    engine : PlantEngine
        ``BUILTIN`` (the model's equations, RK4) or ``MUJOCO`` (the [mujoco] extra)
        (file key ``plant.engine``, docs/formats.md).
    """

    substep_s: float = quantity("plant.substep_s", default=DEFAULT_SUBSTEP_S)  # <= 1 ms: >= 1 kHz
    disturbances: PlantDisturbances = not_a_key(default_factory=PlantDisturbances)
    engine: PlantEngine = choice(PlantEngine, default=PlantEngine.BUILTIN)  # builtin or mujoco ([mujoco] extra)

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)


@dataclass(frozen=True)
class ReferenceConfig:
    """The reference generator of the scenario."""

    type: ReferenceType
    generator: FollowFeatureReference | FollowCentroidReference | HoverReference
