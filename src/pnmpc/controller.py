"""The perception-constrained, motor-level NMPC (``pnmpc.NMPC``).

One :meth:`NMPC.step` is one real-time iteration: the per-node data of the
whole horizon, the warm-start shift, the linearisation and the QP all run in
a single call into the generated solver library (see ``csrc/pnmpc_rti.c``).
The step never raises on a solver hiccup: a failure becomes a status, the
shifted previous plan is applied, and after K consecutive failures a safe
hover command takes over until the solver succeeds again
(:mod:`pnmpc._fallback`).  The generated solver, its C entry points and the
step's binding live in :mod:`pnmpc._solver_handle`; the interface of the C
step in :mod:`pnmpc._step_abi`.
"""

from __future__ import annotations

import math
import time
from time import perf_counter

import numpy as np

from ._bounds import bound, check_argument
from ._exclusive import exclusive, new_token
from ._fallback import FallbackPolicy
from ._results import Failure, SolverStatus, StepResult
from ._solver_handle import ACADOS_MAXITER, ACADOS_NAN, ACADOS_SUCCESS, SolverHandle, apply_runtime_options
from ._step_abi import Command, HeaderSlot, ReturnCode, Stat
from .errors import ControllerArgumentError, short_repr
from .model import FEATURE_DIM, REFERENCE_DIM, StateLayout, c_beta_weight_levels
from .ocp import ParameterLayout, input_box, input_scale, node_cost_weights, slack_weights
from .options import (
    CBetaWeightLaw,
    CostModule,
    CostWeights,
    FormulationOptions,
    FovConstraint,
    HPIPMMode,
    InputBounds,
    InputVariable,
    Integrator,
    NLPSolver,
    NMPCOptions,
    QPSolver,
    QPWarmStart,
    RiccatiAlgorithm,
    RTIDriver,
    RuntimeOptions,
    StepBinding,
    WarmStart,
)
from .platform import Platform

__all__ = [
    "NMPC",
    "CBetaWeightLaw",
    "CostModule",
    "CostWeights",
    "Failure",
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
    "SolverStatus",
    "StepBinding",
    "StepResult",
    "WarmStart",
]

# The C step's command bits as plain ints: an IntFlag's `|` costs about a microsecond on the step's path.
_CMD_PREPARE, _CMD_FEEDBACK, _CMD_SOLVE, _CMD_LOAD, _CMD_SHIFT, _CMD_WEIGHTS, _CMD_LEAN_RTI = (
    int(Command.PREPARE),
    int(Command.FEEDBACK),
    int(Command.SOLVE),
    int(Command.LOAD),
    int(Command.SHIFT),
    int(Command.WEIGHTS),
    int(Command.LEAN_RTI),
)
# The shooting interval T / N the controller accepts, s.
MIN_SHOOTING_INTERVAL_S, MAX_SHOOTING_INTERVAL_S = 1e-3, 1.0
MAX_HORIZON_S = bound("controller.horizon_s").hi

_RC_X0_NOT_FINITE, _RC_X0_OUT_OF_RANGE, _RC_PARAMS_NOT_FINITE = (
    int(ReturnCode.X0_NOT_FINITE),
    int(ReturnCode.X0_OUT_OF_RANGE),
    int(ReturnCode.PARAMS_NOT_FINITE),
)
# Module-level names for the per-step path: a global is cheaper to reach than an Enum member.
_SUCCESS, _MAX_ITERATIONS, _NO_FAILURE = SolverStatus.SUCCESS, SolverStatus.MAX_ITERATIONS, Failure.NONE


class NMPC:
    """Perception-constrained motor-level NMPC solved by acados (eq. 14).

    Parameters
    ----------
    platform : Platform
        The vehicle whose model, limits and sensor the OCP uses.
    n_features : int, optional
        Number ``P`` of perception features, in [0, 16] (default 1).
    horizon_steps : int, optional
        Shooting intervals ``N``, in [2, 500] (default 20).
    horizon_s : float, optional
        Horizon ``T``, s, in (0, 60] (default 1.0); ``T / N`` must be in [1e-3, 1] s.
    options : NMPCOptions, FormulationOptions, RuntimeOptions or a tuple of the two records, optional
        The options as records: what shapes the generated solver
        (:class:`~pnmpc.options.FormulationOptions`, the cache key) and what
        is read at run time (:class:`~pnmpc.options.RuntimeOptions`).  The
        defaults where omitted.
    **fields : Any
        Fields of either record, a shorthand that changes single fields of
        ``options``, e.g. ``qp_solver=QPSolver.FULL_CONDENSING_QPOASES``,
        ``nlp_solver=NLPSolver.SQP``, ``input_bounds=InputBounds.CONSTANT``,
        ``input_variable=InputVariable.THRUST_RATE``, ``fov_constraint=FovConstraint.HARD``,
        ``perception=False``, ``max_consecutive_failures=3``.

    Attributes
    ----------
    input_variable : InputVariable
        The OCP's decision variable: ``MOTOR_TORQUE`` (the default; the
        motor's torque range is a box on it) or ``THRUST_RATE`` (the paper's
        ``u = gamma_dot``).
    u_bounds : tuple of ndarray (n,)
        The box on the decision variable (N m, or N/s).
    step_binding : StepBinding
        How :meth:`step` reaches the C step: ``EXTENSION`` (the CPython
        binding) or ``CTYPES`` (where the extension cannot be built).
    rti_driver : RTIDriver
        What runs the RTI phases: ``LEAN`` (pnmpc's driver, which skips
        acados's per-call workspace cast) or ``ACADOS``.
    cache_entry : CachedSolver
        Where the generated solver lives and whether it was built now.

    Notes
    -----
    The generated solver is cached (see :mod:`pnmpc._solver_cache`); a second
    construction of the same controller only loads the library.

    A controller is not thread-safe: its steps share one buffer with the C
    step, which runs with the GIL released.  Use one controller per thread:
    a call of :meth:`step`, :meth:`prepare`, :meth:`feedback` or :meth:`reset`
    while another thread is inside one of them raises
    :class:`~pnmpc.errors.ConcurrentStepError`.
    """

    def __init__(
        self,
        platform: Platform,
        n_features: int = 1,
        horizon_steps: int = 20,
        horizon_s: float = 1.0,
        options: NMPCOptions | FormulationOptions | RuntimeOptions | tuple | None = None,
        **fields,
    ):
        if not isinstance(platform, Platform):
            raise ControllerArgumentError(f"platform must be a pnmpc.Platform, got {type(platform).__name__}")
        for name, value in (("n_features", n_features), ("horizon_steps", horizon_steps), ("horizon_s", horizon_s)):
            check_argument(name, value, f"controller.{name}")  # the ranges of the scenario keys too
        if not MIN_SHOOTING_INTERVAL_S <= horizon_s / horizon_steps <= MAX_SHOOTING_INTERVAL_S:
            raise ControllerArgumentError(
                f"the shooting interval horizon_s / horizon_steps = {horizon_s / horizon_steps:.4g} s must be in "
                f"[{MIN_SHOOTING_INTERVAL_S:g}, {MAX_SHOOTING_INTERVAL_S:g}] s: one RK4 step of the rigid body "
                "over longer intervals means nothing; use more steps or a shorter horizon"
            )
        self.platform = platform
        self.n_features = int(n_features)
        self.N = int(horizon_steps)
        self.T = float(horizon_s)
        self.options = NMPCOptions.build(options, fields)
        self.layout = StateLayout(platform.n_rotors, self.n_features)
        self.params = ParameterLayout(self.n_features, platform.n_rotors)
        self.dt = self.T / self.N
        self.control_period = self.options.control_period_s or self.dt
        self._shift_nodes = self.control_period / self.dt if self.options.warm_start is WarmStart.SHIFT else 0.0
        self.gamma_bounds = platform.thrust_bounds
        self.input_variable = self.options.decision_variable
        self.u_bounds = input_box(platform, self.options.formulation)
        self.input_scale = input_scale(platform, self.options.formulation)  # the solver's u = input_scale * decision
        self._full_sqp = self.options.nlp_solver is NLPSolver.SQP
        self._weights_flag = _CMD_WEIGHTS if (self.options.perception and self.n_features) else 0
        # acados's MAXITER is a success of RTI (one iteration by design), a status of full SQP
        self._max_iter_status = _MAX_ITERATIONS if self._full_sqp else _SUCCESS
        # the RTI step's one QP at its iteration limit (full SQP sums its QPs' iterations: not comparable)
        self._qp_iteration_limit = math.inf if self._full_sqp else self.options.qp_solver_iter_max
        handle = SolverHandle(self)
        self.rti_driver = handle.rti_driver
        self._lean_flag = _CMD_LEAN_RTI if self.rti_driver is RTIDriver.LEAN else 0
        self.model_name, self.cache_entry, self._solver = handle.model_name, handle.cache_entry, handle.solver
        # the C entry points and the buffer, as attributes of their own: the step reaches them directly
        self._capsule, self._custom, self._reset_fn = handle.capsule, handle.custom, handle.reset_fn
        self._buf, self._stepper = handle.buffer, handle.stepper
        self._set_weights()
        self.step_binding = StepBinding.CTYPES if self._stepper is None else StepBinding.EXTENSION
        self._fallback_policy = FallbackPolicy(
            platform, self.layout, self.N, self.input_variable, self.u_bounds, self.control_period,
            self._shift_nodes, self.options.max_consecutive_failures,
        )  # fmt: skip
        self.failure_counts = self._fallback_policy.failure_counts
        self._idle = new_token()  # taken by step/prepare/feedback/reset (exclusive)
        self._needs_init = True
        self._prepared = False
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._prepare_time_ms = 0.0

    # ------------------------------------------------------------------ build
    def _set_weights(self) -> None:
        """The run-time weights into the step's buffer (cost weights, the weight law) and the solver (slacks)."""
        self._buf.params[:, self.params.cost_weights] = self.node_cost_weights()
        self._buf.weight_law[:] = c_beta_weight_levels(self.options.c_beta_weight, self.platform.sensor.cos_fov)
        self.apply_runtime_options(self._solver)

    def node_cost_weights(self) -> np.ndarray:
        """The cost weights of every node (the diagonals of ``W``), shape (N+1, 18 + P + 1 + n)."""
        return node_cost_weights(self.params, self.N, self.options.weights)

    def apply_runtime_options(self, solver) -> None:
        """Set on ``solver`` (an ``AcadosOcpSolver`` of this problem) the run-time options it holds itself.

        HPIPM's settings that acados_template lacks, the slack weights and,
        for ``CostModule.NONLINEAR_LS``, the weight matrices.

        Parameters
        ----------
        solver : AcadosOcpSolver
            A solver of this controller's OCP (same ``N``, ``P`` and options); modified in place.
        """
        slacks = slack_weights(self.platform, self.n_features, self.options.formulation, self.options.runtime)
        w = self.node_cost_weights()
        terminal = w[-1, : REFERENCE_DIM + self.n_features + 1]  # no input term (node_cost_weights)
        apply_runtime_options(solver, self.options, slacks, (w[:-1], terminal))

    @property
    def acados_solver(self):
        """The underlying ``AcadosOcpSolver`` (for inspection and tests)."""
        return self._solver

    # ------------------------------------------------------------------ helpers
    def hover_reference(self, position=(0.0, 0.0, 1.0), yaw: float = 0.0) -> np.ndarray:
        """An (N+1, 18) reference that holds ``position`` and ``yaw``.

        Parameters
        ----------
        position : array_like, shape (3,), optional
            Position to hold, in W, m (default ``(0, 0, 1)``); the other columns but yaw are zero.
        yaw : float, optional
            Yaw to hold, rad (default 0).
        """
        p, psi = _as_float_array(position, "position"), _as_float_array(yaw, "yaw")
        if p.shape != (3,) or psi.shape != () or not np.isfinite(p).all() or not np.isfinite(psi):
            raise ControllerArgumentError(
                f"position must be 3 finite numbers (m) and yaw one (rad), got {short_repr(position)}, {short_repr(yaw)}"
            )
        ref = np.zeros((self.N + 1, REFERENCE_DIM))
        ref[:, 0:3] = p
        ref[:, 8] = psi
        return ref

    def _check_step_args(self, reference, features) -> tuple[np.ndarray, np.ndarray]:
        ref = _as_float_array(reference, "reference")
        if ref.shape != (self.N + 1, REFERENCE_DIM):
            raise ControllerArgumentError(
                f"reference must have shape (N+1, 18) = ({self.N + 1}, {REFERENCE_DIM}) "
                f"[p, v, eta, omega, acc, omega_dot], got {ref.shape}"
            )
        feats = _as_float_array(features, "features")
        if feats.shape != (self.N + 1, self.n_features, FEATURE_DIM):
            hint = ""
            if feats.ndim == 3 and feats.shape[1] != self.n_features:
                hint = f" (the controller was built for P = {self.n_features} features, got {feats.shape[1]})"
            raise ControllerArgumentError(
                f"features must have shape (N+1, P, 6) = ({self.N + 1}, {self.n_features}, {FEATURE_DIM}), "
                f"got {feats.shape}{hint}"
            )
        return ref, feats

    def _check_state_shape(self, x) -> np.ndarray:
        x = _as_float_array(x, "x")
        if x.shape != (self.layout.nx,):
            raise ControllerArgumentError(f"x must have shape (12 + n + P,) = ({self.layout.nx},), got {x.shape}")
        return x

    def _fill_params(self, ref: np.ndarray, feats: np.ndarray) -> None:
        # The adaptive c_beta weights are written by the C step (_CMD_WEIGHTS);
        # without perception they stay zero.  The C step checks finiteness.
        buf = self._buf.params
        buf[:, :REFERENCE_DIM] = ref
        if self.n_features:
            buf[:, self.params.features] = feats.reshape(self.N + 1, -1)

    def _invoke(self, x: np.ndarray, ref, feats, cmd: int):
        """One batched C step on checked arguments (``ref``/``feats`` None: keep the uploaded ones).

        Returns the success tuple of ``Stepper.run`` (see csrc/pnmpc_stepper.c)
        or the step's return code, whichever binding is in use.
        """
        b = self._buf
        if self._stepper is not None:
            out = self._stepper.run(
                np.ascontiguousarray(x),
                None if ref is None else np.ascontiguousarray(ref),
                None if feats is None else np.ascontiguousarray(feats),
                cmd,
                self._shift_nodes,
            )
            if out is None:  # pragma: no cover - the arguments were checked and converted
                raise RuntimeError("pnmpc: the step binding refused checked arguments")
        else:
            b.x0[:] = x
            if ref is not None:
                self._fill_params(ref, feats)
            b.header[HeaderSlot.COMMAND] = cmd
            b.header[HeaderSlot.SHIFT] = self._shift_nodes
            out = self._custom(self._capsule, b.pointer, b.length)
            st = b.stats.tolist()
            if out == 0 and cmd & (_CMD_FEEDBACK | _CMD_SOLVE) and st[Stat.STATUS] in (ACADOS_SUCCESS, ACADOS_MAXITER):
                out = (
                    int(st[Stat.STATUS]),
                    int(st[Stat.QP_ITER]),
                    st[Stat.TIME_TOT],
                    st[Stat.MAX_SLACK],
                    st[Stat.TIME_FEEDBACK],
                    st[Stat.TORQUE_EXCESS],
                    b.u0.copy(),
                    b.gamma_next.copy(),
                    b.rotor_speed.copy(),
                    b.motor_torque.copy(),
                    b.xs.copy(),
                    b.us.copy(),
                )
        return out

    def _raise_not_finite(self):
        bad = "reference" if not np.isfinite(self._buf.params[:, :REFERENCE_DIM]).all() else "features"
        raise ControllerArgumentError(f"{bad} must be finite (found NaN or inf)")

    # ------------------------------------------------------------------ public loop
    @exclusive
    def reset(self) -> None:
        """Forget the warm start and the failure history."""
        self._reset_fn(self._capsule, 1)
        self._fallback_policy.reset()
        self._needs_init = True
        self._prepared = False

    @exclusive
    def prepare(self, reference, features) -> None:
        """RTI preparation phase: upload the horizon data and linearise.

        Runs before the new state is known.  Call :meth:`feedback` with the
        state next.  Only for ``NLPSolver.SQP_RTI``.

        Parameters
        ----------
        reference : array_like, shape (N+1, 18)
            ``[p, v, eta, omega, acc, omega_dot]`` per shooting node (m, m/s, rad, rad/s, m/s^2, rad/s^2).
        features : array_like, shape (N+1, P, 6)
            Predicted ``[M_j, M_j_dot]`` per node, in W (m, m/s).

        Raises
        ------
        ControllerArgumentError
            Another NLP solver than ``SQP_RTI``, or a wrong shape; non-finite values raise here,
            except on the first step and the first after :meth:`reset` or a fallback: in :meth:`feedback`.
        """
        if self.options.nlp_solver is not NLPSolver.SQP_RTI:
            raise ControllerArgumentError("prepare()/feedback() split needs nlp_solver=NLPSolver.SQP_RTI")
        ref, feats = self._check_step_args(reference, features)
        if self._needs_init:
            # No iterate yet: the feedback phase would linearise around zeros.
            self._pending = (ref, feats)
            self._prepared = True
            self._prepare_time_ms = 0.0
            return
        if (
            self._invoke(self._buf.x0, ref, feats, _CMD_PREPARE | self._weights_flag | self._lean_flag)
            == _RC_PARAMS_NOT_FINITE
        ):
            self._raise_not_finite()
        self._prepare_time_ms = 1e3 * self._buf.stats[Stat.TIME_TOT]
        self._pending = None
        self._prepared = True

    @exclusive
    def feedback(self, x) -> StepResult:
        """RTI feedback phase: the QP with the new ``x0``; returns the step result.

        Parameters
        ----------
        x : array_like, shape (12 + n + P,)
            Current state; its ``c_beta`` part is recomputed from the pose and the prepared features.
        """
        t0 = time.perf_counter()
        if not self._prepared:
            raise ControllerArgumentError("feedback() needs a prepare() first")
        x = self._check_state_shape(x)
        self._prepared = False
        if self._pending is not None:  # first step: solve both phases at once
            ref, feats = self._pending
            self._pending = None
            return self._outcome(self._invoke(x, ref, feats, self._solve_command()), x, t0, 0.0)
        return self._outcome(self._invoke(x, None, None, _CMD_FEEDBACK | self._lean_flag), x, t0, self._prepare_time_ms)

    @exclusive
    def step(self, x, reference, features) -> StepResult:
        """One control step (RTI: preparation and feedback in one call).

        Parameters
        ----------
        x : array_like (12 + n + P,)
            Current state; its ``c_beta`` part is recomputed from the pose.
        reference : array_like (N+1, 18)
            ``[p, v, eta, omega, acc, omega_dot]`` per shooting node.
        features : array_like (N+1, P, 6)
            Predicted ``[M_j, M_j_dot]`` per node, world frame.

        Returns
        -------
        StepResult
        """
        t0 = perf_counter()
        cmd = self._solve_command()
        if self._stepper is not None:
            # Exact float64 arrays go straight through; anything else comes back
            # as None and takes the checked path below.
            out = self._stepper.run(x, reference, features, cmd, self._shift_nodes)
            if type(out) is tuple:
                return self._success(out, t0, 0.0)
            if out is not None:
                return self._outcome(out, x, t0, 0.0)
        x = self._check_state_shape(x)
        ref, feats = self._check_step_args(reference, features)
        return self._outcome(self._invoke(x, ref, feats, cmd), x, t0, 0.0)

    # ------------------------------------------------------------------ internals
    def _solve_command(self) -> int:
        """The C step's command bits for a whole step (both RTI phases, or a full SQP solve)."""
        cmd = (_CMD_SOLVE if self._full_sqp else _CMD_PREPARE | _CMD_FEEDBACK | self._lean_flag) | self._weights_flag
        if self._needs_init:
            cmd |= _CMD_LOAD
        elif self._full_sqp:
            cmd |= _CMD_SHIFT
        return cmd

    def _success(self, out: tuple, t0: float, prepare_ms: float) -> StepResult:
        """The StepResult of a solved step (the tuple of ``Stepper.run``; positional: it is the hot path)."""
        status, qp_iterations, time_tot, max_slack, time_feedback, excess, u, gamma_next, speed, torque, xs, us = out
        if qp_iterations >= self._qp_iteration_limit:
            # Its plan is not sent, and the solver restarts from around the state: keeping the
            # iterate instead gave twice the fallbacks in the multi-feature closed loops (15
            # against 7 of 700 steps).
            return self._fallback(
                xs[0].copy(),
                Failure.QP_ITERATION_LIMIT,
                t0,
                solve_ms=prepare_ms + 1e3 * time_tot,
                qp_iterations=qp_iterations,
            )
        self._needs_init = False
        policy = self._fallback_policy
        policy.consecutive_failures = 0
        policy.last_plan_u = us
        policy.steps_since_plan = 0
        return StepResult(
            u, gamma_next, torque, speed, xs, us,
            _SUCCESS if status == ACADOS_SUCCESS else self._max_iter_status, _NO_FAILURE,
            qp_iterations, prepare_ms + 1e3 * time_tot, 1e3 * time_feedback, 1e3 * (perf_counter() - t0),
            max_slack, 0, excess,
        )  # fmt: skip

    def _outcome(self, out, x, t0: float, prepare_ms: float) -> StepResult:
        """The StepResult of one C step's output (see :meth:`_invoke`)."""
        if type(out) is tuple:
            return self._success(out, t0, prepare_ms)
        rc = out
        if rc == _RC_PARAMS_NOT_FINITE:
            self._raise_not_finite()
        if rc == _RC_X0_NOT_FINITE or rc == _RC_X0_OUT_OF_RANGE:
            failure = Failure.NAN if rc == _RC_X0_NOT_FINITE else Failure.STATE_OUT_OF_RANGE
            return self._fallback(np.asarray(x, dtype=float), failure, t0)
        # The solver ran and failed (the C step reports non-finite outputs as acados's NaN status).
        self._needs_init = False
        status, time_tot = float(self._buf.stats[Stat.STATUS]), float(self._buf.stats[Stat.TIME_TOT])
        failure = Failure.SOLVER_ERROR if rc != 0 else Failure.NAN if status == ACADOS_NAN else Failure.QP_FAILURE
        return self._fallback(self._buf.x0.copy(), failure, t0, solve_ms=1e3 * time_tot)

    def _fallback(
        self, x0: np.ndarray, failure: Failure, t0: float, solve_ms: float = 0.0, *, qp_iterations: int = 0
    ) -> StepResult:
        """The fallback command (:class:`pnmpc._fallback.FallbackPolicy`); the solver restarts around ``x0``."""
        self._reset_fn(self._capsule, 1)
        self._needs_init = True
        return self._fallback_policy.command(x0, failure, t0, solve_ms, qp_iterations)


def _as_float_array(value, name: str) -> np.ndarray:
    """``value`` as a float64 array, or a ControllerArgumentError naming the argument."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControllerArgumentError(
            f"{name} must be an array of numbers, got {type(value).__name__} {short_repr(value)} ({exc})"
        ) from None
