"""The paper's optimal control problem (14a-g) as an acados OCP description.

This module only *formulates*: it turns the symbolic model and the options
into an :class:`AcadosOcp`.  Code generation, compilation and caching live in
:mod:`pnmpc._solver_cache`; the run-time loop in :mod:`pnmpc.controller`.

Per-node data travel in one parameter vector per shooting node, so that the
whole horizon is uploaded in one call::

    p_k = [y_ref,k (18), features_k (6P), sqrt(q_cbeta,k) (P), w_k (18 + P + 1 + n)]

The reference sits inside the residual, ``r = h(x, u) - y_ref``, and the
adaptive perception weight scales its residual, ``sqrt(q) (c_beta - 1)``.
The cost weights ``w_k`` (the diagonal of ``W``; see :func:`node_cost_weights`)
are parameters too, written once by the controller: a change of the weights
builds no new solver (nor does one of the slack weights, set on the loaded
solver by :func:`slack_weights`, or of the weight law, read by the C step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .model import (
    FEATURE_DIM,
    REFERENCE_DIM,
    StateLayout,
    SymbolicModel,
    build_model,
    c_beta_weight_of_levels,
    discrete_step,
    rk4_substeps,
)
from .motor_model import (
    constant_thrust_rate_bounds,
    holding_torque,
    motor_command_function,
    rotor_speed,
    torque_from_thrust_rate,
)
from .options import (
    CostModule,
    CostWeights,
    FormulationOptions,
    FovConstraint,
    InputBounds,
    InputVariable,
    Integrator,
    NLPSolver,
    RuntimeOptions,
)
from .platform import Platform

__all__ = [
    "OcpDescription",
    "ParameterLayout",
    "batched_step_sources",
    "formulate_ocp",
    "guess_input_function",
    "hover_state",
    "input_box",
    "input_scale",
    "state_range_limits",
]

# c_beta is a cosine; its upper box is never active but acados wants one.
C_BETA_UPPER = 2.0
# The u box kept when the torque constraint bounds u: wide, only for safety.
U_BOX_WITH_TORQUE_BOUNDS = 1.0e4  # N/s


@dataclass(frozen=True)
class ParameterLayout:
    """Index ranges of the per-node parameter vector."""

    n_features: int
    n_rotors: int

    @property
    def reference(self) -> slice:
        return slice(0, REFERENCE_DIM)

    @property
    def features(self) -> slice:
        return slice(REFERENCE_DIM, REFERENCE_DIM + FEATURE_DIM * self.n_features)

    @property
    def sqrt_weight(self) -> slice:
        start = REFERENCE_DIM + FEATURE_DIM * self.n_features
        return slice(start, start + self.n_features)

    @property
    def cost_weights(self) -> slice:
        """The diagonal of the stage cost's ``W``: ``[w_ref (18), 1 (P), 1 (tilt), w_input (n)]``."""
        start = REFERENCE_DIM + (FEATURE_DIM + 1) * self.n_features
        return slice(start, start + self.n_cost_weights)

    @property
    def n_cost_weights(self) -> int:
        return REFERENCE_DIM + self.n_features + 1 + self.n_rotors

    @property
    def n_params(self) -> int:
        return self.cost_weights.stop


@dataclass(frozen=True)
class OcpDescription:
    """What the controller needs to know about a formulated OCP."""

    model: SymbolicModel
    params: ParameterLayout
    horizon_steps: int
    horizon_s: float
    u_bounds: tuple[np.ndarray, np.ndarray]  # the box on u: N m (motor torque) or N/s (thrust rate)
    gamma_bounds: tuple[np.ndarray, np.ndarray]  # N
    input_scale: np.ndarray  # solver u = input_scale * decision variable, (n,)

    @property
    def dt(self) -> float:
        return self.horizon_s / self.horizon_steps


def input_box(platform: Platform, options: FormulationOptions) -> tuple[np.ndarray, np.ndarray]:
    """The box on the decision variable ``u``, each shape (n,).

    * motor torque as ``u`` (the default): the motor's torque range, N m (eq. 9);
    * thrust rate with ``InputBounds.CONSTANT``: eq. 9 at hover (eq. 14f), N/s;
    * thrust rate with ``InputBounds.MOTOR_TORQUE``: the nonlinear torque
      constraint bounds ``u``, and only a wide safety box remains, N/s.
    """
    if options.decision_variable is InputVariable.MOTOR_TORQUE:
        return platform.torque_bounds
    if options.input_bounds is InputBounds.CONSTANT:
        return constant_thrust_rate_bounds(platform)
    box = np.full(platform.n_rotors, U_BOX_WITH_TORQUE_BOUNDS)
    return -box, box


def input_scale(platform: Platform, options: FormulationOptions) -> np.ndarray:
    """Factor from the decision variable to the solver's ``u``, shape (n,).

    For the motor torque, ``2 c_f w_hover / J_r`` (N/s per N m): the solver
    then sees torques in units of the thrust rate they give at hover, and
    HPIPM's absolute tolerances, its barrier start and the input-rate
    regularisation keep the scale they have with ``u = gamma_dot``.
    Unscaled torques took 5 IPM iterations a step where the thrust rate
    takes 3 (docs/design.md).  1 for the thrust rate.
    """
    if options.decision_variable is InputVariable.THRUST_RATE:
        return np.ones(platform.n_rotors)
    # through the motor model's floor speed: a rotor idle at hover (possible with speed_min 0 on a
    # redundant platform) must not give a zero scale
    w_hover = np.asarray(rotor_speed(platform, ca.DM(platform.hover_thrusts()))).ravel()
    return 2.0 * platform.thrust_coefficients * w_hover / platform.rotor_inertias


def partial_condensing_blocks(horizon_steps: int) -> int:
    """The default partial-condensing horizon: about four shooting intervals a block."""
    return max(1, round(horizon_steps / 4))


def tilt_excess(x_eta: ca.SX, limit: float) -> ca.SX:
    """How far the body's z axis tilts beyond ``limit`` (rad), as ``max(0, cos(limit) - R_WB[2, 2])``.

    ``R_WB[2, 2] = cos(roll) cos(pitch)`` is the cosine of the tilt.  Zero
    inside the limit, so it costs nothing there; beyond it, an exterior
    penalty in the least-squares cost (no inequality: a soft box on roll and
    pitch took HPIPM from 3 to 5 iterations a step, docs/design.md).
    """
    return ca.fmax(0.0, math.cos(limit) - ca.cos(x_eta[0]) * ca.cos(x_eta[1]))


def state_range_limits(platform: Platform, n_features: int, options: FormulationOptions) -> np.ndarray:
    """Bounds on ``|x|`` beyond which a measured state is out of range, shape (nx,).

    The step falls back instead of solving from such a state; NaN fails too.
    """
    layout = StateLayout(platform.n_rotors, n_features)
    limits = np.full(layout.nx, np.inf)
    limits[layout.eta.start : layout.eta.start + 2] = options.max_abs_attitude_rad  # roll, pitch (Euler singularity)
    limits[layout.v] = options.max_speed_mps
    limits[layout.omega] = options.max_rate_radps
    limits[layout.gamma] = 10.0 * platform.thrust_bounds[1] + 1.0  # N, a wildly wrong force estimate
    limits[layout.p] = 1e6  # m: only non-finite positions are out of range
    limits[layout.c_beta] = 1e6  # recomputed from the pose anyway
    return limits


@dataclass(frozen=True)
class StateBoxes:
    """The box constraints on the states of nodes 1..N (acados ``idxbx``) and which are soft.

    In this order: the forces (eq. 8, hard); each feature's ``c_beta >= cos(alpha)``
    (eq. 11, soft unless ``FovConstraint.HARD``, only with perception).
    ``soft`` indexes into ``index``; the FoV slacks come first among the
    slacks (the C step reports their largest as ``max_slack``).
    """

    index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    soft: np.ndarray  # positions in index of the soft boxes
    l1: np.ndarray  # their exact (L1) penalties
    l2: np.ndarray  # and quadratic ones
    n_fov_slacks: int


def state_boxes(platform: Platform, n_features: int, options: FormulationOptions) -> StateBoxes:
    """The state boxes of the OCP (see :class:`StateBoxes`)."""
    layout = StateLayout(platform.n_rotors, n_features)
    g_lo, g_hi = platform.thrust_bounds
    index = [np.arange(layout.gamma.start, layout.gamma.stop)]
    lower, upper = [g_lo], [g_hi]
    soft, l1, l2 = [], [], []
    n_fov = 0
    if options.perception and n_features > 0:
        start = layout.nu
        index.append(np.arange(layout.c_beta.start, layout.c_beta.stop))
        lower.append(np.full(n_features, platform.sensor.cos_fov))
        upper.append(np.full(n_features, C_BETA_UPPER))
        if options.fov_constraint is FovConstraint.SOFT:
            n_fov = n_features
            soft.append(np.arange(start, start + n_features))
            # placeholders: the weights are run-time options (slack_weights)
            l1.append(np.full(n_features, RuntimeOptions().slack_l1))
            l2.append(np.full(n_features, RuntimeOptions().slack_l2))
    cat = lambda parts, kind=float: np.concatenate(parts).astype(kind) if parts else np.zeros(0, kind)  # noqa: E731
    return StateBoxes(cat(index, int), cat(lower), cat(upper), cat(soft, int), cat(l1), cat(l2), n_fov)


def node_cost_weights(plyt: ParameterLayout, horizon_steps: int, weights: CostWeights) -> np.ndarray:
    """The cost weights of every node (the ``cost_weights`` parameters), shape (N+1, 18 + P + 1 + n).

    Stages: ``[Q (18), 1 (P; the adaptive sqrt(q) scales the residual), 1
    (tilt; its weight is inside the residual), input_rate (n)]``.  The
    terminal node: ``terminal_scale`` times the first ``18 + P + 1`` of them
    (no input), zeros after.
    """
    w_ref = weights.reference_diagonal()
    stage = np.concatenate([w_ref, np.ones(plyt.n_features), [1.0], np.full(plyt.n_rotors, weights.input_rate)])
    terminal = np.zeros(plyt.n_cost_weights)
    terminal[: REFERENCE_DIM + plyt.n_features + 1] = weights.terminal_scale * np.concatenate(
        [w_ref, np.ones(plyt.n_features), [1.0]]
    )
    out = np.repeat(stage[None, :], horizon_steps + 1, axis=0)
    out[-1] = terminal
    return out


def slack_weights(platform: Platform, n_features: int, options: FormulationOptions, runtime: RuntimeOptions):
    """The exact and quadratic penalties ``(l1, l2)`` of the soft boxes (each (ns,)), or None without any.

    Set on the loaded solver (``zl``, ``zu``, ``Zl``, ``Zu`` of nodes 1..N),
    so that they are run-time options.
    """
    boxes = state_boxes(platform, n_features, options)
    if not boxes.soft.size:
        return None
    return np.full(boxes.soft.size, float(runtime.slack_l1)), np.full(boxes.soft.size, float(runtime.slack_l2))


def formulate_ocp(
    platform: Platform,
    n_features: int,
    horizon_steps: int,
    horizon_s: float,
    options: FormulationOptions,
    name: str,
):
    """Build the acados OCP of eq. (14).

    Returns
    -------
    (AcadosOcp, OcpDescription)
    """
    from ._acados import acados_template

    at = acados_template()
    model = build_model(platform, n_features, options.decision_variable)
    layout = model.layout
    plyt = ParameterLayout(n_features, platform.n_rotors)
    p = ca.SX.sym("p", plyt.n_params)
    feats = p[plyt.features]
    dt = horizon_s / horizon_steps
    # The solver's u is the decision variable times input_scale(): the same
    # order of magnitude whatever the decision variable (see input_scale).
    scale = input_scale(platform, options)
    u_solver = ca.SX.sym("u", layout.nu)

    # Substitute the parameter's feature block for the model's feature symbols,
    # and the scaled solver input for the model's input.
    def with_params(expr: ca.SX) -> ca.SX:
        syms, values = [model.u], [u_solver / ca.DM(scale)]
        if n_features:
            syms.append(model.features)
            values.append(feats)
        return ca.substitute([expr], syms, values)[0]

    am = at.AcadosModel()
    am.name = name
    am.x = model.x
    am.u = u_solver
    am.p = p
    if options.integrator is Integrator.DISCRETE_RK4:
        am.disc_dyn_expr = with_params(discrete_step(model, dt, rk4_substeps(platform, dt, options.decision_variable)))
    else:
        am.f_expl_expr = with_params(model.x_dot)
        am.xdot = ca.SX.sym("xdot", layout.nx)
        am.f_impl_expr = am.xdot - am.f_expl_expr

    y = with_params(model.y)
    yref = p[plyt.reference]
    out = model.outputs
    tracking = y[out.reference] - yref
    cb_residual = p[plyt.sqrt_weight] * (y[out.c_beta] - 1.0)
    tilt = math.sqrt(options.tilt_weight) * tilt_excess(x_eta=model.x[layout.eta], limit=options.tilt_limit_rad)
    # The input term regularises gamma_dot whatever u is, so that its weight
    # means the same in both formulations.
    residual = ca.vertcat(tracking, cb_residual, tilt, with_params(model.gamma_dot))
    residual_e = ca.vertcat(tracking, cb_residual, tilt)

    ocp = at.AcadosOcp()
    ocp.model = am
    ocp.dims.N = horizon_steps
    ocp.solver_options.tf = horizon_s
    # Placeholders until the controller sets its own (the weights are run-time options).
    placeholder = node_cost_weights(plyt, horizon_steps, CostWeights())
    ocp.parameter_values = _default_parameters(plyt, platform, placeholder[0])

    if options.cost_module is CostModule.NONLINEAR_LS:
        am.cost_y_expr, am.cost_y_expr_e = residual, residual_e
        ocp.cost.cost_type = ocp.cost.cost_type_e = "NONLINEAR_LS"
        # placeholders: NMPC.apply_runtime_options sets W on the loaded solver
        w, w_e = placeholder[0], placeholder[-1][: residual_e.numel()]
        ocp.cost.W, ocp.cost.W_e = np.diag(w), np.diag(w_e)
        ocp.cost.yref, ocp.cost.yref_e = np.zeros(w.size), np.zeros(w_e.size)
    else:
        ocp.cost.cost_type = ocp.cost.cost_type_e = "EXTERNAL"
        w = p[plyt.cost_weights]
        am.cost_expr_ext_cost, am.cost_expr_ext_cost_custom_hess = _gauss_newton_cost(
            residual, w, ca.vertcat(u_solver, model.x)
        )
        am.cost_expr_ext_cost_e, am.cost_expr_ext_cost_custom_hess_e = _gauss_newton_cost(
            residual_e, w[: residual_e.numel()], model.x
        )

    # --- constraints --------------------------------------------------------
    c = ocp.constraints
    boxes = state_boxes(platform, n_features, options)
    c.idxbx, c.lbx, c.ubx = boxes.index, boxes.lower, boxes.upper
    c.idxbx_e, c.lbx_e, c.ubx_e = boxes.index, boxes.lower, boxes.upper
    if boxes.soft.size:
        c.idxsbx = c.idxsbx_e = boxes.soft
        for suffix in ("", "_e"):
            for name, weight in (("zl", boxes.l1), ("zu", boxes.l1), ("Zl", boxes.l2), ("Zu", boxes.l2)):
                setattr(ocp.cost, name + suffix, weight)
    g_lo, g_hi = platform.thrust_bounds

    u_lo, u_hi = input_box(platform, options)
    if options.input_bounds is InputBounds.MOTOR_TORQUE and options.decision_variable is InputVariable.THRUST_RATE:
        am.con_h_expr = torque_from_thrust_rate(platform, model.x[layout.gamma], u_solver / ca.DM(scale))
        t_lo, t_hi = platform.torque_bounds
        c.lh, c.uh = t_lo, t_hi
    c.idxbu = np.arange(layout.nu)
    c.lbu, c.ubu = u_lo * scale, u_hi * scale
    c.x0 = hover_state(platform, n_features)

    # --- solver -------------------------------------------------------------
    so = ocp.solver_options
    so.qp_solver = options.qp_solver.name  # acados's spelling
    so.hessian_approx = "GAUSS_NEWTON"
    so.nlp_solver_type = options.nlp_solver.name
    if options.integrator is Integrator.DISCRETE_RK4:
        so.integrator_type = "DISCRETE"
    else:
        so.integrator_type = "ERK"
        so.sim_method_num_stages = 4
        so.sim_method_num_steps = rk4_substeps(platform, dt, options.decision_variable)
    if options.qp_solver.name.startswith("PARTIAL"):
        cond_n = options.qp_solver_cond_n or partial_condensing_blocks(horizon_steps)
        so.qp_solver_cond_N = int(min(max(cond_n, 1), horizon_steps))
    so.qp_solver_iter_max = options.qp_solver_iter_max
    so.hpipm_mode = options.hpipm_mode.name
    so.qp_solver_warm_start = options.qp_warm_start.value
    so.qp_tol = options.qp_tol
    so.qp_solver_ric_alg = options.qp_ric_alg.value
    so.qp_solver_cond_ric_alg = options.qp_ric_alg.value
    so.levenberg_marquardt = options.levenberg_marquardt
    so.print_level = 0
    if options.nlp_solver is NLPSolver.SQP:
        so.nlp_solver_max_iter = options.sqp_max_iter
        so.tol = options.sqp_tol
        so.qp_tol = min(options.qp_tol, options.sqp_tol * 1e-2)
    so.ext_fun_compile_flags = options.compile_flags

    desc = OcpDescription(
        model=model,
        params=plyt,
        horizon_steps=horizon_steps,
        horizon_s=horizon_s,
        u_bounds=(u_lo, u_hi),
        gamma_bounds=(g_lo, g_hi),
        input_scale=scale,
    )
    return ocp, desc


def guess_input_function(
    platform: Platform, input_variable: InputVariable, scale: np.ndarray, name: str = "guess_input"
) -> ca.Function:
    """``gamma (n) -> u (n)``: the solver's input of the first guess, which holds the forces ``gamma``.

    The motor torque that holds the (clamped) rotor speeds, clamped into the
    motor's range, times ``scale`` (:func:`input_scale`); zero for the thrust
    rate.  Zero torque would brake every rotor.
    """
    gamma = ca.SX.sym("gamma", platform.n_rotors)
    g_lo, g_hi = platform.thrust_bounds
    t_lo, t_hi = platform.torque_bounds
    held = ca.fmin(ca.fmax(holding_torque(platform, ca.fmin(ca.fmax(gamma, g_lo), g_hi)), t_lo), t_hi)
    hold = held if input_variable is InputVariable.MOTOR_TORQUE else ca.SX.zeros(platform.n_rotors)
    return ca.Function(name, [gamma], [hold * ca.DM(scale)])


def batched_step_sources(
    desc: OcpDescription, model_name: str, options: FormulationOptions, control_period_s: float
) -> tuple[dict, dict]:
    """CasADi functions and ``#define`` values that ``csrc/pnmpc_rti.c`` compiles with.

    The helper recomputes x0's ``c_beta`` in C from the same symbolic
    expression as the model, evaluates the adaptive weight law
    (:func:`pnmpc.weights.c_beta_weight_of_levels`), and turns the
    plan into motor commands with :func:`pnmpc.motor_model.motor_command_function`,
    so the hot path needs no Python arithmetic.
    """
    m = desc.model
    platform = m.platform
    functions = {}
    name = f"{model_name}_motor_command"
    functions[name] = motor_command_function(platform, m.input_variable, desc.u_bounds, control_period_s, name)
    name = f"{model_name}_guess_input"
    functions[name] = guess_input_function(platform, m.input_variable, desc.input_scale, name)
    if m.n_features:
        name = f"{model_name}_x0_c_beta"
        functions[name] = ca.Function(name, [m.x, m.features], [m.c_beta_algebraic])
        # the residual's factor sqrt(q(c_beta)) of every feature at one node (eq. 12)
        # at the levels of the step buffer's weight_law segment (c_beta_weight_levels)
        name = f"{model_name}_sqrt_weight"
        cb, levels = ca.SX.sym("c_beta", m.n_features), ca.SX.sym("levels", 4)
        functions[name] = ca.Function(name, [cb, levels], [ca.sqrt(c_beta_weight_of_levels(levels, cb))])
    config = {
        "PNMPC_NCB": m.n_features,
        "PNMPC_CB_START": m.layout.c_beta.start,
        "PNMPC_GAMMA_START": m.layout.gamma.start,
        "PNMPC_FEATURE_OFFSET": desc.params.features.start,
        "PNMPC_N_USER_PARAMS": desc.params.features.stop,  # reference and features: checked finite
        "PNMPC_X_LIMITS": state_range_limits(platform, m.n_features, options),
        "PNMPC_SQRT_WEIGHT_OFFSET": desc.params.sqrt_weight.start,
        "PNMPC_N_FOV_SLACKS": state_boxes(platform, m.n_features, options).n_fov_slacks,
        "PNMPC_INPUT_SCALE": desc.input_scale,
        "PNMPC_FN_SZ_W": max(f.sz_w() for f in functions.values()),
        "PNMPC_FN_SZ_IW": max(f.sz_iw() for f in functions.values()),
    }
    return functions, config


def _gauss_newton_cost(residual: ca.SX, w: ca.SX, wrt: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``0.5 r^T diag(w) r`` and its Gauss-Newton Hessian ``J^T diag(w) J``, J = dr/d(wrt)."""
    J = ca.jacobian(residual, wrt)
    return 0.5 * ca.dot(residual, w * residual), ca.mtimes([J.T, ca.diag(w), J])


def hover_state(platform: Platform, n_features: int) -> np.ndarray:
    """Level hover at the origin with the hover forces and ``c_beta = 1``."""
    layout = StateLayout(platform.n_rotors, n_features)
    x = np.zeros(layout.nx)
    x[layout.gamma] = platform.hover_thrusts()
    x[layout.c_beta] = 1.0
    return x


def _default_parameters(plyt: ParameterLayout, platform: Platform, weights: np.ndarray) -> np.ndarray:
    """A harmless parameter vector: features far along the optical axis, the cost ``weights``."""
    p = np.zeros(plyt.n_params)
    p[plyt.cost_weights] = weights
    feats = p[plyt.features].reshape(-1, FEATURE_DIM)
    feats[:, 0:3] = platform.sensor.position + 10.0 * platform.sensor.optical_axis
    p[plyt.features] = feats.ravel()
    return p
