"""Options of the NMPC: solver choices and settings (the cost weights: :mod:`pnmpc.weights`).

Every choice is an Enum and every option a frozen dataclass field.  The
options are two records, split by what a change costs:
:class:`FormulationOptions` shapes the generated solver (its fields are the
cache key's part), :class:`RuntimeOptions` is read at run time;
:class:`NMPCOptions` holds one of each.

In files a choice is spelled by :func:`choice_text` (its lower-case value,
e.g. ``qp_solver: partial_condensing_hpipm``); :func:`parse_choice` also
reads the member names of earlier files (``PARTIAL_CONDENSING_HPIPM``).
"""

from __future__ import annotations

import enum
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar

from ._choices import (
    CostModule,
    FovConstraint,
    HPIPMMode,
    InputBounds,
    InputVariable,
    Integrator,
    NLPSolver,
    QPSolver,
    QPWarmStart,
    RiccatiAlgorithm,
    RTIDriver,
    StepBinding,
    WarmStart,
    choice_text,
    parse_choice,
)
from ._fields import check_fields, flag, quantity, record, record_error
from .errors import ControllerArgumentError, short_repr
from .weights import CBetaWeightLaw, CostWeights

__all__ = [
    "COMPILE_FLAGS_ENV",
    "DEFAULT_COMPILE_FLAGS",
    "CBetaWeightLaw",
    "CostModule",
    "CostWeights",
    "FormulationOptions",
    "FovConstraint",
    "HPIPMMode",
    "InputBounds",
    "InputVariable",
    "Integrator",
    "NLPSolver",
    "NMPCOptions",
    "QPSolver",
    "QPWarmStart",
    "RTIDriver",
    "RiccatiAlgorithm",
    "RuntimeOptions",
    "StepBinding",
    "WarmStart",
    "choice_text",
    "parse_choice",
]


_COMPILE_FLAGS = re.compile(r"-[A-Za-z0-9=._+-]+( -[A-Za-z0-9=._+-]+)*")
#: The environment variable that, when set, replaces ``-O2`` as the default of
#: :attr:`FormulationOptions.compile_flags` (a machine-wide choice).  The cache key holds the
#: flags' text, not the CPU: with ``-march=native``, give each kind of machine its own cache.
#: The tests build at ``-O0``: about 4x faster to compile, and the same numbers, since the solver
#: is compiled with ``-std=c99`` (no FMA contraction) and no ``-ffast-math``
#: (tests/test_controller.py checks it).
COMPILE_FLAGS_ENV = "PNMPC_COMPILE_FLAGS"
DEFAULT_COMPILE_FLAGS = "-O2"


def _default_compile_flags() -> str:
    value = os.environ.get(COMPILE_FLAGS_ENV)
    if value is None:
        return DEFAULT_COMPILE_FLAGS
    if not _COMPILE_FLAGS.fullmatch(value):
        raise ControllerArgumentError(
            f"environment variable {COMPILE_FLAGS_ENV} must be compiler options such as '-O2' "
            f"(dash-prefixed words of letters, digits and = . _ + -), got {short_repr(value)}"
        )
    return value


@record
class FormulationOptions:
    """What shapes the generated solver: every field is part of its cache key.

    The OCP's cost and constraints, the QP and NLP solvers' compiled
    settings, the guards compiled into the C step (the state range, the
    control period of the motor commands).  Changing any of them builds (or
    loads) another solver.  The numbers' ranges: ``options.<field>`` in
    :data:`pnmpc._bounds.BOUNDS`, checked on construction.

    ``compile_flags`` (the generated code's compiler options) defaults to
    ``-O2``, or to ``$PNMPC_COMPILE_FLAGS`` (:data:`COMPILE_FLAGS_ENV`) when
    that is set; an invalid value of the variable is refused, naming it.

    Attributes
    ----------
    perception : bool
        The FoV constraint and the ``c_beta`` cost term are in the OCP (default True); False drops both
        (the ablation), and the C step then writes no adaptive ``c_beta`` weights.
    input_bounds : InputBounds
        What bounds the thrust rates (default ``InputBounds.MOTOR_TORQUE``: the motor's torque range, eq. 9);
        ``CONSTANT`` (eq. 14f, eq. 9 frozen at hover) needs the decision variable ``THRUST_RATE``.
    input_variable : InputVariable or None
        The OCP's decision variable ``u`` (default None: ``MOTOR_TORQUE`` with ``InputBounds.MOTOR_TORQUE``,
        ``THRUST_RATE`` with ``CONSTANT``; :attr:`decision_variable` resolves it).
    fov_constraint : FovConstraint
        How the FoV constraint (eq. 11 / 14g) enters, with ``perception`` and P > 0 (default ``FovConstraint.SOFT``:
        slacks penalised by ``slack_l1`` and ``slack_l2``; ``HARD``: an infeasible QP is a QP failure).
    tilt_limit_rad : float
        Tilt of the body's z axis beyond which the cost penalises it, rad (default 1.0, 57 deg); in [0.1, 1.55) rad
        and below ``max_abs_attitude_rad``.
    tilt_weight : float
        Weight of the squared excess ``max(0, cos(tilt_limit_rad) - cos(roll) cos(pitch))`` in the cost,
        1/(unit of cosine)^2/s (default 1e5); in (0, 1e9].
    nlp_solver : NLPSolver
        The outer NLP method (default ``NLPSolver.SQP_RTI``: one SQP iteration a step); ``SQP`` iterates to
        convergence (``sqp_max_iter``, ``sqp_tol``), without the prepare()/feedback() split or ``RTIDriver.LEAN``.
    qp_solver : QPSolver
        The QP solver of each SQP iteration (default ``QPSolver.PARTIAL_CONDENSING_HPIPM``);
        ``FULL_CONDENSING_QPOASES`` (the paper's set-up) takes no ``qp_mu0`` and no ``QPWarmStart.PRIMAL_DUAL``.
    integrator : Integrator
        The discretisation of a shooting interval (default ``Integrator.DISCRETE_RK4``: pnmpc's RK4 as DISCRETE
        dynamics); ``ERK``: acados's 4-stage ERK, the features held at their node position.
    cost_module : CostModule
        How the least-squares cost reaches acados (default ``CostModule.EXTERNAL_GAUSS_NEWTON``: the weights are
        parameters); ``NONLINEAR_LS``: acados forms ``J^T W J``, ``W`` set on the loaded solver.
    qp_solver_cond_n : int or None
        Partial-condensing horizon, blocks, with ``PARTIAL_CONDENSING_HPIPM`` only (default None: ``N / 4``
        rounded, at least 1); an integer in [1, 500], clipped to N.
    qp_solver_iter_max : int
        The QP solver's iteration limit (default 50); an integer in [1, 1000].  With ``SQP_RTI`` a QP that
        reaches it is a failure (``Failure.QP_ITERATION_LIMIT``): the step falls back.
    hpipm_mode : HPIPMMode
        HPIPM's preset (default ``HPIPMMode.SPEED_ABS``: it exits on the duality measure alone);
        ``QPWarmStart.PRIMAL_DUAL`` needs ``SPEED``, ``BALANCE`` or ``ROBUST``.
    qp_tol : float
        The QP solver's tolerance, acados ``qp_tol`` (default 1e-4); in (0, 1].  With ``NLPSolver.SQP`` the QPs
        take ``min(qp_tol, 1e-2 * sqp_tol)``.
    qp_warm_start : QPWarmStart
        What the QP's iterations start from (default ``QPWarmStart.PRIMAL``: the previous QP's primal solution);
        ``PRIMAL_DUAL`` is refused with ``HPIPMMode.SPEED_ABS`` and with ``FULL_CONDENSING_QPOASES``.
    compile_flags : str
        Compiler options of the generated solver's C code (acados ``ext_fun_compile_flags``): dash-prefixed words
        such as ``-O2 -march=native`` (default ``-O2``, or ``$PNMPC_COMPILE_FLAGS`` when that is set).
    qp_ric_alg : RiccatiAlgorithm
        HPIPM's Riccati recursion, the partial condensing's too (default ``RiccatiAlgorithm.SQUARE_ROOT``: needs
        the positive-definite Hessian that Gauss-Newton gives); ``CLASSICAL``.
    sqp_max_iter : int
        SQP iterations a step, with ``NLPSolver.SQP`` only (default 100); an integer in [1, 1000].
    sqp_tol : float
        SQP's tolerance (acados ``tol``), with ``NLPSolver.SQP`` only (default 1e-8); in (0, 1].
    levenberg_marquardt : float
        ``mu`` of the Hessian regularisation ``mu I`` (default 0.0: the Gauss-Newton Hessian is already positive
        definite); in [0, 1e6].
    control_period_s : float or None
        The control period, s: the time step of the motor commands' ``gamma_next`` (compiled), the warm-start shift
        and the fallback plan's shift (default None: one shooting interval ``T / N``); in (1e-4, 1] s.
    max_abs_attitude_rad : float
        A measured ``|roll|`` or ``|pitch|`` at or beyond this is out of range (Euler singularity): the step falls
        back instead of solving, rad (default 1.45); in (0, 1.55] rad.
    max_speed_mps : float
        The same guard on each component of the measured velocity, m/s (default 50.0); in (0, 1000] m/s.
    max_rate_radps : float
        The same guard on each component of the measured angular rate, rad/s (default 60.0); in (0, 1000] rad/s.
    """

    as_option: ClassVar[bool] = True  # errors name the keyword argument (pnmpc._fields.check_fields)

    perception: bool = flag(default=True)  # False drops the FoV constraint and its cost term (ablation)
    input_bounds: InputBounds = InputBounds.MOTOR_TORQUE
    # The decision variable; None: MOTOR_TORQUE with motor-torque bounds, THRUST_RATE with constant ones.
    input_variable: InputVariable | None = None
    fov_constraint: FovConstraint = FovConstraint.SOFT
    # Tilt beyond tilt_limit_rad is penalised (an exterior penalty on cos(tilt),
    # pnmpc.ocp.tilt_excess): when the reference or the marker asks more than the
    # platform can do, the vehicle stays upright and tracking degrades; it also keeps
    # the plans away from the ZYX singularity.
    tilt_limit_rad: float = quantity("options.tilt_limit_rad", default=1.0)  # 57 deg
    tilt_weight: float = quantity("options.tilt_weight", default=1.0e5)  # per (unit of cosine)^2 and second
    nlp_solver: NLPSolver = NLPSolver.SQP_RTI
    qp_solver: QPSolver = QPSolver.PARTIAL_CONDENSING_HPIPM
    integrator: Integrator = Integrator.DISCRETE_RK4
    cost_module: CostModule = CostModule.EXTERNAL_GAUSS_NEWTON
    # Partial condensing horizon (blocks); None: N / 4 rounded (5 at N = 20), so that
    # the cost of a step stays linear in N (a fixed 5 blocks made N = 80 cost 6x N = 20).
    qp_solver_cond_n: int | None = quantity("options.qp_solver_cond_n", default=None, optional=True)
    qp_solver_iter_max: int = quantity("options.qp_solver_iter_max", default=50)
    hpipm_mode: HPIPMMode = HPIPMMode.SPEED_ABS
    # HPIPM tolerance (SPEED_ABS exits on the duality measure alone): 1e-4 takes
    # 3 IPM iterations a step where 1e-6 takes 4, with the same closed loop.
    qp_tol: float = quantity("options.qp_tol", default=1e-4)
    qp_warm_start: QPWarmStart = QPWarmStart.PRIMAL
    # For the generated CasADi functions; default -O2, or $PNMPC_COMPILE_FLAGS (COMPILE_FLAGS_ENV).
    compile_flags: str = field(default_factory=_default_compile_flags)
    qp_ric_alg: RiccatiAlgorithm = RiccatiAlgorithm.SQUARE_ROOT
    sqp_max_iter: int = quantity("options.sqp_max_iter", default=100)  # only for NLPSolver.SQP
    sqp_tol: float = quantity("options.sqp_tol", default=1e-8)  # only for NLPSolver.SQP
    # Hessian regularisation mu*I; the GN Hessian is already PD
    levenberg_marquardt: float = quantity("options.levenberg_marquardt", default=0.0)
    # The control period, s: the motor commands' gamma_next (compiled) and the warm-start
    # shift; None = one shooting interval.
    control_period_s: float | None = quantity("options.control_period_s", default=None, optional=True)
    # a state beyond this is out of range (Euler singularity)
    max_abs_attitude_rad: float = quantity("options.max_abs_attitude_rad", default=1.45)
    max_speed_mps: float = quantity("options.max_speed_mps", default=50.0)
    max_rate_radps: float = quantity("options.max_rate_radps", default=60.0)

    def __post_init__(self) -> None:
        """Check the numbers against their ranges (:func:`pnmpc._fields.check_fields`).

        Raises
        ------
        ControllerArgumentError
            Naming the option, e.g. ``option 'qp_tol' must be a number in (0, 1], got 0``.
        """
        check_fields(self)
        if not self.tilt_limit_rad < self.max_abs_attitude_rad:
            raise record_error(
                self,
                "tilt_limit_rad",
                f"must be < max_abs_attitude_rad ({self.max_abs_attitude_rad:g}) rad, got {self.tilt_limit_rad:g}",
            )

    @property
    def decision_variable(self) -> InputVariable:
        """The OCP's ``u``: ``input_variable``, or the natural one for ``input_bounds`` when it is None."""
        if self.input_variable is not None:
            return self.input_variable
        return (
            InputVariable.MOTOR_TORQUE if self.input_bounds is InputBounds.MOTOR_TORQUE else InputVariable.THRUST_RATE
        )

    def code_key(self) -> str:
        """A stable text of every field (with the decision variable resolved): the cache key's part."""
        return repr(replace(self, input_variable=self.decision_variable))


@record
class RuntimeOptions:
    """What the controller reads at run time: none of it is part of the solver's cache key.

    The cost weights (parameters of the generated solver), the ``c_beta``
    weight law (read by the C step) and the slack weights (set on the loaded
    solver): a sweep over them builds one solver.  The warm-start policy,
    HPIPM's initial barrier (set on the loaded solver), the fallback's
    patience and how the step reaches the C code.

    Attributes
    ----------
    weights : CostWeights
        The output weights of eq. 14a (default ``CostWeights()``, :class:`pnmpc.weights.CostWeights`): the
        per-node parameters (with ``CostModule.NONLINEAR_LS``, ``W`` set on the loaded solver).
    c_beta_weight : CBetaWeightLaw
        The adaptive ``c_beta`` weight law of eq. 12 (default ``CBetaWeightLaw()``,
        :class:`pnmpc.weights.CBetaWeightLaw`): its levels are in the step buffer, read by the C step.
    slack_l1 : float
        Exact (L1) penalty of each FoV slack, set on nodes 1..N of the loaded solver (default 200.0); in (0, 1e9].
        Above the constraint's multiplier, the constraint holds whenever it can.
    slack_l2 : float
        The FoV slacks' quadratic (L2) penalty (default 10.0); in (0, 1e9].  Both slack weights apply only with
        ``FovConstraint.SOFT``, ``perception`` and P > 0.
    qp_mu0 : float
        HPIPM's initial barrier parameter, set on the loaded solver (default 1e2); in (0, 1e6].  Not set with
        ``QPSolver.FULL_CONDENSING_QPOASES``.
    warm_start : WarmStart
        Each step's initial guess (default ``WarmStart.SHIFT``: the previous solution moved forward by one control
        period); ``PREVIOUS``: as it is, no shift (the fallback's plan is not shifted either).
    max_consecutive_failures : int
        ``K``, steps: up to this many failed steps in a row apply the shifted previous plan (while it lasts), later
        ones a safe hover command (default 5); an integer in [1, 1000].
    step_binding : StepBinding
        How :meth:`pnmpc.NMPC.step` calls the C step, no effect on the numbers (default ``StepBinding.AUTO``:
        ``EXTENSION``, or ``CTYPES`` with a warning where the extension cannot be built; ``EXTENSION``: an error).
    rti_driver : RTIDriver
        What runs the RTI phases, no effect on the numbers (default ``RTIDriver.AUTO``: ``LEAN`` with ``SQP_RTI``
        on a checked libacados, else ``ACADOS``); ``LEAN`` needs ``NLPSolver.SQP_RTI`` and a checked libacados.
    """

    as_option: ClassVar[bool] = True  # errors name the keyword argument (pnmpc._fields.check_fields)

    weights: CostWeights = field(default_factory=CostWeights)
    c_beta_weight: CBetaWeightLaw = field(default_factory=CBetaWeightLaw)
    # Exact L1 penalty (must exceed the constraint's multiplier) plus a small L2 term.
    slack_l1: float = quantity("options.slack_l1", default=200.0)
    slack_l2: float = quantity("options.slack_l2", default=10.0)

    # HPIPM's initial barrier parameter: 1e2 takes 4 IPM iterations a step
    # where acados's default takes 6 on the quadrotor benchmark.
    qp_mu0: float = quantity("options.qp_mu0", default=1e2)
    warm_start: WarmStart = WarmStart.SHIFT
    max_consecutive_failures: int = quantity("options.max_consecutive_failures", default=5)  # K: then safe hover
    step_binding: StepBinding = StepBinding.AUTO
    rti_driver: RTIDriver = RTIDriver.AUTO

    def __post_init__(self) -> None:
        """Check the numbers against their ranges (:func:`pnmpc._fields.check_fields`).

        Raises
        ------
        ControllerArgumentError
            Naming the option, e.g. ``option 'max_consecutive_failures' must be an integer in [1, 1000] steps,
            got 0``.
        """
        check_fields(self)


_RECORDS = (FormulationOptions, RuntimeOptions)
_FIELD_RECORD = {f.name: kind for kind in _RECORDS for f in fields(kind)}
# The choices of the records, by field: the Enum of each default (input_variable's default is None).
_CHOICE_FIELDS = {
    f.name: type(f.default) for kind in _RECORDS for f in fields(kind) if isinstance(f.default, enum.Enum)
}


@dataclass(frozen=True)
class NMPCOptions:
    """Everything that configures :class:`pnmpc.NMPC` besides platform, P, N and T.

    Two records, split by what a change costs: :attr:`formulation` (the
    generated code and its cache key) and :attr:`runtime` (read at run time).
    Every field of either reads as an attribute of the options, e.g.
    ``options.qp_solver`` or ``options.max_consecutive_failures``.

    Attributes
    ----------
    formulation : FormulationOptions
        What shapes the generated solver, the cache key's part (default ``FormulationOptions()``).
    runtime : RuntimeOptions
        What is read at run time, no rebuild (default ``RuntimeOptions()``).
    """

    formulation: FormulationOptions = field(default_factory=FormulationOptions)
    runtime: RuntimeOptions = field(default_factory=RuntimeOptions)

    def __getattr__(self, name: str) -> Any:
        # only for names that are not attributes of the options themselves: the records' fields
        kind = _FIELD_RECORD.get(name)
        if kind is FormulationOptions:
            return getattr(self.formulation, name)
        if kind is RuntimeOptions:
            return getattr(self.runtime, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def decision_variable(self) -> InputVariable:
        """The OCP's ``u`` (:attr:`FormulationOptions.decision_variable`)."""
        return self.formulation.decision_variable

    def code_key(self) -> str:
        """A stable text of what changes the generated solver: the formulation record's fields."""
        return self.formulation.code_key()

    def replace(self, **changes: Any) -> NMPCOptions:
        """A copy with fields of either record changed (by field name), validated.

        Parameters
        ----------
        **changes : Any
            Field names of either record, or ``formulation=`` / ``runtime=`` (whole records), as in
            :meth:`from_kwargs`; unknown names raise :class:`~pnmpc.errors.ControllerArgumentError`.
        """
        return NMPCOptions.from_kwargs(changes, base=self)

    @classmethod
    def build(cls, options: Any = None, kwargs: Mapping[str, Any] | None = None) -> NMPCOptions:
        """The options of ``NMPC(platform, options=..., **kwargs)``.

        ``options`` is None, an :class:`NMPCOptions`, one record or a tuple of
        records (:class:`FormulationOptions`, :class:`RuntimeOptions`);
        ``kwargs`` then change single fields (see :meth:`from_kwargs`).

        Parameters
        ----------
        options : NMPCOptions, FormulationOptions, RuntimeOptions, tuple or list of them, optional
            The base records, applied in order (a later one replaces an earlier one's part); the defaults if None.
        kwargs : mapping of str to Any, optional
            Field changes applied on top (:meth:`from_kwargs`); none if None.

        Raises
        ------
        ControllerArgumentError
            An item of ``options`` of another type, or a refused field (:meth:`from_kwargs`).
        """
        base = cls()
        records = options if isinstance(options, (tuple, list)) else () if options is None else (options,)
        for given in records:
            if isinstance(given, NMPCOptions):
                base = given
            elif isinstance(given, FormulationOptions):
                base = cls(given, base.runtime)
            elif isinstance(given, RuntimeOptions):
                base = cls(base.formulation, given)
            else:
                raise ControllerArgumentError(
                    "options must be a pnmpc.options.NMPCOptions, FormulationOptions, RuntimeOptions or a tuple of "
                    f"them, got {type(given).__name__}"
                )
        return cls.from_kwargs(kwargs or {}, base=base)

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any], base: NMPCOptions | None = None) -> NMPCOptions:
        """Build from keyword arguments (fields of either record); unknown names raise ControllerArgumentError.

        ``formulation=`` and ``runtime=`` pass whole records; other names
        change single fields of them (of ``base``, or the defaults).

        Parameters
        ----------
        kwargs : mapping of str to Any
            Field names of either record to values, plus ``formulation`` / ``runtime``.
        base : NMPCOptions, optional
            The options changed; the defaults if None.

        Raises
        ------
        ControllerArgumentError
            An unknown name, a record of the wrong type, or a value its record or :meth:`validate` refuses.
        """
        kwargs = dict(kwargs)
        base = base if base is not None else cls()
        formulation = kwargs.pop("formulation", base.formulation)
        runtime = kwargs.pop("runtime", base.runtime)
        for value, kind, name in (
            (formulation, FormulationOptions, "formulation"),
            (runtime, RuntimeOptions, "runtime"),
        ):
            if not isinstance(value, kind):
                raise ControllerArgumentError(
                    f"option {name!r} must be a pnmpc.options.{kind.__name__}, got {type(value).__name__}"
                )
        unknown = sorted(set(kwargs) - set(_FIELD_RECORD))
        if unknown:
            allowed = ", ".join(sorted([*_FIELD_RECORD, "formulation", "runtime"]))
            raise ControllerArgumentError(f"unknown NMPC option {unknown[0]!r}; allowed: {allowed}")
        split = {kind: {k: v for k, v in kwargs.items() if _FIELD_RECORD[k] is kind} for kind in _RECORDS}
        opts = cls(replace(formulation, **split[FormulationOptions]), replace(runtime, **split[RuntimeOptions]))
        opts.validate()
        return opts

    def validate(self) -> None:
        """Check what the records' own checks cannot: the Enum types and the rules between fields.

        The numbers' ranges are checked when the records are built
        (:func:`pnmpc._fields.check_fields`).

        Raises
        ------
        ControllerArgumentError
            Naming the option.
        """
        for name, kind in _CHOICE_FIELDS.items():
            value = getattr(self, name)
            if not isinstance(value, kind):
                allowed = ", ".join(f"{kind.__name__}.{m.name}" for m in kind)
                hint = ""
                try:  # a file's spelling: say which member it names (the API takes the Enum itself)
                    member = parse_choice(kind, value)
                    hint = f" (the files' {short_repr(value)} is {kind.__name__}.{member.name})"
                except ValueError:
                    pass
                raise ControllerArgumentError(
                    f"option {name!r} must be one of {allowed}, got {short_repr(value)}{hint}"
                )
        records: tuple[tuple[str, type], ...] = (("weights", CostWeights), ("c_beta_weight", CBetaWeightLaw))
        for name, record_cls in records:
            if not isinstance(getattr(self, name), record_cls):
                raise ControllerArgumentError(
                    f"option {name!r} must be a pnmpc.options.{record_cls.__name__}, "
                    f"got {type(getattr(self, name)).__name__}"
                )
        if not isinstance(self.compile_flags, str) or not _COMPILE_FLAGS.fullmatch(self.compile_flags):
            raise ControllerArgumentError(
                "option 'compile_flags' must be compiler options such as '-O2' or '-O2 -march=native' "
                f"(dash-prefixed words of letters, digits and = . _ + -), got {short_repr(self.compile_flags)}"
            )
        if self.input_variable is not None and not isinstance(self.input_variable, InputVariable):
            allowed = ", ".join(f"InputVariable.{m.name}" for m in InputVariable)
            raise ControllerArgumentError(
                f"option 'input_variable' must be None or one of {allowed}, got {self.input_variable!r}"
            )
        if self.input_bounds is InputBounds.CONSTANT and self.input_variable is InputVariable.MOTOR_TORQUE:
            raise ControllerArgumentError(
                "option 'input_bounds': InputBounds.CONSTANT bounds gamma_dot and needs "
                "input_variable=InputVariable.THRUST_RATE; with the motor torque as the decision variable "
                "the torque range itself is the bound (InputBounds.MOTOR_TORQUE)"
            )
        if self.qp_warm_start is QPWarmStart.PRIMAL_DUAL and self.qp_solver is QPSolver.FULL_CONDENSING_QPOASES:
            raise ControllerArgumentError(
                "option 'qp_warm_start': QPWarmStart.PRIMAL_DUAL is refused with QPSolver.FULL_CONDENSING_QPOASES; "
                "acados's qpOASES hot start from the previous real-time iteration's working set hit its iteration "
                "limit again and again on the benchmark trajectory and lost the vehicle"
            )
        if self.qp_warm_start is QPWarmStart.PRIMAL_DUAL and self.hpipm_mode is HPIPMMode.SPEED_ABS:
            raise ControllerArgumentError(
                "option 'qp_warm_start': QPWarmStart.PRIMAL_DUAL needs hpipm_mode=HPIPMMode.SPEED, BALANCE or "
                "ROBUST; SPEED_ABS exits on the duality measure alone and can stop at a wrong point from "
                "warm-started duals"
            )
        if self.rti_driver is RTIDriver.LEAN and self.nlp_solver is not NLPSolver.SQP_RTI:
            raise ControllerArgumentError(
                "option 'rti_driver': RTIDriver.LEAN drives real-time iterations only; it needs "
                f"nlp_solver=NLPSolver.SQP_RTI, got {self.nlp_solver}"
            )
