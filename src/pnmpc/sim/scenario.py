"""Scenario files: what to fly, with which platform, camera, predictor and controller.

A scenario is a YAML file (``docs/formats.md``, "Scenario file") loaded with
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
      qp_solver: partial_condensing_hpipm      # optional, pnmpc.QPSolver values (names still read)
      nlp_solver: sqp_rti                      # optional, pnmpc.NLPSolver values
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
      mass_scale: 1.0                 # also thrust_coefficient_scale, drag_coefficient_scale, rotor_inertia_scale
      inertia_scale: 1.0              # one value or three
      linear_drag: 0.0                # N s/m, one value or three (body frame)
      rotor_inertia_effects: false
      gust: {start_s: 5.0, duration_s: 0.5, force: [3, 0, 0]}
      estimate_noise: {position: 0.0, velocity: 0.0, attitude: 0.0, angular_rate: 0.0, thrust: 0.0}
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .._bounds import MAX_RUN_STEPS, MIN_RUN_STEPS, FieldValueError
from .._fields import check_fields, check_value, field_specs, not_a_key, quantity, record
from .._yaml_io import is_file, parse_yaml, read_text_file
from ..errors import ScenarioError
from ..model import c_beta_from_pose
from ..platform import Platform
from .motions import Motion
from .scenario_records import (  # the section records, importable from here as before
    SCENARIO_SLACK_L1,
    SCENARIO_SLACK_L2,
    SCENARIO_TERMINAL_SCALE,
    CameraConfig,
    ControllerConfig,
    InitialState,
    PlantConfig,
    PredictorConfig,
    ReferenceConfig,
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
    "Scenario",
    "builtin_scenarios",
]


# --------------------------------------------------------------------------- scenario


@record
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
    source: str = not_a_key()
    platform: Platform
    duration_s: float = quantity("duration_s")
    control_rate_hz: float = quantity("control_rate_hz")
    seed: int = quantity("seed")
    camera: CameraConfig
    features: tuple[Motion, ...]
    feature_specs: tuple[Mapping[str, Any], ...] = not_a_key(compare=False)
    reference: ReferenceConfig
    controller: ControllerConfig
    initial: InitialState
    predictor: PredictorConfig
    plant: PlantConfig

    def __post_init__(self) -> None:
        check_fields(self, error=ScenarioError)

    # ------------------------------------------------------------ loading
    @classmethod
    def load(cls, name_or_path: str | Path) -> Scenario:
        """Load a built-in scenario by name, or a scenario file.

        Parameters
        ----------
        name_or_path : str or Path
            A built-in name (:func:`builtin_scenarios`; an existing file of that name wins) or a scenario
            file (regular, at most 1 MiB of UTF-8); its relative platform path resolves from its folder.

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
    def from_yaml_text(cls, text: str | bytes, source: str = "<string>", base_dir: Path | None = None) -> Scenario:
        """Parse YAML text (safe loader, bounded: :func:`pnmpc._yaml_io.load_yaml`) and validate it.

        ``text`` may also be UTF-8 ``bytes``.  ``base_dir`` is where relative
        platform paths resolve (the scenario file's folder); None means the
        current directory.

        Parameters
        ----------
        text : str or bytes
            The YAML document (bytes: UTF-8); at most 1 MiB.
        source : str, optional
            Name of the document in error messages and :attr:`source`.
        base_dir : Path, optional
            Folder of relative platform paths; None: the current directory.

        Raises
        ------
        ScenarioError
            If the YAML is malformed, exceeds a limit, or the scenario is invalid.
        PlatformError
            If the platform file it names is invalid.
        """
        data = parse_yaml(text, source, ScenarioError)  # the safe loader, refusing duplicate keys
        return cls.from_dict(data, source=source, base_dir=base_dir)

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>", base_dir: Path | None = None) -> Scenario:
        """Validate a mapping with the scenario file's keys.

        Parameters
        ----------
        data : mapping
            The parsed document (``docs/formats.md``, "Scenario file"); None is refused as empty.
        source, base_dir : str and Path, optional
            As in :meth:`from_yaml_text` (here ``source`` defaults to ``"<dict>"``).

        Raises
        ------
        ScenarioError, PlatformError
            As :meth:`from_yaml_text`.
        """
        from ._scenario_parser import ScenarioParser

        return ScenarioParser(source, base_dir).parse(data)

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
        """True ``[M_j, M_j_dot]`` of every feature at ``t``, shape (P, 6).

        Parameters
        ----------
        t : float
            Time, s.
        """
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
    ) -> Scenario:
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
        for name, flag, value in (("duration_s", "duration", duration), ("seed", "seed", seed)):
            if value is None:
                continue
            try:
                changes[name] = check_value(field_specs(Scenario)[name], value, name)
            except FieldValueError as exc:
                raise ScenarioError(f"{self.source}: override '{flag}' (--{flag}): {exc.reason}") from None
        problem = steps_problem(changes.get("duration_s", self.duration_s), self.control_rate_hz)
        if problem:
            raise ScenarioError(f"{self.source}: override 'duration' (--duration): {problem}")
        if perception is not None:
            changes["controller"] = replace(self.controller, perception=bool(perception))
        out = replace(self, **changes)
        if platform is not None:
            check_features_visible(out, self.source)
            check_fov_margin(out, self.source)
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


def steps_problem(duration_s: float, rate_hz: float) -> str | None:
    """Why ``duration_s`` at ``rate_hz`` is too long or too short a run, or None."""
    steps = duration_s * rate_hz
    if steps < MIN_RUN_STEPS - 1e-9:  # as the hint says: duration_s >= MIN_RUN_STEPS / rate_hz
        return (
            f"duration_s * control_rate_hz = {duration_s:g} s * {rate_hz:g} Hz = {steps:.4g} control steps; "
            f"at least {MIN_RUN_STEPS} (duration_s >= {MIN_RUN_STEPS / rate_hz:g} s at {rate_hz:g} Hz)"
        )
    if steps > MAX_RUN_STEPS:
        return (
            f"duration_s * control_rate_hz = {duration_s:g} s * {rate_hz:g} Hz = {steps:.4g} control steps; "
            f"at most {MAX_RUN_STEPS} (e.g. {MAX_RUN_STEPS / rate_hz:g} s at {rate_hz:g} Hz)"
        )
    return None


def check_fov_margin(scenario: Scenario, source: str) -> None:
    """``controller.fov_margin_deg`` leaves the controller a cone (:meth:`ControllerConfig.controller_platform`)."""
    try:
        scenario.controller.controller_platform(scenario.platform)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None


def check_features_visible(scenario: Scenario, source: str) -> None:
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
