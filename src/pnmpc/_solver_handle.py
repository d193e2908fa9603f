"""The generated solver of one controller: loading it, its C symbols, the step buffer, the binding and the RTI driver.

:class:`SolverHandle` finds (or builds) the solver in the cache
(:mod:`pnmpc._solver_cache`), resolves the C entry points of the batched step
(``<model>_acados_custom_update``, ``<model>_acados_reset``), owns the one
buffer shared with the C step (:class:`StepBuffer`, laid out by
:mod:`pnmpc._step_abi`) and binds the step through the CPython extension or
ctypes.  :class:`pnmpc.NMPC` keeps only the step itself.
"""

from __future__ import annotations

import ctypes
import warnings

import numpy as np

from . import _acados, _solver_cache, _stepper
from ._step_abi import StepLayout
from .errors import SolverBuildError
from .model import FEATURE_DIM, REFERENCE_DIM
from .ocp import batched_step_sources, formulate_ocp
from .options import (
    CostModule,
    NLPSolver,
    QPSolver,
    QPWarmStart,
    RTIDriver,
    StepBinding,
)

__all__ = ["SolverHandle", "StepBuffer", "resolve_rti_driver", "set_solver_option"]

# acados return codes
ACADOS_SUCCESS, ACADOS_NAN, ACADOS_MAXITER, ACADOS_MINSTEP, ACADOS_QP_FAILURE = 0, 1, 2, 3, 4


class StepBuffer:
    """The one contiguous buffer shared with ``pnmpc_rti.c`` (:class:`pnmpc._step_abi.StepLayout`)."""

    def __init__(self, nx: int, nu: int, n_params: int, N: int):
        layout = StepLayout(nx, nu, n_params, N)
        self.data = np.zeros(layout.length)

        def view(name):
            return self.data[layout.slice(name)]

        self.header = view("header")
        self.x0 = view("x0")
        self.params = view("params").reshape(N + 1, n_params)
        self.xs = view("xs").reshape(N + 1, nx)
        self.us = view("us").reshape(N, nu)
        self.stats = view("stats")
        self.u0 = view("gamma_dot")
        self.gamma_next = view("gamma_next")
        self.rotor_speed = view("rotor_speed")
        self.motor_torque = view("motor_torque")
        self.weight_law = view("weight_law")
        self.pointer = self.data.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self.length = ctypes.c_int(self.data.size)


def resolve_rti_driver(choice: RTIDriver, nlp_solver: NLPSolver, feedback_call: int) -> RTIDriver:
    """The driver that runs: LEAN needs SQP_RTI and a checked libacados (``feedback_call`` > 0)."""
    if choice is RTIDriver.ACADOS or nlp_solver is not NLPSolver.SQP_RTI:  # NMPCOptions refuses LEAN with SQP
        return RTIDriver.ACADOS
    if feedback_call:
        return RTIDriver.LEAN
    if choice is RTIDriver.LEAN:
        raise SolverBuildError(
            "rti_driver=RTIDriver.LEAN needs a libacados.so that pnmpc's lean RTI driver was checked against "
            f"(comma-deps-acados 0.2.2.post92, linux x86_64); {_acados.acados_root() / 'lib' / 'libacados.so'} "
            "is not one: use RTIDriver.AUTO or RTIDriver.ACADOS"
        )
    return RTIDriver.ACADOS


def set_solver_option(solver, field: bytes, value) -> None:
    """``ocp_nlp_solver_opts_set`` on an ``AcadosOcpSolver`` (value: a ctypes scalar)."""
    fn = solver.shared_lib.ocp_nlp_solver_opts_set
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p]
    fn.restype = None
    fn(solver.nlp_config, solver.nlp_opts, field, ctypes.byref(value))


class SolverHandle:
    """One controller's generated solver, its C entry points and its step binding.

    Parameters
    ----------
    ctrl : NMPC
        The controller being built: its platform, sizes, options, layouts and
        control period are read (nothing is written to it).

    Attributes
    ----------
    model_name : str
    cache_entry : CachedSolver
    solver : AcadosOcpSolver
    capsule : ctypes.c_void_p
    custom : ctypes function
        ``custom_update(capsule, double *data, int len)``: the batched step.
    reset_fn : ctypes function
        ``<model>_acados_reset(capsule, int)``.
    rti_driver : RTIDriver
        What runs the RTI phases (resolved, never AUTO).
    buffer : StepBuffer
    stepper : Stepper or None
        The CPython binding, or None for ctypes.
    """

    def __init__(self, ctrl) -> None:
        self._ctrl = ctrl
        options = ctrl.options
        # Where the lean RTI driver finds acados's feedback step (0: it cannot run here).
        self.rti_feedback_call = _acados.lean_rti_feedback_call()
        self.rti_driver = resolve_rti_driver(options.rti_driver, options.nlp_solver, self.rti_feedback_call)
        self._load()
        self.buffer = StepBuffer(ctrl.layout.nx, ctrl.layout.nu, ctrl.params.n_params, ctrl.N)
        self.stepper = self._bind(options.step_binding)
        del self._ctrl

    def problem_description(self) -> dict:
        """What identifies the generated code (hashed into the cache key with the formulation sources)."""
        c = self._ctrl
        return {
            "platform": c.platform.fingerprint(),
            "n_features": c.n_features,
            "N": c.N,
            "T": c.T,
            "options": c.options.code_key(),
            "rti_feedback_call": self.rti_feedback_call,
        }

    def _load(self) -> None:
        c = self._ctrl
        key = _solver_cache.problem_key(self.problem_description())
        self.model_name = f"pnmpc_{key[:12]}"
        # the formulation record alone: what the generated code may depend on is what the key covers
        platform, n_features, N, T, period = c.platform, c.n_features, c.N, c.T, c.control_period
        options = c.options.formulation
        feedback_call, name = self.rti_feedback_call, self.model_name

        def make_ocp():
            ocp, desc = formulate_ocp(platform, n_features, N, T, options, name)
            functions, config = batched_step_sources(desc, name, options, period)
            config["PNMPC_RTI_FEEDBACK_CALL"] = feedback_call
            return ocp, functions, config

        self.cache_entry = _solver_cache.get_or_build(key, self.model_name, make_ocp)
        self.solver = _solver_cache.load_solver(self.cache_entry)  # from the entry's own directory
        lib = self.solver.shared_lib
        self.capsule = ctypes.c_void_p(self.solver.capsule)
        self.custom = getattr(lib, f"{self.model_name}_acados_custom_update")
        self.custom.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_int]
        self.custom.restype = ctypes.c_int
        self.reset_fn = getattr(lib, f"{self.model_name}_acados_reset")
        self.reset_fn.argtypes = [ctypes.c_void_p, ctypes.c_int]
        self.reset_fn.restype = ctypes.c_int

    def _bind(self, choice: StepBinding):
        """The CPython binding of the batched step, or None for ctypes."""
        if choice is StepBinding.CTYPES:
            return None
        try:
            module = _stepper.load_stepper_module()
        except SolverBuildError as exc:  # StepperUnavailable, or no gcc for a solver that was cached
            if choice is StepBinding.EXTENSION:
                raise
            warnings.warn(f"pnmpc: using the slower ctypes step binding: {exc}", RuntimeWarning, stacklevel=4)
            return None
        c = self._ctrl
        return module.Stepper(
            ctypes.cast(self.custom, ctypes.c_void_p).value,
            self.capsule.value,
            self.buffer.data,
            c.layout.nx,
            c.layout.nu,
            c.N,
            c.params.n_params,
            REFERENCE_DIM,
            c.params.features.start,
            FEATURE_DIM * c.n_features,
            ACADOS_SUCCESS,
            ACADOS_MAXITER,
        )


def apply_runtime_options(solver, options, slacks=None, weights: tuple | None = None) -> None:
    """Set on ``solver`` the run-time options that are not parameters of the C step.

    Parameters
    ----------
    solver : AcadosOcpSolver
    options : NMPCOptions
    slacks : tuple of ndarray (ns,), optional
        The soft boxes' ``(l1, l2)`` penalties (:func:`pnmpc.ocp.slack_weights`),
        set on nodes 1..N.
    weights : (ndarray (N, ny), ndarray (ny_e,)), optional
        For ``CostModule.NONLINEAR_LS``: the diagonals of ``W`` of the stages
        and of the terminal node (:func:`pnmpc.ocp.node_cost_weights`); the
        EXTERNAL cost reads them from the parameters instead.
    """
    N = solver.N
    if slacks is not None:
        l1, l2 = slacks
        for k in range(1, N + 1):
            for name, value in (("zl", l1), ("zu", l1), ("Zl", l2), ("Zu", l2)):
                solver.cost_set(k, name, value)
    if weights is not None and options.cost_module is CostModule.NONLINEAR_LS:
        stages, terminal = weights
        for k in range(N):
            solver.cost_set(k, "W", np.diag(stages[k]))
        solver.cost_set(N, "W", np.diag(terminal))
    if options.qp_solver is not QPSolver.FULL_CONDENSING_QPOASES:
        set_solver_option(solver, b"qp_mu0", ctypes.c_double(options.qp_mu0))
    if options.qp_warm_start is QPWarmStart.PRIMAL_DUAL:
        # acados cold-starts the first QP of every solve call, and with RTI
        # every QP is the first one: without this the duals are never reused.
        set_solver_option(solver, b"warm_start_first_qp", ctypes.c_int(1))
