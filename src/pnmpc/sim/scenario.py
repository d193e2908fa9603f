"""Scenario files: what to fly, with which platform, camera, predictor and controller.

A scenario is a YAML file (``CONVENTIONS.md``, "Scenario file") loaded with
``yaml.safe_load`` into a frozen :class:`Scenario`.  Every key is checked:
unknown keys, wrong types and values out of range raise
:class:`pnmpc.ScenarioError` with a message that names the file, the key and
what is allowed.  Every number has a physical range with its unit, declared in
:mod:`pnmpc._bounds`.  Built-in scenarios ship in ``pnmpc/scenarios/*.yaml``.

Keys (optional ones with their defaults)::

    name: my_run                      # letters, digits, '_' and '-'
    description: one line             # optional, shown by `pnmpc scenarios`
    platform: quad_x                  # preset name, or platform file (relative to this file)
    duration_s: 20.0                  # (0, 3600] s, and duration_s * control_rate_hz <= 1e6 steps
    control_rate_hz: 200              # [10, 2000] Hz
    seed: 0                           # optional integer >= 0
    camera: {rate_hz: 60, latency_s: 0.0, pixel_noise: 0.5, dropout: 0.0, tag_size_m: 0.1,
             model: pinhole, render_scale: 1.0}   # model: rendered (needs plant.engine: mujoco)
    features:                         # one or more motion specs (pnmpc.sim.motions)
      - {motion: back_and_forth, start: [0, 0, 0], end: [2, 0, 0], speed_start_mps: 0.3, speed_end_mps: 3.0}
    reference: {type: follow_feature, offset: [0, 0, 1.5], yaw: 0.0}   # or yaw_deg; feature: j (0-based)
    #          {type: follow_centroid, offset: [0, 0, 1.5], yaw: 0.0}  # centroid of all predicted features
    #          {type: hover, position: [x, y, z], yaw: 0.0}
    controller:
      horizon_steps: 20
      horizon_s: 1.0
      horizon_motor_factor: 1.0       # the horizon is at least this many rotor time constants at hover (0: off)
      perception: true                # false: the --no-perception ablation
      input_bounds: motor_torque      # the default (eq. 9); or constant (eq. 14f)
      input_variable: motor_torque    # the decision variable; or thrust_rate (u = gamma_dot)
      fov_constraint: soft            # or hard (eq. 14g as written)
      qp_solver: PARTIAL_CONDENSING_HPIPM      # optional, pnmpc.QPSolver names
      nlp_solver: SQP_RTI                      # optional, pnmpc.NLPSolver names
      slack_l1: 5000.0                # optional, exact penalty of the soft FoV constraint
      slack_l2: 100.0                 # optional
      weights: {position: [60, 60, 80], velocity: [...], attitude: [...], angular_rate: [...],
                acceleration: [...], angular_acceleration: [...], input_rate: 1e-4, terminal_scale: 0.5}
      c_beta_weight: {low: 2, high: 400, high_until_fraction: 0.3, low_from_fraction: 0.8}
    initial:                          # default: level hover at the reference's first point
      position: [0, 0, 1.5]           # m
      velocity: [0, 0, 0]             # m/s
      attitude_deg: [0, 0, 0]         # or attitude (rad); roll, pitch, yaw
    predictor: {model: constant_acceleration, process_noise: 100.0, initial_position_std_m: 1.0,
                lost_after_s: 0.25, preview_s: 0.4}
    plant:                            # all optional; the defaults are the nominal plant
      engine: builtin                 # or mujoco (pnmpc.sim.mujoco_plant; the [mujoco] extra)
      substep_s: 0.001
      mass_scale: 1.0
      inertia_scale: 1.0              # one value or three
      linear_drag: 0.0                # N s/m, one value or three (body frame)
      rotor_inertia_effects: false
      gust: {start_s: 5.0, duration_s: 0.5, force: [3, 0, 0]}
      estimate_noise: {position: 0.0, velocity: 0.0, attitude: 0.0, angular_rate: 0.0, thrust: 0.0}
"""

from __future__ import annotations

import math
import re
from types import MappingProxyType
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from .._bounds import BOUNDS, MAX_RUN_STEPS, check_number
from .._keyed_parser import KeyedParser
from .._yaml_io import is_file, parse_yaml, read_text_file
from ..errors import ControllerArgumentError, ScenarioError, short_repr
from ..model import c_beta_from_pose
from ..options import CBetaWeightLaw, CostWeights, FovConstraint, InputBounds, InputVariable, NLPSolver, QPSolver
from ..perception import MotionModel
from ..platform import Platform, PlatformPreset
from .motions import Motion, motion_from_spec
from .parts import CameraModel, PlantEngine
from .plant import DEFAULT_SUBSTEP_S, EstimateNoise, Gust, PlantDisturbances
from .reference import FollowCentroidReference, FollowFeatureReference, HoverReference, ReferenceType

__all__ = [
    "CameraConfig",
    "ControllerConfig",
    "InitialState",
    "PlantConfig",
    "PredictorConfig",
    "Scenario",
    "builtin_scenarios",
]

_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")


# --------------------------------------------------------------------------- config records


@dataclass(frozen=True)
class CameraConfig:
    """Virtual camera settings (see :class:`pnmpc.perception.VirtualCamera`).

    Attributes
    ----------
    rate_hz : float
        Frame rate, Hz (> 0).
    latency_s : float
        Capture-to-delivery delay, s (>= 0).
    pixel_noise : float
        Standard deviation of the pixel noise, px (>= 0).
    dropout : float
        Probability of losing a frame, in [0, 1).
    tag_size_m : float
        Side of the marker, m (> 0); sets the depth noise (pinhole), and is
        the edge of the rendered tag's black square (rendered).
    model : CameraModel
        ``pinhole`` or ``rendered`` (MuJoCo images, AprilTag detection).
    render_scale : float
        The rendered image is the platform's intrinsics scaled by this
        factor (0.5: 320 x 240 for a 640 x 480 sensor); rendered only.
    """

    rate_hz: float = 60.0
    latency_s: float = 0.0
    pixel_noise: float = 0.0
    dropout: float = 0.0
    tag_size_m: float = 0.1
    model: CameraModel = CameraModel.PINHOLE
    render_scale: float = 1.0


@dataclass(frozen=True)
class PredictorConfig:
    """Feature predictor settings (see :class:`pnmpc.perception.FeaturePredictor`).

    Attributes
    ----------
    model : MotionModel
    process_noise : float
        Spectral density ``q`` of the white acceleration (CV, m^2/s^3) or jerk
        (CA, m^2/s^5), > 0.
    initial_position_std_m : float
        Prior standard deviation of the feature position before the first
        measurement, m (> 0).  The prior mean is the true initial position.
    lost_after_s : float
        A feature without a measurement for this long is *lost*: its preview
        is frozen at the position extrapolated ``lost_after_s`` past the last
        measurement, with zero velocity, until it is seen again (s, > 0).
        Without this, a lost feature's extrapolation (quadratic for the CA
        model) would drag the reference away.  The loop uses at least two
        frame periods plus the camera latency.
    preview_s : float
        How far ahead the prediction is trusted (s, > 0): nodes beyond
        ``t + preview_s`` hold the feature where it was predicted then, at rest.
    """

    model: MotionModel = MotionModel.CONSTANT_ACCELERATION  # sees a marker's turn-arounds coming
    process_noise: float = 100.0
    initial_position_std_m: float = 1.0
    lost_after_s: float = 0.25
    preview_s: float = 0.4  # a 3 m/s back-and-forth is mispredicted beyond ~0.3-0.4 s


# Scenario defaults differ from the NMPC's in two places, tuned on the
# CONVENTIONS.md example (a 3 m/s back-and-forth marker under a 1 s horizon):
# a stiff FoV slack, so that the soft constraint is effectively hard when a
# marker runs away, and a light terminal cost, because the terminal node sits
# on the least reliable part of the marker's prediction.  The NMPC keeps the
# softer slack (fewer IPM iterations) for callers that build it directly.
SCENARIO_SLACK_L1 = 5000.0
SCENARIO_SLACK_L2 = 100.0
SCENARIO_TERMINAL_SCALE = 0.5


@dataclass(frozen=True)
class ControllerConfig:
    """NMPC settings; :meth:`nmpc_kwargs` maps them to :class:`pnmpc.NMPC` arguments.

    ``None`` means "the NMPC's default".  The slack penalties and the terminal
    weight default to the scenario values above.
    """

    horizon_steps: int = 20
    horizon_s: float = 1.0
    # The horizon is at least this many rotor time constants at hover (N fixed; 0: as
    # given): a plan shorter than the motors' response cannot see the thrust change it
    # commands, and a slow-motor quadrotor flipped in increasing-speed with 0.5 s
    # against its 1 s motors (docs/design.md).
    horizon_motor_factor: float = 1.0
    perception: bool = True
    input_bounds: InputBounds = InputBounds.MOTOR_TORQUE
    input_variable: InputVariable | None = None  # None: the natural one for input_bounds
    fov_constraint: FovConstraint = FovConstraint.SOFT
    qp_solver: QPSolver | None = None
    nlp_solver: NLPSolver | None = None
    slack_l1: float | None = SCENARIO_SLACK_L1
    slack_l2: float | None = SCENARIO_SLACK_L2
    weights: CostWeights | None = CostWeights(terminal_scale=SCENARIO_TERMINAL_SCALE)
    c_beta_weight: CBetaWeightLaw | None = None

    def horizon_for(self, platform) -> float:
        """``horizon_s``, lengthened to ``horizon_motor_factor`` rotor time constants at hover, s."""
        slowest = float(np.max(platform.motor_time_constants(platform.hover_thrusts())))
        from ..controller import MAX_HORIZON_S, MAX_SHOOTING_INTERVAL_S

        longest = min(MAX_HORIZON_S, self.horizon_steps * MAX_SHOOTING_INTERVAL_S)
        return max(self.horizon_s, min(self.horizon_motor_factor * slowest, longest))

    def nmpc_kwargs(self, control_period_s: float, platform=None) -> dict[str, Any]:
        """Keyword arguments of ``pnmpc.NMPC(platform, n_features=P, **kwargs)``.

        With ``platform``, the horizon is :meth:`horizon_for` it; without, ``horizon_s``.
        """
        kw: dict[str, Any] = {
            "horizon_steps": self.horizon_steps,
            "horizon_s": self.horizon_s if platform is None else self.horizon_for(platform),
            "control_period_s": control_period_s,
            "perception": self.perception,
            "input_bounds": self.input_bounds,
            "fov_constraint": self.fov_constraint,
        }
        for name in ("input_variable", "qp_solver", "nlp_solver", "slack_l1", "slack_l2", "weights", "c_beta_weight"):
            value = getattr(self, name)
            if value is not None:
                kw[name] = value
        return kw


@dataclass(frozen=True)
class InitialState:
    """Initial plant state.  ``position=None``: the reference's first point.

    Attributes
    ----------
    position : tuple of 3 float or None, m
    velocity : tuple of 3 float, m/s
    attitude : tuple of 3 float or None, rad (roll, pitch, yaw); None: level
        with the reference's yaw.
    """

    position: tuple[float, float, float] | None = None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class PlantConfig:
    """Plant engine, integration step and disturbances."""

    substep_s: float = DEFAULT_SUBSTEP_S
    disturbances: PlantDisturbances = field(default_factory=PlantDisturbances)
    engine: PlantEngine = PlantEngine.BUILTIN


@dataclass(frozen=True)
class ReferenceConfig:
    """The reference generator of the scenario."""

    type: ReferenceType
    generator: FollowFeatureReference | FollowCentroidReference | HoverReference


# --------------------------------------------------------------------------- scenario


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.  Build it with :meth:`load` or :meth:`from_dict`.

    Attributes
    ----------
    name : str
    description : str
    source : str
        The file it was read from (or ``builtin:<name>``).
    platform : Platform
    duration_s : float
    control_rate_hz : float
    seed : int
    camera : CameraConfig
    features : tuple of Motion
        True feature motions (``P = len(features)``).
    feature_specs : tuple of read-only mappings
        The motion entries as written (for the record).
    reference : ReferenceConfig
    controller : ControllerConfig
    initial : InitialState
    predictor : PredictorConfig
    plant : PlantConfig
    """

    name: str
    description: str
    source: str
    platform: Platform
    duration_s: float
    control_rate_hz: float
    seed: int
    camera: CameraConfig
    features: tuple[Motion, ...]
    feature_specs: tuple[Mapping[str, Any], ...] = field(compare=False)
    reference: ReferenceConfig
    controller: ControllerConfig
    initial: InitialState
    predictor: PredictorConfig
    plant: PlantConfig

    # ------------------------------------------------------------ loading
    @classmethod
    def load(cls, name_or_path: str | Path) -> "Scenario":
        """Load a built-in scenario by name, or a scenario file.

        Raises
        ------
        ScenarioError
            If it is neither a built-in nor a readable file, or is invalid.
        PlatformError
            If the platform file it names is invalid.
        """
        text = str(name_or_path)
        builtins = builtin_scenarios()
        if text in builtins and not is_file(text):
            ref = resources.files("pnmpc") / "scenarios" / f"{text}.yaml"
            return cls.from_yaml_text(ref.read_text(), source=f"builtin:{text}", base_dir=None)
        path = Path(text)
        if not _exists(path):
            shown = text if len(text) <= 200 else text[:100] + "..." + text[-60:]
            raise ScenarioError(
                f"{shown}: no such scenario file, and not a built-in scenario "
                f"(built-ins: {', '.join(sorted(builtins))})"
            )
        content = read_text_file(path, ScenarioError, "scenario file")  # regular file, <= 1 MiB, UTF-8
        return cls.from_yaml_text(content, source=str(path), base_dir=path.resolve().parent)

    @classmethod
    def from_yaml_text(cls, text: str | bytes, source: str = "<string>", base_dir: Path | None = None) -> "Scenario":
        """Parse YAML text (safe loader, bounded: :func:`pnmpc._yaml_io.load_yaml`) and validate it.

        ``text`` may also be UTF-8 ``bytes``.  ``base_dir`` is where relative
        platform paths resolve (the scenario file's folder); None means the
        current directory.
        """
        data = parse_yaml(text, source, ScenarioError)  # the safe loader, refusing duplicate keys
        return cls.from_dict(data, source=source, base_dir=base_dir)

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>", base_dir: Path | None = None) -> "Scenario":
        """Validate a mapping with the scenario file's keys."""
        return _ScenarioParser(source, base_dir).parse(data)

    # ------------------------------------------------------------ derived
    @property
    def n_features(self) -> int:
        """Number of features ``P``."""
        return len(self.features)

    @property
    def control_period_s(self) -> float:
        """``1 / control_rate_hz``, s."""
        return 1.0 / self.control_rate_hz

    @property
    def n_steps(self) -> int:
        """Number of control steps of the run."""
        return max(1, int(round(self.duration_s * self.control_rate_hz)))

    @property
    def perception(self) -> bool:
        return self.controller.perception

    def feature_states(self, t: float) -> np.ndarray:
        """True ``[M_j, M_j_dot]`` of every feature at ``t``, shape (P, 6)."""
        return np.array([m.state(float(t)) for m in self.features]).reshape(-1, 6)

    def initial_body_state(self) -> np.ndarray:
        """Initial ``[p, v, eta, omega]`` (12,) of the plant."""
        gen = self.reference.generator
        p0 = (
            np.asarray(self.initial.position)
            if self.initial.position is not None
            else gen.initial_position(self.feature_states(0.0)[:, 0:3])
        )
        eta0 = np.asarray(self.initial.attitude) if self.initial.attitude is not None else np.array([0.0, 0.0, gen.yaw])
        return np.concatenate([p0, self.initial.velocity, eta0, np.zeros(3)])

    def initial_c_beta(self) -> np.ndarray:
        """``c_beta`` of each feature at the initial pose, shape (P,)."""
        x = np.concatenate([self.initial_body_state(), self.platform.hover_thrusts(), np.zeros(self.n_features)])
        return c_beta_from_pose(self.platform, x, self.feature_states(0.0))

    # ------------------------------------------------------------ overrides
    def with_overrides(
        self,
        *,
        platform: str | Path | Platform | None = None,
        duration: float | None = None,
        seed: int | None = None,
        perception: bool | None = None,
    ) -> "Scenario":
        """A copy with some settings replaced (the command line's options).

        Parameters
        ----------
        platform : preset name, platform file or Platform, optional
            A relative path resolves against the current directory.
        duration : float, optional
            Run length, s, in (0, 3600], and at most 1e6 control steps.
        seed : int, optional
            Seed of every random source (>= 0).
        perception : bool, optional
            False drops the FoV constraint and its cost term.

        Raises
        ------
        ScenarioError, PlatformError
        """
        changes: dict[str, Any] = {}
        if platform is not None:
            changes["platform"] = Platform.from_spec(platform)  # PlatformError names a bad file
        if duration is not None:
            value, reason = check_number(duration, BOUNDS["duration_s"])
            if reason is not None:
                raise ScenarioError(
                    f"{self.source}: override 'duration' (--duration): {reason}, got {short_repr(duration)}"
                )
            problem = _steps_problem(value, self.control_rate_hz)
            if problem:
                raise ScenarioError(f"{self.source}: override 'duration' (--duration): {problem}")
            changes["duration_s"] = value
        if seed is not None:
            value, reason = check_number(seed, BOUNDS["seed"])
            if reason is not None:
                raise ScenarioError(f"{self.source}: override 'seed' (--seed): {reason}, got {short_repr(seed)}")
            changes["seed"] = int(seed)
        if perception is not None:
            changes["controller"] = replace(self.controller, perception=bool(perception))
        out = replace(self, **changes)
        if platform is not None:
            _check_features_visible(out, self.source)
        return out

    def summary_line(self) -> str:
        """One line: name, platform, duration, features."""
        return (
            f"{self.name}: {self.platform.name}, {self.duration_s:g} s at {self.control_rate_hz:g} Hz, "
            f"{self.n_features} feature(s), reference {self.reference.type.value}"
        )


# --------------------------------------------------------------------------- helpers


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names and their one-line descriptions."""
    out: dict[str, str] = {}
    folder = resources.files("pnmpc") / "scenarios"
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if not entry.name.endswith(".yaml"):
            continue
        name = entry.name[: -len(".yaml")]
        try:
            data = yaml.safe_load(entry.read_text()) or {}
        except yaml.YAMLError:
            data = {}
        out[name] = str(data.get("description", "")).strip() if isinstance(data, Mapping) else ""
    return out


def _exists(path: Path) -> bool:
    try:
        return path.exists()
    except (OSError, ValueError):  # a NUL character, or a name too long
        return False


def _steps_problem(duration_s: float, rate_hz: float) -> str | None:
    """Why ``duration_s`` at ``rate_hz`` is too long a run, or None."""
    steps = duration_s * rate_hz
    if steps > MAX_RUN_STEPS:
        return (
            f"duration_s * control_rate_hz = {duration_s:g} s * {rate_hz:g} Hz = {steps:.4g} control steps; "
            f"at most {MAX_RUN_STEPS} (e.g. {MAX_RUN_STEPS / rate_hz:g} s at {rate_hz:g} Hz)"
        )
    return None


def _resolve_platform(spec: Any, key: str, base_dir: Path | None, source: str) -> Platform:
    if isinstance(spec, Platform):
        return spec
    if isinstance(spec, PlatformPreset):
        return Platform.preset(spec)
    if not isinstance(spec, (str, Path)) or not str(spec).strip():
        raise ScenarioError(
            f"{source}: key '{key}': must be a preset name or a platform file path, got {short_repr(spec)}"
        )
    text = str(spec)
    presets = [p.value for p in PlatformPreset]
    if text in presets:
        return Platform.preset(text)
    try:
        path = Path(text).expanduser()
    except (RuntimeError, OSError, ValueError):  # ~user of no such user
        path = Path(text)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not is_file(path):
        looked = str(path) if len(str(path)) <= 200 else short_repr(str(path), 200)
        raise ScenarioError(
            f"{source}: key '{key}': no such platform file {short_repr(text)}"
            + (f" (looked for {looked})" if str(path) != text else "")
            + f", and not a preset (presets: {', '.join(presets)})"
        )
    return Platform.from_yaml(path)


def _check_features_visible(scenario: Scenario, source: str) -> None:
    """A feature behind the camera at the initial pose can never be acquired."""
    cb = scenario.initial_c_beta()
    cos_alpha = scenario.platform.sensor.cos_fov
    for i, c in enumerate(cb):
        if not c > 0.0:
            raise ScenarioError(
                f"{source}: key 'features[{i}]': the feature starts behind the camera of platform "
                f"'{scenario.platform.name}' at the initial pose (c_beta = {c:.3f}; it must be > 0, "
                f"and >= cos(alpha) = {cos_alpha:.3f} to be in view); move the feature or set 'initial.position'"
            )


_TOP_KEYS = {
    "name", "description", "platform", "duration_s", "control_rate_hz", "seed", "camera",
    "features", "reference", "controller", "initial", "predictor", "plant",
}
_REQUIRED_TOP = {"name", "platform", "duration_s", "control_rate_hz", "features", "reference"}
_CAMERA_KEYS = {"rate_hz", "latency_s", "pixel_noise", "dropout", "tag_size_m", "model", "render_scale"}
_CONTROLLER_KEYS = {
    "horizon_steps", "horizon_s", "horizon_motor_factor", "perception", "input_bounds", "input_variable", "fov_constraint",
    "qp_solver", "nlp_solver",
    "slack_l1", "slack_l2", "weights", "c_beta_weight",
}
_WEIGHT_VECTORS = ("position", "velocity", "attitude", "angular_rate", "acceleration", "angular_acceleration")
_WEIGHT_KEYS = set(_WEIGHT_VECTORS) | {"input_rate", "terminal_scale"}
_CB_WEIGHT_KEYS = {f.name for f in fields(CBetaWeightLaw)}
_INITIAL_KEYS = {"position", "velocity", "attitude", "attitude_deg"}
_PREDICTOR_KEYS = {"model", "process_noise", "initial_position_std_m", "lost_after_s", "preview_s"}
_PLANT_KEYS = {
    "engine", "substep_s", "mass_scale", "inertia_scale", "linear_drag", "rotor_inertia_effects", "gust", "estimate_noise",
}
_GUST_KEYS = {"start_s", "duration_s", "force"}
_NOISE_KEYS = {"position", "velocity", "attitude", "angular_rate", "thrust"}


class _ScenarioParser(KeyedParser):
    """Validates the raw mapping; every error names the file and the key."""

    error = ScenarioError

    def __init__(self, source: str, base_dir: Path | None):
        super().__init__(source)
        self.base_dir = base_dir

    # ------------------------------------------------------------ primitives
    def integer(self, value: Any, key: str, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.fail(key, f"must be an integer >= {minimum}, got {short_repr(value)}")
        return int(value)

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"must be true or false, got {short_repr(value)}")
        return value

    def vector(
        self, value: Any, key: str, name: str | None = None, *, scalar_ok: bool = False
    ) -> tuple[float, float, float]:
        """3 numbers in the range ``name`` (default ``key``) of ``pnmpc._bounds.BOUNDS`` (or one, if ``scalar_ok``)."""
        b = BOUNDS[key if name is None else name]
        if scalar_ok and isinstance(value, (int, float)) and not isinstance(value, bool):
            x = self.quantity(value, key, b)
            return (x, x, x)
        if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) != 3:
            what = "a number or a list of 3 numbers" if scalar_ok else "a list of 3 numbers"
            raise self.fail(key, f"must be {what} in {b.text()}, got {short_repr(value)}")
        vals = [self.quantity(v, f"{key}[{i}]", b) for i, v in enumerate(value)]
        return (vals[0], vals[1], vals[2])

    def choice(self, value: Any, key: str, enum_cls, by: str = "value"):
        options = {(m.value if by == "value" else m.name): m for m in enum_cls}
        lowered = {str(k).lower(): m for k, m in options.items()}
        if isinstance(value, str) and value.lower() in lowered:
            return lowered[value.lower()]
        raise self.fail(key, f"must be one of {', '.join(map(str, options))}, got {short_repr(value)}")

    def yaw(self, raw: Mapping, key: str) -> float:
        if "yaw" in raw and "yaw_deg" in raw:
            raise self.fail(f"{key}.yaw_deg", "give 'yaw' (rad) or 'yaw_deg', not both")
        if "yaw_deg" in raw:
            return math.radians(self.quantity(raw["yaw_deg"], f"{key}.yaw_deg", "reference.yaw_deg"))
        return self.quantity(raw.get("yaw", 0.0), f"{key}.yaw", "reference.yaw")

    # ------------------------------------------------------------ sections
    def parse(self, data: Any) -> Scenario:
        if data is None:
            raise self.fail("name", "the scenario file is empty")
        top = self.mapping(data, "", _TOP_KEYS, set())
        missing = sorted(_REQUIRED_TOP - set(top))
        if missing:
            hint = " (a preset such as quad_x, or a platform file)" if missing[0] == "platform" else ""
            raise self.fail(missing[0], f"missing required key{hint}")
        name = top["name"]
        if not isinstance(name, str) or not _NAME_RE.match(name) or len(name) > 64:
            raise self.fail("name", f"must be 1 to 64 letters, digits, '_' and '-' only, got {short_repr(name)}")
        description = top.get("description", "")
        if not isinstance(description, str) or len(description) > 500:
            raise self.fail(
                "description", f"must be a string of at most 500 characters, got {short_repr(description)}"
            )
        if top["platform"] is None:
            raise self.fail("platform", "missing value (a preset such as quad_x, or a platform file)")
        platform = _resolve_platform(top["platform"], "platform", self.base_dir, self.source)
        duration = self.quantity(top["duration_s"], "duration_s")
        rate = self.quantity(top["control_rate_hz"], "control_rate_hz")
        problem = _steps_problem(duration, rate)
        if problem:
            raise self.fail("duration_s", problem)
        seed = self.integer_in(top.get("seed", 0), "seed")
        camera = self.camera(top.get("camera", {}))
        specs, motions = self.features(top["features"])
        reference = self.reference(top["reference"], len(motions))
        controller = self.controller(top.get("controller", {}))
        if controller.horizon_s / controller.horizon_steps < 1.0 / rate - 1e-12:
            raise self.fail(
                "control_rate_hz",
                f"the control period 1/{rate:g} s must not exceed the shooting interval "
                f"horizon_s / horizon_steps = {controller.horizon_s / controller.horizon_steps:g} s",
            )
        initial = self.initial(top.get("initial", {}))
        predictor = self.predictor(top.get("predictor", {}))
        plant = self.plant(top.get("plant", {}))
        if camera.model is CameraModel.RENDERED and plant.engine is not PlantEngine.MUJOCO:
            raise self.fail("camera.model", "rendered needs plant.engine: mujoco (the images come from its scene)")
        scenario = Scenario(
            name=name,
            description=description.strip(),
            source=self.source,
            platform=platform,
            duration_s=duration,
            control_rate_hz=rate,
            seed=seed,
            camera=camera,
            features=motions,
            feature_specs=specs,
            reference=reference,
            controller=controller,
            initial=initial,
            predictor=predictor,
            plant=plant,
        )
        _check_features_visible(scenario, self.source)
        return scenario

    def camera(self, value: Any) -> CameraConfig:
        raw = self.mapping(value, "camera", _CAMERA_KEYS)
        d = CameraConfig()
        return CameraConfig(
            rate_hz=self.quantity(raw.get("rate_hz", d.rate_hz), "camera.rate_hz"),
            latency_s=self.quantity(raw.get("latency_s", d.latency_s), "camera.latency_s"),
            pixel_noise=self.quantity(raw.get("pixel_noise", d.pixel_noise), "camera.pixel_noise"),
            dropout=self.quantity(raw.get("dropout", d.dropout), "camera.dropout"),
            tag_size_m=self.quantity(raw.get("tag_size_m", d.tag_size_m), "camera.tag_size_m"),
            model=self.choice(raw["model"], "camera.model", CameraModel) if "model" in raw else d.model,
            render_scale=self.quantity(raw.get("render_scale", d.render_scale), "camera.render_scale"),
        )

    def features(self, value: Any) -> tuple[tuple[Mapping, ...], tuple[Motion, ...]]:
        if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) == 0:
            raise self.fail("features", f"must be a list of one or more motion specs, got {short_repr(value)}")
        if len(value) > BOUNDS["feature_count"].hi:
            raise self.fail("features", f"at most {BOUNDS['feature_count'].hi} features, got {len(value)}")
        for i, spec in enumerate(value):
            self.motion_numbers(spec, f"features[{i}]")
        motions = tuple(motion_from_spec(spec, where=f"{self.source}: features[{i}]") for i, spec in enumerate(value))
        return tuple(MappingProxyType(dict(s)) for s in value), motions

    def motion_numbers(self, spec: Any, key: str) -> None:
        """Range checks of a motion entry's numbers (``features.<name>`` in ``pnmpc._bounds``).

        The rest (motion type, required and unknown keys) is
        :func:`pnmpc.sim.motions.motion_from_spec`'s.
        """
        if not isinstance(spec, Mapping):
            return
        for name, value in spec.items():
            bound_name = f"features.{name}" if isinstance(name, str) else ""
            if bound_name not in BOUNDS or value is None:  # None: the motion's default, or its own error
                continue
            if name in ("position", "start", "end", "center"):
                self.vector(value, f"{key}.{name}", bound_name)
            else:
                self.quantity(value, f"{key}.{name}", bound_name)

    def reference(self, value: Any, n_features: int) -> ReferenceConfig:
        if not isinstance(value, Mapping) or "type" not in value:
            raise self.fail("reference.type", "missing (follow_feature, follow_centroid or hover)")
        kind = self.choice(value["type"], "reference.type", ReferenceType)
        if kind is ReferenceType.FOLLOW_FEATURE:
            raw = self.mapping(value, "reference", {"type", "offset", "yaw", "yaw_deg", "feature"}, {"offset"})
            offset = self.vector(raw["offset"], "reference.offset")
            feature = raw.get("feature", 0)
            if isinstance(feature, bool) or not isinstance(feature, int) or not 0 <= feature < n_features:
                raise self.fail(
                    "reference.feature",
                    f"must be an integer in [0, {n_features - 1}] (the index of one of the {n_features} "
                    f"feature(s)), got {short_repr(feature)}",
                )
            gen = FollowFeatureReference(offset=offset, yaw=self.yaw(raw, "reference"), feature=int(feature))
        elif kind is ReferenceType.FOLLOW_CENTROID:
            gen = self.follow_centroid(value)
        else:
            raw = self.mapping(value, "reference", {"type", "position", "yaw", "yaw_deg"}, {"position"})
            gen = HoverReference(position=self.vector(raw["position"], "reference.position"),
                                 yaw=self.yaw(raw, "reference"))
        return ReferenceConfig(type=kind, generator=gen)

    def follow_centroid(self, value: Mapping) -> FollowCentroidReference:
        """``{type: follow_centroid, offset: [x, y, z], yaw: ...}``: the centroid of every feature."""
        raw = self.mapping(value, "reference", {"type", "offset", "yaw", "yaw_deg"}, {"offset"})
        offset = self.vector(raw["offset"], "reference.offset")
        return FollowCentroidReference(offset=offset, yaw=self.yaw(raw, "reference"))

    def controller(self, value: Any) -> ControllerConfig:
        raw = self.mapping(value, "controller", _CONTROLLER_KEYS)
        d = ControllerConfig()
        steps = self.integer_in(raw.get("horizon_steps", d.horizon_steps), "controller.horizon_steps")
        horizon = self.quantity(raw.get("horizon_s", d.horizon_s), "controller.horizon_s")
        kw: dict[str, Any] = {
            "horizon_steps": steps,
            "horizon_s": horizon,
            "horizon_motor_factor": self.quantity(
                raw.get("horizon_motor_factor", d.horizon_motor_factor), "controller.horizon_motor_factor"
            ),
            "perception": self.boolean(raw.get("perception", True), "controller.perception"),
        }
        if "input_bounds" in raw:
            kw["input_bounds"] = self.choice(raw["input_bounds"], "controller.input_bounds", InputBounds)
        if "input_variable" in raw:
            kw["input_variable"] = self.choice(raw["input_variable"], "controller.input_variable", InputVariable)
        if "fov_constraint" in raw:
            kw["fov_constraint"] = self.choice(raw["fov_constraint"], "controller.fov_constraint", FovConstraint)
        if kw.get("input_variable") is InputVariable.MOTOR_TORQUE and kw.get("input_bounds") is InputBounds.CONSTANT:
            raise self.fail("controller.input_bounds", "constant bounds gamma_dot: they need input_variable: "
                            "thrust_rate (with input_variable: motor_torque the torque range is the bound)")
        if "qp_solver" in raw:
            kw["qp_solver"] = self.choice(raw["qp_solver"], "controller.qp_solver", QPSolver, by="name")
        if "nlp_solver" in raw:
            kw["nlp_solver"] = self.choice(raw["nlp_solver"], "controller.nlp_solver", NLPSolver, by="name")
        for name in ("slack_l1", "slack_l2"):
            if name in raw:
                kw[name] = self.quantity(raw[name], f"controller.{name}")
        if "weights" in raw:
            kw["weights"] = self.weights(raw["weights"])
        if "c_beta_weight" in raw:
            kw["c_beta_weight"] = self.c_beta_weight(raw["c_beta_weight"])
        return ControllerConfig(**kw)

    def weights(self, value: Any) -> CostWeights:
        # The record checks its own fields (ranges in pnmpc._bounds); its error names the field.
        raw = self.mapping(value, "controller.weights", _WEIGHT_KEYS)
        kw: dict[str, Any] = {"terminal_scale": SCENARIO_TERMINAL_SCALE, **raw}
        try:
            return CostWeights(**kw)
        except ControllerArgumentError as exc:
            raise self.fail(f"controller.weights.{exc.field}", exc.reason) from None

    def c_beta_weight(self, value: Any) -> CBetaWeightLaw:
        raw = self.mapping(value, "controller.c_beta_weight", _CB_WEIGHT_KEYS)
        try:
            return CBetaWeightLaw(**raw)
        except ControllerArgumentError as exc:
            raise self.fail(f"controller.c_beta_weight.{exc.field}", exc.reason) from None

    def initial(self, value: Any) -> InitialState:
        raw = self.mapping(value, "initial", _INITIAL_KEYS)
        if "attitude" in raw and "attitude_deg" in raw:
            raise self.fail("initial.attitude_deg", "give 'attitude' (rad) or 'attitude_deg', not both")
        attitude = None
        if "attitude" in raw:
            attitude = self.vector(raw["attitude"], "initial.attitude")
        elif "attitude_deg" in raw:
            attitude = tuple(math.radians(a) for a in self.vector(raw["attitude_deg"], "initial.attitude_deg"))
        if attitude is not None and max(abs(attitude[0]), abs(attitude[1])) >= math.radians(80):
            raise self.fail("initial.attitude", "roll and pitch must be within (-80, 80) deg")
        return InitialState(
            position=self.vector(raw["position"], "initial.position") if "position" in raw else None,
            velocity=self.vector(raw.get("velocity", (0.0, 0.0, 0.0)), "initial.velocity"),
            attitude=attitude,  # type: ignore[arg-type]
        )

    def predictor(self, value: Any) -> PredictorConfig:
        raw = self.mapping(value, "predictor", _PREDICTOR_KEYS)
        d = PredictorConfig()
        model = self.choice(raw["model"], "predictor.model", MotionModel) if "model" in raw else d.model
        return PredictorConfig(
            model=model,
            process_noise=self.quantity(raw.get("process_noise", d.process_noise), "predictor.process_noise"),
            initial_position_std_m=self.quantity(raw.get("initial_position_std_m", d.initial_position_std_m),
                                                 "predictor.initial_position_std_m"),
            lost_after_s=self.quantity(raw.get("lost_after_s", d.lost_after_s), "predictor.lost_after_s"),
            preview_s=self.quantity(raw.get("preview_s", d.preview_s), "predictor.preview_s"),
        )

    def plant(self, value: Any) -> PlantConfig:
        raw = self.mapping(value, "plant", _PLANT_KEYS)
        substep = self.quantity(raw.get("substep_s", DEFAULT_SUBSTEP_S), "plant.substep_s")  # <= 1 ms: >= 1 kHz
        gust = None
        if raw.get("gust") is not None:
            g = self.mapping(raw["gust"], "plant.gust", _GUST_KEYS, _GUST_KEYS)
            gust = Gust(
                start_s=self.quantity(g["start_s"], "plant.gust.start_s"),
                duration_s=self.quantity(g["duration_s"], "plant.gust.duration_s"),
                force_n=self.vector(g["force"], "plant.gust.force"),
            )
        noise = EstimateNoise()
        if raw.get("estimate_noise") is not None:
            n = self.mapping(raw["estimate_noise"], "plant.estimate_noise", _NOISE_KEYS)
            noise = EstimateNoise(
                **{k: self.vector(n[k], f"plant.estimate_noise.{k}", scalar_ok=True)
                   for k in ("position", "velocity", "attitude", "angular_rate") if k in n},
                **({"thrust": self.quantity(n["thrust"], "plant.estimate_noise.thrust")}
                   if "thrust" in n else {}),
            )
        dist = PlantDisturbances(
            mass_scale=self.quantity(raw.get("mass_scale", 1.0), "plant.mass_scale"),
            inertia_scale=self.vector(raw.get("inertia_scale", 1.0), "plant.inertia_scale", scalar_ok=True),
            linear_drag=self.vector(raw.get("linear_drag", 0.0), "plant.linear_drag", scalar_ok=True),
            rotor_inertia_effects=self.boolean(raw.get("rotor_inertia_effects", False),
                                               "plant.rotor_inertia_effects"),
            gust=gust,
            estimate_noise=noise,
        )
        engine = self.choice(raw["engine"], "plant.engine", PlantEngine) if "engine" in raw else PlantEngine.BUILTIN
        return PlantConfig(substep_s=substep, disturbances=dist, engine=engine)

