"""The physical range of every number of the platform and scenario files, declared once, and its checks.

Each entry of :data:`BOUNDS` is a :class:`Bound`: an interval and its unit.
The file parsers (:mod:`pnmpc.platform`, :mod:`pnmpc.sim.scenario`, through
:meth:`pnmpc._keyed_parser.KeyedParser.quantity`), the records' fields
(:mod:`pnmpc._fields`) and the option records of :mod:`pnmpc.options` look
their ranges up here, so a value is refused with the same range wherever it
comes from, and a message always shows the unit, e.g.
``must be in [0.001, 1000] kg, got 1e+308``.  :func:`check_number` is the
one check of a number, :func:`vector3` the one check of a vector.

The ranges are wide: everything a real multirotor, camera or test run needs
fits, but nothing that overflows the floating-point arithmetic of the model,
the hover computation (SciPy/LAPACK) or the run-length preallocation does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = [
    "BOUNDS",
    "MAX_FEATURES",
    "MAX_RUN_STEPS",
    "MIN_RUN_STEPS",
    "Bound",
    "FieldValueError",
    "argument_reason",
    "bound",
    "check_argument",
    "check_number",
    "vector3",
]


@dataclass(frozen=True)
class Bound:
    """An interval of allowed values with its unit.

    Attributes
    ----------
    lo, hi : float
        Ends of the interval.
    unit : str
        SI unit (``""`` for a pure number).
    lo_open, hi_open : bool
        Whether the end itself is excluded.
    integer : bool
        Only whole numbers (an ``int`` in the file) are allowed.
    """

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def contains(self, x: int | float) -> bool:
        """Whether ``x`` (an int of any size, or a finite float) lies in the interval.

        Comparisons of ``int`` with ``float`` are exact in Python: a huge
        integer is compared without being converted to a float.
        """
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return bool(above and below)

    def text(self) -> str:
        """The interval and its unit, e.g. ``"(0, 90) deg"`` or ``"[0.001, 1000] kg"``."""
        interval = f"{'(' if self.lo_open else '['}{_num(self.lo)}, {_num(self.hi)}{')' if self.hi_open else ']'}"
        what = "an integer in " if self.integer else ""
        return f"{what}{interval}{' ' + self.unit if self.unit else ''}"


def _num(x: float) -> str:
    if isinstance(x, int) and not isinstance(x, bool):  # exact: the seed's 2^63 - 1, not 9.22337e+18
        return str(x)
    if math.isinf(x):
        return "-inf" if x < 0 else "inf"
    if float(x).is_integer() and abs(x) < 1e7:
        return str(int(x))
    return f"{x:.6g}"


TWO_PI = 2.0 * math.pi

#: Any finite number (a check of type and finiteness only).
FINITE = Bound(-math.inf, math.inf)
#: Any finite number > 0.
POSITIVE = Bound(0.0, math.inf, lo_open=True)

#: Most control steps of one run (``duration_s * control_rate_hz``): 5000 s at 200 Hz.
MAX_RUN_STEPS = 1_000_000
#: Fewest control steps of one run (one step has no sampled period: its summary could not say how long it ran).
MIN_RUN_STEPS = 2
#: Most features (markers) one NMPC is built for: the parameter vector and the C step's buffers grow with it.
MAX_FEATURES = 16

# Platform file: see docs/formats.md "Platform file".  Per-rotor propeller keys
# use the propeller name (e.g. "speed_max"), whether they sit in `propeller` or
# in a rotor.
_PLATFORM = {
    "mass": Bound(1e-3, 1e3, "kg"),
    "gravity": Bound(0.1, 100.0, "m/s^2"),
    "inertia": Bound(-1e3, 1e3, "kg m^2"),  # each entry; the matrix must also be positive definite
    "inertia_eigenvalue": Bound(1e-9, 1e3, "kg m^2"),  # smallest principal moment
    "thrust_coefficient": Bound(1e-12, 1.0, "N/(rad/s)^2"),
    "drag_coefficient": Bound(1e-14, 1.0, "N m/(rad/s)^2"),
    "rotor_inertia": Bound(1e-12, 1.0, "kg m^2"),
    "speed_min": Bound(0.0, 1e5, "rad/s"),
    "speed_max": Bound(1.0, 1e5, "rad/s"),
    "torque_min": Bound(-100.0, 100.0, "N m"),
    "torque_max": Bound(-100.0, 100.0, "N m"),
    "rotor_position": Bound(-10.0, 10.0, "m"),  # within 10 m of the centre of mass, per axis
    "rotor_axis": Bound(-1e3, 1e3, "(normalised on load)"),
    "rotor_count": Bound(4, 64, "rotors", integer=True),
    "sensor_position": Bound(-10.0, 10.0, "m"),
    "sensor_rotation_deg": Bound(-360.0, 360.0, "deg"),
    "fov_half_angle_deg": Bound(0.0, 90.0, "deg", lo_open=True, hi_open=True),
    "image_size": Bound(1, 100_000, "px"),  # and a whole number
    "focal_length": Bound(1.0, 1e6, "px"),
    "principal_point": Bound(-1e6, 1e6, "px"),
}

# Scenario file: keys as they are written, dotted (docs/formats.md "Scenario file").
_SCENARIO = {
    "duration_s": Bound(0.0, 3600.0, "s", lo_open=True),
    "control_rate_hz": Bound(10.0, 2000.0, "Hz"),
    "seed": Bound(0, 2**63 - 1, "", integer=True),
    "camera.rate_hz": Bound(0.1, 1000.0, "Hz"),
    "camera.latency_s": Bound(0.0, 1.0, "s"),
    "camera.pixel_noise": Bound(0.0, 100.0, "px"),
    "camera.dropout": Bound(0.0, 1.0, "", hi_open=True),
    "camera.tag_size_m": Bound(1e-3, 10.0, "m"),
    "camera.render_scale": Bound(0.05, 4.0, ""),
    "feature_count": Bound(1, MAX_FEATURES, "features", integer=True),
    # feature motions (pnmpc.sim.motions), per key of a `features` entry
    "features.position": Bound(-1e3, 1e3, "m"),
    "features.start": Bound(-1e3, 1e3, "m"),
    "features.end": Bound(-1e3, 1e3, "m"),
    "features.center": Bound(-1e3, 1e3, "m"),
    "features.speed_start_mps": Bound(0.0, 100.0, "m/s", lo_open=True),
    "features.speed_end_mps": Bound(0.0, 100.0, "m/s", lo_open=True),
    "features.speed_mps": Bound(0.0, 100.0, "m/s", lo_open=True),
    "features.ramp_time_s": Bound(0.0, 3600.0, "s"),
    "features.radius": Bound(1e-3, 1e3, "m"),
    "features.size": Bound(1e-3, 1e3, "m"),
    "features.period_s": Bound(0.01, 3600.0, "s"),
    "features.phase_deg": Bound(-360.0, 360.0, "deg"),
    "reference.offset": Bound(-100.0, 100.0, "m"),
    "reference.position": Bound(-1e3, 1e3, "m"),
    "reference.yaw": Bound(-TWO_PI, TWO_PI, "rad"),
    "reference.yaw_deg": Bound(-360.0, 360.0, "deg"),
    "reference.feature": Bound(0, MAX_FEATURES - 1, "(feature index)", integer=True),
    # also the ranges of NMPC(n_features=, horizon_steps=, horizon_s=) (pnmpc.controller)
    "controller.n_features": Bound(0, MAX_FEATURES, "features", integer=True),
    "controller.horizon_steps": Bound(2, 500, "steps", integer=True),
    "controller.horizon_s": Bound(0.0, 60.0, "s", lo_open=True),
    "controller.horizon_motor_factor": Bound(0.0, 10.0, "rotor time constants"),
    # At most: the sensor's half-angle less MIN_CONTROLLER_FOV_DEG (ControllerConfig.controller_platform).
    "controller.fov_margin_deg": Bound(0.0, 60.0, "deg"),
    # controller.slack_l1, slack_l2: the option records' ranges ("options.slack_l1", below).
    "initial.position": Bound(-1e3, 1e3, "m"),
    "initial.velocity": Bound(-50.0, 50.0, "m/s"),
    "initial.attitude": Bound(-TWO_PI, TWO_PI, "rad"),
    "initial.attitude_deg": Bound(-360.0, 360.0, "deg"),
    "predictor.process_noise": Bound(1e-9, 1e9, "m^2/s^3 (CV) or m^2/s^5 (CA)"),
    "predictor.initial_position_std_m": Bound(1e-6, 1e3, "m"),
    "predictor.lost_after_s": Bound(0.0, 3600.0, "s", lo_open=True),
    "predictor.preview_s": Bound(0.0, 60.0, "s", lo_open=True),
    "plant.substep_s": Bound(1e-5, 1e-3, "s"),
    "plant.mass_scale": Bound(0.1, 10.0, ""),
    "plant.thrust_coefficient_scale": Bound(0.1, 10.0, ""),
    "plant.drag_coefficient_scale": Bound(0.1, 10.0, ""),
    "plant.rotor_inertia_scale": Bound(0.1, 10.0, ""),
    "plant.inertia_scale": Bound(0.1, 10.0, ""),
    "plant.linear_drag": Bound(0.0, 100.0, "N s/m"),
    "plant.gust.start_s": Bound(0.0, 3600.0, "s"),
    "plant.gust.duration_s": Bound(0.0, 3600.0, "s", lo_open=True),
    "plant.gust.force": Bound(-1e3, 1e3, "N"),
    "plant.estimate_noise.position": Bound(0.0, 10.0, "m"),
    "plant.estimate_noise.velocity": Bound(0.0, 10.0, "m/s"),
    "plant.estimate_noise.attitude": Bound(0.0, 1.0, "rad"),
    "plant.estimate_noise.angular_rate": Bound(0.0, 10.0, "rad/s"),
    "plant.estimate_noise.thrust": Bound(0.0, 100.0, "N"),
}

# Option records (pnmpc.options), per field; the scenario keys controller.weights.*,
# controller.c_beta_weight.* and controller.slack_l1/slack_l2 use them too.  Every
# real-valued option has a finite, physical range, checked before any code is
# generated (an infinite control period once reached the C step and crashed it).
_OPTIONS = {
    # FormulationOptions
    "options.tilt_limit_rad": Bound(0.1, 1.55, "rad", hi_open=True),  # and < max_abs_attitude_rad
    "options.tilt_weight": Bound(0.0, 1e9, "1/(unit of cosine)^2/s", lo_open=True),
    "options.qp_solver_cond_n": Bound(1, 500, "blocks", integer=True),
    "options.qp_solver_iter_max": Bound(1, 1000, "iterations", integer=True),
    "options.qp_tol": Bound(0.0, 1.0, "", lo_open=True),
    "options.sqp_max_iter": Bound(1, 1000, "iterations", integer=True),
    "options.sqp_tol": Bound(0.0, 1.0, "", lo_open=True),
    "options.levenberg_marquardt": Bound(0.0, 1e6, ""),
    "options.control_period_s": Bound(1e-4, 1.0, "s", lo_open=True),
    "options.max_abs_attitude_rad": Bound(0.0, 1.55, "rad", lo_open=True),
    "options.max_speed_mps": Bound(0.0, 1000.0, "m/s", lo_open=True),
    "options.max_rate_radps": Bound(0.0, 1000.0, "rad/s", lo_open=True),
    # RuntimeOptions
    "options.slack_l1": Bound(0.0, 1e9, "(weight)", lo_open=True),
    "options.slack_l2": Bound(0.0, 1e9, "(weight)", lo_open=True),
    "options.qp_mu0": Bound(0.0, 1e6, "", lo_open=True),
    "options.max_consecutive_failures": Bound(1, 1000, "steps", integer=True),
    # CostWeights, CBetaWeightLaw
    "weights.position": Bound(0.0, 1e9, "1/m^2"),
    "weights.velocity": Bound(0.0, 1e9, "s^2/m^2"),
    "weights.attitude": Bound(0.0, 1e9, "1/rad^2"),
    "weights.angular_rate": Bound(0.0, 1e9, "s^2/rad^2"),
    "weights.acceleration": Bound(0.0, 1e9, "s^4/m^2"),
    "weights.angular_acceleration": Bound(0.0, 1e9, "s^4/rad^2"),
    "weights.input_rate": Bound(1e-12, 1e9, "(s/N)^2"),
    "weights.terminal_scale": Bound(0.0, 1e6, "(factor)"),
    "c_beta_weight.low": Bound(0.0, 1e9, "(weight)"),
    "c_beta_weight.high": Bound(0.0, 1e9, "(weight)"),
    "c_beta_weight.high_until_fraction": Bound(0.0, 1.0, "(fraction of [cos(alpha), 1])"),
    "c_beta_weight.low_from_fraction": Bound(0.0, 1.0, "(fraction of [cos(alpha), 1])"),
}

#: Every bound, by name.
BOUNDS: dict[str, Bound] = {**_PLATFORM, **_SCENARIO, **_OPTIONS}


def bound(name: str) -> Bound:
    """The bound called ``name`` (a key of :data:`BOUNDS`)."""
    return BOUNDS[name]


def check_number(value: Any, b: Bound) -> tuple[float | None, str | None]:
    """Check a raw value against ``b`` without ever overflowing.

    Returns
    -------
    (float, None)
        The value as a float when it is a number inside the bound.
    (None, str)
        Otherwise, the reason, e.g. ``"must be a number in [0.001, 1000] kg"``
        (the caller appends what it got).
    """
    import numpy as np

    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None, f"must be {'an integer' if b.integer else 'a number'} in {_interval(b)}"
    if isinstance(value, (np.integer, np.floating)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None, f"must be a finite number in {_interval(b)}"
    if b.integer and not isinstance(value, int):
        return None, f"must be an integer in {_interval(b)}"
    if not b.contains(value):
        return None, f"must be {'an integer in' if b.integer else 'in'} {_interval(b)}"
    return float(value), None


def _interval(b: Bound) -> str:
    text = b.text()
    return text[len("an integer in ") :] if b.integer else text


def check_argument(name: str, value: Any, key: str) -> None:
    """Refuse a plain argument (not a record field) outside the bound ``key``, e.g. ``NMPC(horizon_steps=...)``.

    Raises
    ------
    pnmpc.ControllerArgumentError
        ``"<name> must be a number in (0, 60] s, got 0"`` (``"an integer in ..."`` for an integer bound).
    """
    from .errors import ControllerArgumentError

    b = BOUNDS[key]
    if check_number(value, b)[1] is not None:
        reason = argument_reason(b, value)
        raise ControllerArgumentError(f"{name} {reason}", field=name, reason=reason)


def argument_reason(b: Bound, value: Any) -> str:
    """Why an argument (or an option) is refused: ``"must be a number in (0, 60] s, got 0"``."""
    from .errors import short_repr

    return f"must be {b.text() if b.integer else 'a number in ' + b.text()}, got {short_repr(value)}"


# --------------------------------------------------------------------------- value checks


class FieldValueError(ValueError):
    """One field's value is refused; ``field`` is the field (``name[i]`` for an entry), ``reason`` the rest."""

    def __init__(self, field_name: str, reason: str):
        super().__init__(f"{field_name}: {reason}")
        self.field = field_name
        self.reason = reason


def vector3(value: Any, b: Bound | str, name: str, *, scalar_ok: bool = False, length: int = 3) -> tuple[float, ...]:
    """``length`` numbers (a list, tuple or 1-D array), each in ``b``, as a tuple of float.

    The one vector check of pnmpc's records and parsers.

    Parameters
    ----------
    value : object
        What the caller gave.
    b : Bound or str
        The range of each entry (or its name in :data:`BOUNDS`).
    name : str
        The field (or key), for the message.
    scalar_ok : bool
        One number stands for ``length`` equal entries.

    Raises
    ------
    FieldValueError
        Naming ``name`` (the whole vector) or ``name[i]`` (one entry).
    """
    import numpy as np

    from .errors import short_repr

    b = BOUNDS[b] if isinstance(b, str) else b
    is_number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if scalar_ok and is_number:
        x, reason = check_number(value, b)
        if reason is not None:
            raise FieldValueError(name, f"{reason}, got {short_repr(value)}")
        return (x,) * length  # type: ignore[return-value]
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = list(value)
    if not isinstance(value, (list, tuple)) or len(value) != length:
        what = f"a number or a list of {length} numbers" if scalar_ok else f"a list of {length} numbers"
        raise FieldValueError(name, f"must be {what} in {b.text()}, got {short_repr(value)}")
    out: list[float] = []
    for i, v in enumerate(value):
        x, reason = check_number(v, b)
        if x is None:
            raise FieldValueError(f"{name}[{i}]", f"{reason}, got {short_repr(v)}")
        out.append(x)
    return tuple(out)
