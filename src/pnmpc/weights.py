"""The cost's weights: the output weights of eq. 14a and the adaptive ``c_beta`` weight of eq. 12.

Both are run-time options of the generated solver (:class:`pnmpc.options.RuntimeOptions`):
a sweep over them builds one solver.  The weight law is defined once, here, as
a CasADi expression (:func:`c_beta_weight_of_levels`) that the C step compiles
with the law's four numbers as inputs, and that :class:`CBetaWeightLaw` and the
plots evaluate on arrays.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ._fields import check_fields, field_specs, quantity, record, record_error

__all__ = [
    "CBetaWeightLaw",
    "CostWeights",
    "c_beta_weight",
    "c_beta_weight_levels",
    "c_beta_weight_of_levels",
    "c_beta_weight_values",
]


@record
class CostWeights:
    """Diagonal weights ``Q`` of the output error (eq. 14a), per component.

    Units are those of the inverse squared error, e.g. 1/m^2 for position
    (each field's range and unit: ``weights.<field>`` in
    :data:`pnmpc._bounds.BOUNDS`).  acados integrates each stage cost over its
    interval (it scales it by ``dt``), so stage weights are per second of
    horizon; the terminal cost, ``terminal_scale`` times the stage's output
    weights (the ``c_beta`` and tilt terms' too, without the input term), is
    not scaled.

    The 3-vector fields, in their order here, are the diagonal of
    :meth:`reference_diagonal`.

    Attributes
    ----------
    position : tuple of 3 float
        On ``p - p_ref`` in W, x y z, 1/m^2 (file key `controller.weights.position`, docs/formats.md).
    velocity : tuple of 3 float
        On ``v - v_ref`` in W, x y z, s^2/m^2 (file key `controller.weights.velocity`, docs/formats.md).
    attitude : tuple of 3 float
        On ``eta - eta_ref`` (not wrapped), roll pitch yaw, 1/rad^2 (file key `controller.weights.attitude`,
        docs/formats.md).
    angular_rate : tuple of 3 float
        On ``omega - omega_ref`` in B, s^2/rad^2 (file key `controller.weights.angular_rate`, docs/formats.md).
    acceleration : tuple of 3 float
        On the model's ``v_dot - acc_ref`` in W, s^4/m^2 (file key `controller.weights.acceleration`,
        docs/formats.md).
    angular_acceleration : tuple of 3 float
        On ``omega_dot - omega_dot_ref`` in B, s^4/rad^2 (file key `controller.weights.angular_acceleration`,
        docs/formats.md).
    input_rate : float
        On each ``gamma_dot``, (s/N)^2, whatever the decision variable; stage nodes only
        (file key `controller.weights.input_rate`, docs/formats.md).
    terminal_scale : float
        Node N's weights are this times the stage's, ``c_beta`` and tilt terms included, without the input term
        (file key `controller.weights.terminal_scale`, docs/formats.md).
    """

    position: tuple[float, float, float] = quantity("weights.position", default=(60.0, 60.0, 80.0), length=3)
    velocity: tuple[float, float, float] = quantity("weights.velocity", default=(3.0, 3.0, 3.0), length=3)
    # Attitude, rate and angular acceleration weights keep the plans smooth:
    # with them low, the linearised FoV constraint invites large attitude
    # wiggles that a single RTI step cannot follow (seen as oscillation).
    # (roll, pitch, yaw)
    attitude: tuple[float, float, float] = quantity("weights.attitude", default=(3.0, 3.0, 10.0), length=3)
    angular_rate: tuple[float, float, float] = quantity("weights.angular_rate", default=(1.0, 1.0, 1.0), length=3)
    acceleration: tuple[float, float, float] = quantity("weights.acceleration", default=(0.05, 0.05, 0.05), length=3)
    angular_acceleration: tuple[float, float, float] = quantity(
        "weights.angular_acceleration", default=(1e-2, 1e-2, 1e-2), length=3
    )
    # Not in the paper: u does not enter y, so without this the QP Hessian is
    # singular in u.  Tiny, so that it only regularises.  On gamma_dot.
    input_rate: float = quantity("weights.input_rate", default=1e-4)
    terminal_scale: float = quantity("weights.terminal_scale", default=2.0)  # terminal = terminal_scale * stage

    def __post_init__(self) -> None:
        """Check every field against its range and normalise it to float (:func:`pnmpc._fields.check_fields`).

        Raises
        ------
        ControllerArgumentError
            Naming the field, e.g. ``CostWeights.position[1]: must be a finite number in [0, 1e+09] 1/m^2, got nan``.
        """
        check_fields(self)

    def reference_diagonal(self) -> np.ndarray:
        """The 18 weights of ``[p, v, eta, omega, acc, omega_dot]``: the 3-vector fields in order."""
        return np.concatenate(
            [getattr(self, name) for name, spec in field_specs(self).items() if spec.length == 3]
        ).astype(float)


@record
class CBetaWeightLaw:
    """Piecewise-linear adaptive weight ``q_cbeta(c_beta)`` (eq. 12, Fig. 2).

    The weight is ``high`` for ``c_beta <= c_high`` (near the FoV border),
    ``low`` for ``c_beta >= c_low`` (near the centre) and linear in between.
    The breakpoints are given as fractions of ``[cos(alpha), 1]``:
    ``c = cos(alpha) + fraction * (1 - cos(alpha))``.

    Attributes
    ----------
    low : float
        The weight for ``c_beta >= c_low``, near the FoV's centre; at most ``high``
        (file key `controller.c_beta_weight.low`, docs/formats.md).
    high : float
        The weight for ``c_beta <= c_high``, near the FoV's border (file key `controller.c_beta_weight.high`,
        docs/formats.md).
    high_until_fraction : float
        ``c_high``'s place in ``[cos(alpha), 1]``; below ``low_from_fraction``
        (file key `controller.c_beta_weight.high_until_fraction`, docs/formats.md).
    low_from_fraction : float
        ``c_low``'s place in ``[cos(alpha), 1]`` (file key `controller.c_beta_weight.low_from_fraction`,
        docs/formats.md).
    """

    low: float = quantity("c_beta_weight.low", default=2.0)  # weight near the centre of the FoV
    high: float = quantity("c_beta_weight.high", default=400.0)  # weight near the border of the FoV
    high_until_fraction: float = quantity("c_beta_weight.high_until_fraction", default=0.3)  # c_high
    low_from_fraction: float = quantity("c_beta_weight.low_from_fraction", default=0.8)  # c_low

    def __post_init__(self) -> None:
        """Check the fields (ranges in ``pnmpc._bounds``; ``low <= high``; ordered breakpoints).

        Raises
        ------
        ControllerArgumentError
            Naming the field.
        """
        check_fields(self)
        if not self.low <= self.high:
            raise record_error(self, "low", f"must be <= high ({self.high:g}), got {self.low:g}")
        if not self.high_until_fraction < self.low_from_fraction:
            reason = (
                "need 0 <= high_until_fraction < low_from_fraction <= 1, got "
                f"{self.high_until_fraction:g} and {self.low_from_fraction:g}"
            )
            raise record_error(self, "high_until_fraction", reason)

    def breakpoints(self, cos_alpha: float) -> tuple[float, float]:
        """The breakpoints ``(c_high, c_low)`` of the law, as cosines.

        Parameters
        ----------
        cos_alpha : float
            Cosine of the sensor's FoV half-angle (not checked).

        Returns
        -------
        tuple of float
            ``cos_alpha + fraction * (1 - cos_alpha)`` for ``high_until_fraction`` and ``low_from_fraction``.
        """
        span = 1.0 - cos_alpha
        return cos_alpha + self.high_until_fraction * span, cos_alpha + self.low_from_fraction * span

    def __call__(self, c_beta: np.ndarray, cos_alpha: float) -> np.ndarray:
        """Weights for an array of ``c_beta`` values (same shape): :func:`c_beta_weight_values`."""
        return c_beta_weight_values(self, cos_alpha, c_beta)


def c_beta_weight_levels(law: CBetaWeightLaw, cos_alpha: float) -> np.ndarray:
    """``[low, high, c_high, c_low]``: the numbers that define the weight law for a FoV of ``cos_alpha``.

    Parameters
    ----------
    law : CBetaWeightLaw
    cos_alpha : float
        Cosine of the FoV half-angle.

    Returns
    -------
    ndarray, shape (4,)
    """
    c_high, c_low = law.breakpoints(cos_alpha)
    return np.array([law.low, law.high, c_high, c_low], dtype=float)


def c_beta_weight_of_levels(levels, c_beta):
    """The adaptive weight ``q(c_beta)`` of eq. 12 / Fig. 2 for ``levels = [low, high, c_high, c_low]``.

    ``high`` up to the breakpoint ``c_high``, ``low`` from ``c_low`` on,
    linear in between; elementwise in ``c_beta``.  ``levels`` may be symbols:
    the C step compiles ``sqrt`` of it with the levels as an input, read
    from the step buffer (see :func:`pnmpc.ocp.batched_step_sources`), so a
    change of the law builds no new solver.

    Parameters
    ----------
    levels : sequence of 4 numbers or SX
        ``[low, high, c_high, c_low]`` (:func:`c_beta_weight_levels`).
    c_beta : SX, DM or float
        Cosines of the angle between the optical axis and the feature.
    """
    lo, hi, c_high, c_low = (levels[i] for i in range(4))
    ramp = hi + (lo - hi) * (c_beta - c_high) / (c_low - c_high)
    return ca.if_else(c_beta <= c_high, hi, ca.if_else(c_beta >= c_low, lo, ramp))


def c_beta_weight(law: CBetaWeightLaw, cos_alpha: float, c_beta):
    """:func:`c_beta_weight_of_levels` of ``law`` (SX/DM, elementwise).

    Parameters
    ----------
    law : CBetaWeightLaw
    cos_alpha : float
        Cosine of the FoV half-angle.
    c_beta : SX, DM or float
        Cosines of the angle between the optical axis and the feature.
    """
    return c_beta_weight_of_levels([float(v) for v in c_beta_weight_levels(law, cos_alpha)], c_beta)


def c_beta_weight_values(law: CBetaWeightLaw, cos_alpha: float, c_beta) -> np.ndarray:
    """:func:`c_beta_weight` on an array of cosines (any shape).

    Parameters
    ----------
    law : CBetaWeightLaw
    cos_alpha : float
        Cosine of the FoV half-angle.
    c_beta : array_like
        Cosines, any shape; the result has the same shape.
    """
    cb = np.asarray(c_beta, float)
    flat = cb.reshape(-1)
    if flat.size == 0:
        return np.zeros(cb.shape)
    sym = ca.SX.sym("c_beta")
    f = ca.Function("q", [sym], [c_beta_weight(law, cos_alpha, sym)]).map(flat.size)
    return np.asarray(f(flat[None, :])).reshape(cb.shape)
