"""The NMPC of eq. (14): regulation, RTI vs SQP, perception, torque bounds, fallback, cache.

Every test asserts numbers.  The plant here is the controller's own model
(the symbolic model with the motor torque as its input, held over the control
period as a motor would) integrated with RK4 at 1 ms, so the tests check the
optimiser, not model mismatch.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os

import numpy as np
import pytest
from numpy.testing import assert_allclose

import pnmpc
from pnmpc import ControllerArgumentError, Platform
from pnmpc.controller import Failure, SolverStatus
from pnmpc.model import (
    StateLayout,
    _numeric_functions,
    c_beta_from_pose,
    motor_torque_values,
    thrust_rate_values,
)
from pnmpc.ocp import hover_state
from pnmpc.options import (
    CBetaWeightLaw,
    CostModule,
    CostWeights,
    HPIPMMode,
    InputVariable,
    NLPSolver,
    QPSolver,
    QPWarmStart,
    RTIDriver,
    WarmStart,
)

CONTROL_PERIOD = 0.01  # s


@pytest.fixture(scope="module")
def ctrl(quad):
    return pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)


def simulate_nominal(platform, ctrl, x, reference_fn, feature_fn, duration, record=None):
    """Closed loop with the nominal model; returns the final state and the results."""
    layout = StateLayout(platform.n_rotors, ctrl.n_features)
    f = _numeric_functions(platform, ctrl.n_features, InputVariable.MOTOR_TORQUE)[0]
    results = []
    steps = int(round(duration / CONTROL_PERIOD))
    sub = 10
    h = CONTROL_PERIOD / sub
    for k in range(steps):
        t = k * CONTROL_PERIOD
        node_t = t + ctrl.dt * np.arange(ctrl.N + 1)
        feats = feature_fn(node_t)
        res = ctrl.step(x, reference_fn(node_t), feats)
        results.append(res)
        if record is not None:
            record(t, x, res)
        f_now = feats[0].ravel()
        tau = res.motor_torque
        for _ in range(sub):
            k1 = np.asarray(f(x, tau, f_now)).ravel()
            k2 = np.asarray(f(x + 0.5 * h * k1, tau, f_now)).ravel()
            k3 = np.asarray(f(x + 0.5 * h * k2, tau, f_now)).ravel()
            k4 = np.asarray(f(x + h * k3, tau, f_now)).ravel()
            x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
        x[layout.c_beta] = c_beta_from_pose(platform, x, f_now)
    return x, results


def static_feature(position):
    def fn(node_t):
        f = np.zeros((len(node_t), 1, 6))
        f[:, 0, 0:3] = position
        return f

    return fn


def hover_ref(ctrl, position):
    return lambda node_t: ctrl.hover_reference(position)


def test_hover_regulation_from_offset_converges_and_plans_respect_bounds(quad, ctrl):
    ctrl.reset()
    x = hover_state(quad, 1)
    x[0:3] = [0.4, -0.3, 1.8]  # 0.58 m from the hover point
    target = np.array([0.0, 0.0, 1.5])
    g_lo, g_hi = quad.thrust_bounds
    u_lo, u_hi = ctrl.u_bounds
    worst = {"gamma": 0.0, "u": 0.0}

    def record(t, x, res):
        gam = res.predicted_x[:, ctrl.layout.gamma]
        worst["gamma"] = max(worst["gamma"], np.max(g_lo - gam), np.max(gam - g_hi))
        worst["u"] = max(worst["u"], np.max(u_lo - res.predicted_input), np.max(res.predicted_input - u_hi))

    x, results = simulate_nominal(quad, ctrl, x, hover_ref(ctrl, target), static_feature([0, 0, 0]), 3.0, record)
    assert all(r.status is SolverStatus.SUCCESS for r in results)
    # 3 s is several closed-loop time constants: a 58 cm offset is gone to 2 cm.
    assert np.linalg.norm(x[0:3] - target) < 0.02
    assert np.linalg.norm(x[3:6]) < 0.02
    assert np.abs(x[6:8]).max() < 0.01
    # Hard bounds hold along every plan (QP tolerance 1e-6 scaled by the bound).
    assert worst["gamma"] <= 1e-5
    assert worst["u"] <= 1e-5
    # The applied forces converge to the hover forces.
    assert_allclose(x[ctrl.layout.gamma], quad.hover_thrusts(), atol=0.02)


def fixed_problem(quad, ctrl):
    x = hover_state(quad, 1)
    x[0:3] = [0.3, 0.2, 1.3]
    x[3:6] = [0.2, -0.1, 0.0]
    ref = ctrl.hover_reference((0.0, 0.0, 1.5))
    feats = static_feature([0.2, 0.1, 0.0])(np.zeros(ctrl.N + 1))
    return x, ref, feats


# A constant perception weight makes differently configured solvers solve the same NLP.
SAME_NLP = dict(warm_start=WarmStart.PREVIOUS, c_beta_weight=CBetaWeightLaw(low=50.0, high=50.0))


def converge_pair(quad, steps, options_a, options_b):
    """Two controllers stepped on the same fixed problem; their last results."""
    a_ctrl = pnmpc.NMPC(quad, n_features=1, **SAME_NLP, **options_a)
    b_ctrl = pnmpc.NMPC(quad, n_features=1, **SAME_NLP, **options_b)
    x, ref, feats = fixed_problem(quad, a_ctrl)
    for _ in range(steps):
        a = a_ctrl.step(x, ref, feats)
        b = b_ctrl.step(x, ref, feats)
    return a, b


def test_repeated_rti_converges_to_full_sqp_solution(quad):
    # A constant perception weight makes both solvers solve the same NLP.
    common = dict(
        c_beta_weight=CBetaWeightLaw(low=50.0, high=50.0),
        warm_start=WarmStart.PREVIOUS,
        qp_tol=1e-9,
    )
    rti = pnmpc.NMPC(quad, n_features=1, **common)
    sqp = pnmpc.NMPC(quad, n_features=1, nlp_solver=NLPSolver.SQP, sqp_tol=1e-8, **common)
    x, ref, feats = fixed_problem(quad, rti)
    ref_sol = sqp.step(x, ref, feats)
    # acados's stationarity residual does not reach sqp_tol here (it stays near
    # 3.3 although the iterate has stopped moving), so SQP ends at its
    # iteration limit; test_sqp_solution_is_first_order_optimal checks the
    # optimality of this point independently.
    assert ref_sol.status in (SolverStatus.SUCCESS, SolverStatus.MAX_ITERATIONS)
    again = sqp.step(x, ref, feats)  # restarted from its own solution: a fixed point
    assert_allclose(again.predicted_input, ref_sol.predicted_input, atol=1e-9)
    gaps = []
    for _ in range(40):
        res = rti.step(x, ref, feats)
        gaps.append(np.abs(res.predicted_input - ref_sol.predicted_input).max())
    u_scale = np.abs(ref_sol.predicted_input).max()
    # Gauss-Newton RTI on a fixed problem is a full-step SQP: it contracts.
    assert gaps[-1] < 1e-6 * max(u_scale, 1.0)
    assert gaps[-1] < 1e-3 * gaps[0]
    assert_allclose(res.predicted_x, ref_sol.predicted_x, atol=1e-7)


def test_sqp_solution_is_first_order_optimal(quad):
    """Independent KKT check: the reduced gradient of (14a) vanishes on free inputs.

    The cost is rebuilt here from the model: acados integrates the stage cost
    over the interval (scaling by dt) and adds the terminal cost unscaled.
    """
    import casadi as ca

    from pnmpc.model import build_model, discrete_step, output_map

    sqp = pnmpc.NMPC(
        quad,
        n_features=1,
        nlp_solver=NLPSolver.SQP,
        perception=False,  # no soft constraints: the reduced gradient is the whole story
        warm_start=WarmStart.PREVIOUS,
        qp_tol=1e-9,
        sqp_max_iter=40,
    )
    x, ref, feats = fixed_problem(quad, sqp)
    sol = sqp.step(x, ref, feats)
    model = build_model(quad, 1, sqp.input_variable)  # the motor torques are the decision variable
    step = ca.Function("F", [model.x, model.u, model.features], [discrete_step(model, sqp.dt)])
    thrust_rate = ca.Function("gd", [model.x, model.u], [model.gamma_dot])
    W = np.diag(sqp.options.weights.reference_diagonal())
    r_u = sqp.options.weights.input_rate
    w_e = sqp.options.weights.terminal_scale

    def cost(U):
        xk = sol.predicted_x[0].copy()
        J = 0.0
        for k in range(sqp.N):
            e = output_map(quad, xk, U[k], feats[k])[:18] - ref[k]
            gd = np.asarray(thrust_rate(xk, U[k])).ravel()  # the input term regularises gamma_dot
            J += sqp.dt * (e @ W @ e + r_u * gd @ gd)
            xk = np.asarray(step(xk, U[k], feats[k].ravel())).ravel()
        e = output_map(quad, xk, U[-1], feats[-1])[:18] - ref[-1]
        return J + w_e * (e @ W @ e)

    U = sol.predicted_input
    eps = 1e-6
    grad = np.zeros_like(U)
    for k in range(U.shape[0]):
        for i in range(U.shape[1]):
            d = np.zeros_like(U)
            d[k, i] = eps
            grad[k, i] = (cost(U + d) - cost(U - d)) / (2 * eps)
    lo, hi = sqp.u_bounds
    at_lo = U <= lo + 1e-7
    at_hi = U >= hi - 1e-7
    free = ~(at_lo | at_hi)
    # Stationarity in the solver's own units (u scaled by input_scale, N/s at hover), where sqp_tol applies.
    grad = grad / sqp.input_scale
    scale = np.abs(grad).max()
    assert free.sum() > 40
    # central differences with eps = 1e-6 are accurate to ~1e-8 here
    assert np.abs(grad[free]).max() < 1e-6 * max(scale, 1.0)
    # sign conditions of the bound multipliers
    assert (grad[at_lo].min() if at_lo.any() else 0.0) > -1e-6
    assert (grad[at_hi].max() if at_hi.any() else 0.0) < 1e-6


def test_full_condensing_qpoases_matches_hpipm(quad):
    a, b = converge_pair(quad, 15, dict(qp_tol=1e-9), dict(qp_tol=1e-9, qp_solver=QPSolver.FULL_CONDENSING_QPOASES))
    assert a.status is SolverStatus.SUCCESS and b.status is SolverStatus.SUCCESS
    # Both converge to the same KKT point; qpOASES is an active-set solver, HPIPM an IPM.
    assert_allclose(b.predicted_input, a.predicted_input, atol=1e-5 * max(1.0, np.abs(a.predicted_input).max()))


def test_feature_just_outside_view_is_brought_back(quad, ctrl):
    ctrl.reset()
    cos_alpha = quad.sensor.cos_fov
    height = 1.5
    x = hover_state(quad, 1)
    x[0:3] = [0.0, 0.0, height]
    # Just outside the cone: the view radius on the ground is (h + 0.05) tan(alpha).
    radius = (height + 0.05) * math.tan(quad.sensor.fov_half_angle)
    feature = np.array([1.1 * radius, 0.0, 0.0])
    feature_state = np.r_[feature, 0.0, 0.0, 0.0][None]
    cb0 = c_beta_from_pose(quad, x, feature_state)
    assert cb0[0] < cos_alpha - 0.01
    cbs = []
    x, results = simulate_nominal(
        quad,
        ctrl,
        x,
        hover_ref(ctrl, [0.0, 0.0, height]),
        static_feature(feature),
        2.0,
        record=lambda t, x, res: cbs.append((t, c_beta_from_pose(quad, x, feature_state)[0])),
    )
    cbs = np.array(cbs)
    assert all(r.ok for r in results)
    # Within 1 s the feature is back inside the FoV and stays there.
    after = cbs[cbs[:, 0] >= 1.0, 1]
    assert after.min() >= cos_alpha - 2e-3
    # The very first plan already predicts the recovery: c_beta at the horizon's end is inside.
    assert results[0].predicted_x[-1, ctrl.layout.c_beta][0] >= cos_alpha - 0.02
    # The slack was used while the feature was out of view.
    assert results[0].max_slack > 0.0


@pytest.mark.parametrize("variable", [InputVariable.MOTOR_TORQUE, InputVariable.THRUST_RATE])
def test_eq9_holds_over_the_whole_planned_horizon(quad, variable):
    """Eq. 9 on every planned interval, from the plan itself (not the clamped command): the torque box
    of the default formulation, and the nonlinear torque constraint of u = gamma_dot."""
    ctrl = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, input_variable=variable)
    tau_lo, tau_hi = quad.torque_bounds
    x = hover_state(quad, 1)
    x[0:3] = [0.0, 0.0, 1.0]
    plans = []

    def record(t, x, res):
        if variable is InputVariable.MOTOR_TORQUE:
            tau = res.predicted_input
        else:  # the torque each planned gamma_dot needs at the planned forces
            tau = motor_torque_values(quad, res.predicted_x[:-1, ctrl.layout.gamma], res.predicted_input)
        plans.append((tau.min(), tau.max(), res.torque_excess))

    # A 1 m climb step asks for more thrust rate than the motors can give.
    simulate_nominal(quad, ctrl, x, hover_ref(ctrl, [0.0, 0.0, 2.0]), static_feature([0, 0, 0]), 1.0, record)
    plans = np.array(plans)
    tol = 1e-4 * tau_hi.max()  # the QP tolerance
    assert plans[:, 0].min() >= tau_lo.min() - tol
    assert plans[:, 1].max() <= tau_hi.max() + tol
    assert plans[:, 2].max() <= tol  # the reported excess of the first input agrees
    # The constraint is active: the plan reaches a limit.
    assert plans[:, 1].max() >= 0.98 * tau_hi.max() or plans[:, 0].min() <= tau_lo.min() + 0.02 * tau_hi.max()


def test_the_reported_torque_excess_is_the_plans_own():
    """motor_command_function measures the plan's torque before any clamp (it is the solver's check)."""
    from pnmpc.model import motor_command_function

    quad = Platform.preset("quad_x")
    t_lo, t_hi = quad.torque_bounds
    gamma = quad.hover_thrusts()
    fn = motor_command_function(quad, InputVariable.MOTOR_TORQUE, quad.torque_bounds, CONTROL_PERIOD)
    *_, tau, excess = fn(gamma, 10 * t_hi)
    assert_allclose(np.asarray(tau).ravel(), t_hi) and float(excess) == pytest.approx(9 * t_hi.max())
    *_, tau, excess = fn(gamma, -0.05 * np.ones(4))
    assert_allclose(np.asarray(tau).ravel(), t_lo) and float(excess) == pytest.approx(0.05)
    *_, tau, excess = fn(gamma, 0.5 * t_hi)
    assert float(excess) == 0.0


def test_injected_failures_fall_back_then_recover(quad):
    K = 3
    ctrl = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, max_consecutive_failures=K)
    x = hover_state(quad, 1)
    x[0:3] = [0.1, 0.0, 1.5]
    ref = ctrl.hover_reference((0.0, 0.0, 1.5))
    feats = static_feature([0, 0, 0])(np.zeros(ctrl.N + 1))
    good = [ctrl.step(x, ref, feats) for _ in range(5)]
    assert all(r.status is SolverStatus.SUCCESS for r in good)
    plan = good[-1].predicted_input
    u_lo, u_hi = ctrl.u_bounds
    tau_lo, tau_hi = quad.torque_bounds
    g_lo, g_hi = quad.thrust_bounds

    bad = x.copy()
    bad[4] = np.nan
    statuses = []
    for i in range(K + 2):
        r = ctrl.step(bad, ref, feats)
        statuses.append(r.status)
        assert r.failure is Failure.NAN
        assert np.isfinite(r.u).all() and np.isfinite(r.motor_torque).all()
        assert np.all(r.motor_torque >= tau_lo - 1e-12) and np.all(r.motor_torque <= tau_hi + 1e-12)
        assert np.all(r.gamma_command >= g_lo - 1e-12) and np.all(r.gamma_command <= g_hi + 1e-12)
        # gamma_dot is what the commanded torque gives at the current forces
        assert_allclose(r.u, thrust_rate_values(quad, x[ctrl.layout.gamma], r.motor_torque), rtol=1e-12, atol=1e-9)
        if i == 0:  # the previous plan, shifted by one control period (0.2 of a node, rounds to 0)
            assert_allclose(r.motor_torque, np.clip(plan[0], u_lo, u_hi))
        assert r.consecutive_failures == i + 1
    assert statuses[:K] == [SolverStatus.FALLBACK_SHIFTED_PLAN] * K
    assert statuses[K:] == [SolverStatus.FALLBACK_HOVER] * 2

    # An out-of-range state (beyond the Euler singularity guard) falls back too.
    tilted = x.copy()
    tilted[7] = 1.5
    r = ctrl.step(tilted, ref, feats)
    assert r.failure is Failure.STATE_OUT_OF_RANGE and r.status is SolverStatus.FALLBACK_HOVER

    # The hover command steers the forces towards hover.
    low = x.copy()
    low[ctrl.layout.gamma] = 0.5 * quad.hover_thrusts()
    low[4] = np.nan
    r = ctrl.step(low, ref, feats)
    assert np.all(r.u > 0)

    # Recovery: a valid state gives a successful solve and the counters reset.
    rec = [ctrl.step(x, ref, feats) for _ in range(3)]
    assert all(r.status is SolverStatus.SUCCESS for r in rec)
    assert rec[-1].consecutive_failures == 0
    assert_allclose(rec[-1].u, good[-1].u, atol=0.5)
    assert ctrl.failure_counts[Failure.NAN] == K + 3


def test_split_rti_equals_step(quad):
    a = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    b = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    x, ref, feats = fixed_problem(quad, a)
    for _ in range(5):
        ra = a.step(x, ref, feats)
        b.prepare(ref, feats)
        rb = b.feedback(x)
        assert_allclose(rb.u, ra.u, rtol=1e-10, atol=1e-10)
        assert rb.feedback_time_ms <= rb.solve_time_ms + 1e-9
        x = ra.predicted_x[1].copy()


@pytest.mark.parametrize(
    "weights", [None, CostWeights(position=(600.0, 20.0, 80.0), input_rate=1e-3, terminal_scale=5.0)]
)
def test_external_gauss_newton_cost_gives_the_nonlinear_ls_steps(quad, weights):
    # The default cost module hands acados the Gauss-Newton Hessian written out
    # by CasADi; it must be the same QP as acados's own NONLINEAR_LS module.
    # The weights are run-time options, read from the parameters by the one and
    # set as W on the loaded solver for the other: other weights, the same QP.
    kw = {} if weights is None else {"weights": weights}
    a = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, **kw)
    b = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, cost_module=CostModule.NONLINEAR_LS, **kw)
    assert a.options.cost_module is CostModule.EXTERNAL_GAUSS_NEWTON
    x, ref, feats = fixed_problem(quad, a)
    for _ in range(6):
        ra, rb = a.step(x, ref, feats), b.step(x, ref, feats)
        assert ra.qp_iterations == rb.qp_iterations
        assert_allclose(
            ra.predicted_input, rb.predicted_input, rtol=0, atol=1e-8 * max(1.0, np.abs(rb.predicted_input).max())
        )
        assert_allclose(ra.predicted_x, rb.predicted_x, rtol=0, atol=1e-9)
        x = ra.predicted_x[1].copy()


def test_dual_warm_start_saves_ipm_iterations_and_keeps_the_solution(quad):
    # acados cold-starts the first QP of each call unless told otherwise; the
    # option must really reuse the duals, and must not change the answer.
    common = dict(control_period_s=CONTROL_PERIOD, hpipm_mode=HPIPMMode.SPEED, qp_tol=1e-6)
    cold = pnmpc.NMPC(quad, n_features=1, **common)
    warm = pnmpc.NMPC(quad, n_features=1, qp_warm_start=QPWarmStart.PRIMAL_DUAL, **common)
    x = hover_state(quad, 1)
    x[0:3] = [0.3, 0.2, 1.3]
    iters_cold, iters_warm, du = [], [], []
    for k in range(60):
        t = CONTROL_PERIOD * k + warm.dt * np.arange(warm.N + 1)
        feats = np.zeros((warm.N + 1, 1, 6))
        feats[:, 0, 0], feats[:, 0, 3] = 0.5 * np.sin(2 * t), np.cos(2 * t)  # a marker swinging along x
        ref = warm.hover_reference((0.0, 0.0, 1.5))
        ref[:, 0] = feats[:, 0, 0]
        rc, rw = cold.step(x, ref, feats), warm.step(x, ref, feats)
        assert rc.ok and rw.ok
        iters_cold.append(rc.qp_iterations)
        iters_warm.append(rw.qp_iterations)
        du.append(np.abs(rc.u - rw.u).max())
        x = rc.predicted_x[1].copy()
    assert np.mean(iters_warm) <= np.mean(iters_cold) - 1.0  # measured 2.6 against 4.2
    # Both solve each QP to 1e-6; 1e-2 N/s is 1e-4 of the u box (measured 7e-4 N/s).
    assert max(du) < 1e-2


def test_rejected_arguments_leave_the_controller_usable(quad):
    c = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    x, ref, feats = fixed_problem(quad, c)
    first = c.step(x, ref, feats)
    bad = feats.copy()
    bad[7, 0, 2] = np.nan
    with pytest.raises(ControllerArgumentError, match="features must be finite"):
        c.step(x, ref, bad)
    with pytest.raises(ControllerArgumentError, match="features must be finite"):
        c.prepare(ref, bad)  # the split RTI's preparation checks the same way
    # The C step checks before it touches the solver: the warm start survives.
    twin = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    twin.step(x, ref, feats)
    res, expected = c.step(x, ref, feats), twin.step(x, ref, feats)
    assert res.ok and first.ok
    assert_allclose(res.u, expected.u, rtol=1e-12, atol=1e-12)


def test_x0_c_beta_is_recomputed_from_the_pose(quad, ctrl):
    ctrl.reset()
    x, ref, feats = fixed_problem(quad, ctrl)
    x[ctrl.layout.c_beta] = -5.0  # nonsense: must be replaced
    res = ctrl.step(x, ref, feats)
    expected = c_beta_from_pose(quad, x, feats[0])
    assert_allclose(res.predicted_x[0, ctrl.layout.c_beta], expected, rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(x=np.zeros(5)), r"x must have shape \(12 \+ n \+ P,\) = \(17,\), got \(5,\)"),
        (dict(reference=np.zeros((20, 18))), r"reference must have shape \(N\+1, 18\) = \(21, 18\)"),
        (dict(features=np.zeros((21, 2, 6))), r"built for P = 1 features, got 2"),
        (dict(reference=np.full((21, 18), np.nan)), r"reference must be finite"),
        (dict(features=np.full((21, 1, 6), np.inf)), r"features must be finite"),
    ],
)
def test_bad_step_arguments_raise_typed_errors(quad, ctrl, kwargs, match):
    x, ref, feats = fixed_problem(quad, ctrl)
    args = dict(x=x, reference=ref, features=feats)
    args.update(kwargs)
    with pytest.raises(ControllerArgumentError, match=match):
        ctrl.step(**args)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_features=-1), "n_features must be an integer"),
        (dict(horizon_steps=1), "horizon_steps must be an integer in"),
        (dict(horizon_s=0.0), r"horizon_s must be a number in \(0, 60\]"),
        (dict(qp_solver="HPIPM"), "option 'qp_solver' must be one of QPSolver"),
        (dict(no_such_option=1), "unknown NMPC option 'no_such_option'"),
        (dict(qp_warm_start=QPWarmStart.PRIMAL_DUAL), "PRIMAL_DUAL needs hpipm_mode=HPIPMMode.SPEED"),
        (
            dict(
                qp_warm_start=QPWarmStart.PRIMAL_DUAL,
                qp_solver=QPSolver.FULL_CONDENSING_QPOASES,
                hpipm_mode=HPIPMMode.SPEED,
            ),
            "PRIMAL_DUAL is refused with QPSolver.FULL_CONDENSING_QPOASES",
        ),
        (dict(step_binding="ctypes"), "option 'step_binding' must be one of StepBinding.AUTO"),
        (dict(rti_driver="lean"), "option 'rti_driver' must be one of RTIDriver.AUTO"),
        (dict(rti_driver=RTIDriver.LEAN, nlp_solver=NLPSolver.SQP), "RTIDriver.LEAN drives real-time iterations only"),
    ],
)
def test_bad_construction_arguments_raise_typed_errors(quad, kwargs, match):
    with pytest.raises(ControllerArgumentError, match=match):
        pnmpc.NMPC(quad, **kwargs)


def _build_in_subprocess(cache_dir, queue):
    import os

    os.environ["PNMPC_CACHE_DIR"] = cache_dir
    import pnmpc as p

    ctrl = p.NMPC(p.Platform.preset("quad_x"), n_features=0, horizon_steps=10)
    queue.put(ctrl.cache_entry.built_now)


def test_cache_hits_and_concurrent_builds_do_not_collide(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_build_in_subprocess, args=(str(cache), queue)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=300)
    assert [p.exitcode for p in procs] == [0, 0]
    built = sorted(queue.get(timeout=5) for _ in procs)
    # Exactly one process compiled; the other waited on the lock and loaded its build.
    assert built == [False, True]
    entries = sorted(p.name for p in (cache / "solvers").iterdir() if not p.name.endswith(".lock"))
    assert len(entries) == 1 and ".tmp-" not in entries[0]
    # Both also loaded the one build of the CPython step binding.
    stepper = [p for p in (cache / "stepper").iterdir() if not p.name.endswith(".lock")]
    assert len(stepper) == 1 and (stepper[0] / "pnmpc-build.json").exists()

    monkeypatch.setenv("PNMPC_CACHE_DIR", str(cache))
    lib = next((cache / "solvers" / entries[0]).glob("libacados_ocp_solver_*.so"))
    mtime = lib.stat().st_mtime_ns
    again = pnmpc.NMPC(Platform.preset("quad_x"), n_features=0, horizon_steps=10)
    assert again.cache_entry.built_now is False
    assert lib.stat().st_mtime_ns == mtime
    # A different problem gets a different entry.
    other = pnmpc.NMPC(Platform.preset("quad_x"), n_features=0, horizon_steps=12)
    assert other.cache_entry.directory != again.cache_entry.directory


def test_the_compile_flags_do_not_change_the_numbers(quad, ctrl):
    """The tests build their solvers at -O0 (conftest, PNMPC_COMPILE_FLAGS); users get -O2.

    The same closed loop, bit for bit, on a solver built with the users' default: an offset
    to regulate away and a feature starting outside the cone (the FoV slack active).
    """
    from pnmpc.options import COMPILE_FLAGS_ENV, DEFAULT_COMPILE_FLAGS

    assert ctrl.options.compile_flags == os.environ[COMPILE_FLAGS_ENV]
    if ctrl.options.compile_flags == DEFAULT_COMPILE_FLAGS:
        pytest.skip("the suite runs at the users' flags (PNMPC_TEST_COMPILE_FLAGS): nothing to compare")
    users = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, compile_flags=DEFAULT_COMPILE_FLAGS)
    for c, flags in ((ctrl, ctrl.options.compile_flags), (users, DEFAULT_COMPILE_FLAGS)):
        makefile = (c.cache_entry.directory / "Makefile").read_text()
        assert f" {flags}" in next(line for line in makefile.splitlines() if line.startswith("CFLAGS")), flags
    runs = []
    for c in (ctrl, users):
        c.reset()
        x = hover_state(quad, 1)
        x[0:3] = [0.4, -0.3, 1.8]
        radius = 1.85 * math.tan(quad.sensor.fov_half_angle)
        _, results = simulate_nominal(
            quad, c, x, hover_ref(c, [0.0, 0.0, 1.5]), static_feature([1.1 * radius, 0.0, 0.0]), 1.0
        )
        runs.append(results)
    assert max(r.max_slack for r in runs[0]) > 0.0  # the soft constraint was active
    for a, b in zip(*runs):
        assert a.status == b.status and a.qp_iterations == b.qp_iterations
        assert np.array_equal(a.motor_torque, b.motor_torque) and np.array_equal(a.predicted_x, b.predicted_x)


def test_a_bad_compile_flags_variable_is_named(monkeypatch):
    from pnmpc.options import COMPILE_FLAGS_ENV, FormulationOptions

    monkeypatch.setenv(COMPILE_FLAGS_ENV, "-O2; rm -rf /")
    with pytest.raises(ControllerArgumentError, match=f"environment variable {COMPILE_FLAGS_ENV} must be"):
        FormulationOptions()
    monkeypatch.setenv(COMPILE_FLAGS_ENV, "-O1 -g")
    assert FormulationOptions().compile_flags == "-O1 -g"
    monkeypatch.delenv(COMPILE_FLAGS_ENV)
    assert FormulationOptions().compile_flags == "-O2"


def test_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    import pnmpc._acados as acados_env
    from pnmpc import SolverBuildError

    monkeypatch.setenv("PNMPC_CACHE_DIR", str(tmp_path / "empty-cache"))
    real_which = acados_env.shutil.which
    monkeypatch.setattr(acados_env.shutil, "which", lambda tool: None if tool == "gcc" else real_which(tool))
    with pytest.raises(SolverBuildError, match=r"needs gcc on PATH"):
        pnmpc.NMPC(Platform.preset("quad_x"), n_features=0, horizon_steps=7)


def test_erk_integrator_gives_the_same_plan_as_discrete_rk4(quad):
    """Both are 4-stage RK4 over one interval; for a static feature only the
    perception state's integration differs (RK4 of c_beta_dot against the exact
    difference), which is O(dt^5) per interval."""
    from pnmpc.options import Integrator

    a, b = converge_pair(quad, 20, {}, dict(integrator=Integrator.ERK))
    t_lo, t_hi = quad.torque_bounds
    assert np.abs(b.predicted_input - a.predicted_input).max() < 2e-3 * (t_hi - t_lo).max()  # N m
    # the two c_beta integrations differ by ~3e-4 relative, which the plans inherit (with the
    # motor torque as the input, up to 5e-4 rad/s in the body rates)
    assert_allclose(b.predicted_x[:, :12], a.predicted_x[:, :12], rtol=1e-3, atol=1e-3)


def _assert_identical_steps(a, b, k):
    """Two StepResults of step k agree bit for bit (timings aside)."""
    assert (a.status, a.failure, a.qp_iterations) == (b.status, b.failure, b.qp_iterations), k
    for name in ("u", "gamma_command", "motor_torque", "rotor_speed", "predicted_x", "predicted_input"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at step {k}")
    assert a.max_slack == b.max_slack, k


def _bindings_trajectory(c, quad, split):
    """Eight steps along a moving reference, fed the argument kinds a user may pass."""
    x, ref, feats = fixed_problem(quad, c)
    x, feats = x[: c.layout.nx], feats[:, : c.n_features]  # c_beta is the last state
    out = []
    for k in range(8):
        r = ref.copy()
        r[:, 0] += 0.05 * k
        args = [x, r, feats]
        if k == 3:
            # converted by the checked path (a P = 0 list would lose its last axis)
            args = [x.tolist(), r.tolist(), feats.tolist() if c.n_features else feats]
        if k == 4:
            args = [x, np.asfortranarray(r), feats]  # not C-contiguous
        if split and k % 2:
            c.prepare(args[1], args[2])
            res = c.feedback(args[0])
        else:
            res = c.step(*args)
        out.append(res)
        x = res.predicted_x[1].copy()
    bad = x.copy()
    bad[0] = np.nan
    out.append(c.step(bad, ref, feats))  # a fallback goes through the same path
    return out


@pytest.mark.parametrize("n_features", [1, 0])
def test_extension_and_ctypes_bindings_give_identical_steps(quad, n_features):
    from pnmpc.options import StepBinding

    ext = pnmpc.NMPC(quad, n_features=n_features, control_period_s=CONTROL_PERIOD, step_binding=StepBinding.EXTENSION)
    ref = pnmpc.NMPC(quad, n_features=n_features, control_period_s=CONTROL_PERIOD, step_binding=StepBinding.CTYPES)
    assert (ext.step_binding, ref.step_binding) == (StepBinding.EXTENSION, StepBinding.CTYPES)
    # The binding does not enter the solver's cache key: both load one build.
    assert ext.cache_entry.directory == ref.cache_entry.directory
    for split in (False, True):
        ext.reset()
        ref.reset()
        for k, (a, b) in enumerate(zip(_bindings_trajectory(ext, quad, split), _bindings_trajectory(ref, quad, split))):
            _assert_identical_steps(a, b, k)
    assert a.status is SolverStatus.FALLBACK_SHIFTED_PLAN and a.failure is Failure.NAN
    # The arrays of a result are its own, not views of the shared buffer.
    no_features = np.zeros((ext.N + 1, n_features, 6))
    first = ext.step(hover_state(quad, n_features), ext.hover_reference(), no_features)
    kept = first.predicted_x.copy()
    second = ext.step(first.predicted_x[1].copy(), ext.hover_reference((0.5, 0, 1)), no_features)
    np.testing.assert_array_equal(first.predicted_x, kept)
    assert not np.shares_memory(first.u, second.u)


def _driver_trajectory(c, quad):
    """60 steps after a marker that moves back and forth (FoV active), with a NaN
    state at step 30 (fallback, reset, recovery) and every third step split."""
    from pnmpc.bench import _marker

    f, _, _ = _numeric_functions(quad, 1)
    x = hover_state(quad, 1)
    x[2] = 1.5
    out = []
    for k in range(60):
        feats = _marker(k * CONTROL_PERIOD + c.dt * np.arange(c.N + 1))[:, None, :]
        feats[:, 0, 0] *= 2.5  # far enough to push the marker to the edge of the view
        ref = c.hover_reference()
        ref[:, 0:3] = feats[:, 0, 0:3] + [0.0, 0.0, 1.5]
        x_in = x.copy()
        if k == 30:
            x_in[3] = np.nan
        if k % 3 == 2:
            c.prepare(ref, feats)
            res = c.feedback(x_in)
        else:
            res = c.step(x_in, ref, feats)
        out.append(res)
        x = x + CONTROL_PERIOD * np.asarray(f(x, res.u, feats[0, 0])).ravel()
    return out


def test_lean_and_acados_rti_drivers_give_identical_steps(quad):
    if not pnmpc._acados.lean_rti_feedback_call():
        pytest.skip("the installed libacados is not a build the lean RTI driver was checked against")
    lean = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, rti_driver=RTIDriver.LEAN)
    acados = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, rti_driver=RTIDriver.ACADOS)
    assert (lean.rti_driver, acados.rti_driver) == (RTIDriver.LEAN, RTIDriver.ACADOS)
    assert pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD).rti_driver is RTIDriver.LEAN  # AUTO
    # The driver does not enter the solver's cache key: both load one build.
    assert lean.cache_entry.directory == acados.cache_entry.directory
    a_run, b_run = _driver_trajectory(lean, quad), _driver_trajectory(acados, quad)
    for k, (a, b) in enumerate(zip(a_run, b_run)):
        _assert_identical_steps(a, b, k)
        if a.ok:  # the lean driver keeps acados's timers (a split step's solve time includes prepare())
            assert 0 < a.feedback_time_ms <= a.solve_time_ms
            assert k % 3 == 2 or a.solve_time_ms < a.step_time_ms
    assert a_run[30].failure is Failure.NAN and all(r.ok for r in a_run[31:])
    assert max(r.max_slack for r in a_run) > 1e-3  # the FoV constraint was active somewhere


def test_controllers_of_one_problem_step_in_parallel_threads(quad):
    # Controllers of the same problem share one generated library and the C
    # step runs without the GIL, so the library must keep no mutable state
    # (its scratch buffers live on the stack).
    import threading

    ctrls = [pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD) for _ in range(2)]
    assert ctrls[0].cache_entry.directory == ctrls[1].cache_entry.directory

    def run(c, sign, out):
        c.reset()
        x, ref, feats = fixed_problem(quad, c)
        for k in range(300):
            r = ref.copy()
            r[:, 0] += sign * 0.6 * math.sin(0.05 * k)
            res = c.step(x, r, feats)
            out.append(res.u.copy())
            x = res.predicted_x[1].copy()

    alone = [[], []]
    for i, c in enumerate(ctrls):
        run(c, (1, -1)[i], alone[i])
    together = [[], []]
    threads = [threading.Thread(target=run, args=(c, (1, -1)[i], together[i])) for i, c in enumerate(ctrls)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(2):
        np.testing.assert_array_equal(np.array(together[i]), np.array(alone[i]))


def test_lean_rti_driver_needs_sqp_rti_and_a_checked_libacados(tmp_path, monkeypatch):
    from pnmpc._solver_handle import resolve_rti_driver as _resolve_rti_driver

    call = 0x159
    assert _resolve_rti_driver(RTIDriver.AUTO, NLPSolver.SQP_RTI, call) is RTIDriver.LEAN
    assert _resolve_rti_driver(RTIDriver.LEAN, NLPSolver.SQP_RTI, call) is RTIDriver.LEAN
    assert _resolve_rti_driver(RTIDriver.ACADOS, NLPSolver.SQP_RTI, call) is RTIDriver.ACADOS
    assert _resolve_rti_driver(RTIDriver.AUTO, NLPSolver.SQP, call) is RTIDriver.ACADOS
    assert _resolve_rti_driver(RTIDriver.AUTO, NLPSolver.SQP_RTI, 0) is RTIDriver.ACADOS
    with pytest.raises(pnmpc.SolverBuildError, match=r"libacados.so .* is not one: use RTIDriver.AUTO"):
        _resolve_rti_driver(RTIDriver.LEAN, NLPSolver.SQP_RTI, 0)
    # Another libacados (a user's own ACADOS_SOURCE_DIR, another version) is not a checked build.
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "libacados.so").write_bytes(b"\x7fELF another build")
    monkeypatch.setattr(pnmpc._acados, "acados_root", lambda: tmp_path)
    pnmpc._acados.lean_rti_feedback_call.cache_clear()
    try:
        assert pnmpc._acados.lean_rti_feedback_call() == 0
    finally:
        pnmpc._acados.lean_rti_feedback_call.cache_clear()


def test_auto_binding_falls_back_to_ctypes_with_a_warning(quad, monkeypatch):
    import pnmpc._stepper as stepper
    from pnmpc.options import StepBinding

    def unavailable():
        raise stepper.StepperUnavailable("the CPython headers are missing (/nowhere/Python.h)")

    monkeypatch.setattr(stepper, "load_stepper_module", unavailable)
    with pytest.warns(RuntimeWarning, match=r"ctypes step binding: the CPython headers are missing"):
        c = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    assert c.step_binding is StepBinding.CTYPES
    x, ref, feats = fixed_problem(quad, c)
    assert c.step(x, ref, feats).ok
    with pytest.raises(stepper.StepperUnavailable, match=r"Python.h"):
        pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, step_binding=StepBinding.EXTENSION)


def test_missing_python_headers_are_named(tmp_path, monkeypatch):
    import pnmpc._stepper as stepper

    monkeypatch.setattr(stepper.sysconfig, "get_paths", lambda: {"include": str(tmp_path)})
    with pytest.raises(stepper.StepperUnavailable, match=r"Python.h; Debian: apt-get install python3-dev"):
        stepper._include_dirs()


def test_benchmark_baseline_solves_the_same_problems():
    # `pnmpc bench` compares step() with a naive acados_template loop; the
    # comparison means something only if both give the same commands.
    from pnmpc.bench import run_benchmark

    result = run_benchmark(steps=150)
    assert result.max_command_difference < 1e-8  # N/s
    assert result.step_binding == "EXTENSION"
    assert result.qp_iterations_median >= 1
    # The targets line judges the run's own figures (no timing is asserted here).
    result.step = dict(result.step, median_ms=0.49, p99_ms=1.01)
    result.ratio_median = 0.6
    assert list(result.targets().values()) == [True, False, True]
    assert "step p99 <= 1.0 ms MISSED" in result.report()


# --------------------------------------------------------------------- eq. 14g as a hard constraint
def test_hard_fov_constraint_holds_on_every_node_and_an_infeasible_qp_falls_back(quad):
    """``fov_constraint=HARD``: no slacks; a marker the vehicle can pull into view gives a plan
    with ``c_beta >= cos(alpha)`` on every node; a marker 3 m off to the side at 1.5 m cannot be
    brought into view within the first interval, so the QP is infeasible: a reported QP failure,
    the fallback's command (finite, inside the torque range), never a crash."""
    from pnmpc.options import FovConstraint

    ctrl = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, fov_constraint=FovConstraint.HARD)
    cos_alpha = quad.sensor.cos_fov
    t_lo, t_hi = quad.torque_bounds
    x = hover_state(quad, 1)
    x[2] = 1.5
    ref = ctrl.hover_reference((0.0, 0.0, 1.5))
    inside = static_feature([1.0, 0.0, 0.0])(np.zeros(ctrl.N + 1))  # c_beta 0.83 at the start, near the border
    for _ in range(3):
        r = ctrl.step(x, ref, inside)
        assert r.status is SolverStatus.SUCCESS
        assert r.max_slack == 0.0  # there are none
        assert r.predicted_x[1:, ctrl.layout.c_beta].min() >= cos_alpha - 1e-4
    far = static_feature([3.0, 0.0, 0.0])(np.zeros(ctrl.N + 1))
    r = ctrl.step(x, ref, far)
    assert r.status is SolverStatus.FALLBACK_SHIFTED_PLAN and r.failure is Failure.QP_FAILURE
    assert np.all(np.isfinite(r.motor_torque)) and np.all((r.motor_torque >= t_lo) & (r.motor_torque <= t_hi))
    # the soft constraint keeps the same QP feasible: it pays a slack instead
    soft = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    r = soft.step(x, ref, far)
    assert r.status is SolverStatus.SUCCESS and r.max_slack > 0.01


# --------------------------------------------------------------------- commands from stopped rotors
def test_commands_from_stopped_rotors_are_finite_and_inside_the_motor_range():
    """speed_min = 0: a stopped rotor (gamma = 0) used to give an infinite torque (J_r u / (2 c_f w)).
    Every command, solved or fallback, stays finite and within [tau_min, tau_max]."""
    from importlib import resources

    import yaml

    data = yaml.safe_load((resources.files("pnmpc") / "presets" / "quad_x.yaml").read_text())
    data["name"] = "quad_idle0"
    data["propeller"]["speed_min"] = 0.0
    quad0 = Platform.from_dict(data)
    t_lo, t_hi = quad0.torque_bounds
    assert quad0.thrust_bounds[0].max() == 0.0
    for variable in (InputVariable.MOTOR_TORQUE, InputVariable.THRUST_RATE):
        ctrl = pnmpc.NMPC(quad0, n_features=1, control_period_s=CONTROL_PERIOD, input_variable=variable)
        ref = ctrl.hover_reference((0.0, 0.0, 1.0))
        feats = static_feature([0.0, 0.0, 0.0])(np.zeros(ctrl.N + 1))
        x = hover_state(quad0, 1)
        x[2] = 1.0
        x[ctrl.layout.gamma] = 0.0  # every rotor stopped, in the air
        results = [ctrl.step(x, ref, feats)]
        bad = x.copy()
        bad[3] = np.nan  # and the fallback's hover command from stopped rotors
        results += [ctrl.step(bad, ref, feats) for _ in range(ctrl.options.max_consecutive_failures + 2)]
        assert results[-1].status is SolverStatus.FALLBACK_HOVER
        for r in results:
            assert np.all(np.isfinite(r.motor_torque)) and np.all(np.isfinite(r.u)), variable
            assert np.all(r.motor_torque >= t_lo - 1e-12) and np.all(r.motor_torque <= t_hi + 1e-12), variable
            assert np.all(r.rotor_speed == 0.0)
        # spinning up: the hover command asks the full torque of a stopped rotor
        assert_allclose(results[-1].motor_torque, t_hi)


def test_a_qp_at_its_iteration_limit_is_not_a_silent_success(quad):
    """acados counts an RTI step whose QP stopped at qp_solver_iter_max as a success; pnmpc falls
    back (Failure.QP_ITERATION_LIMIT), with a command inside the motor's range."""
    ctrl = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, qp_solver_iter_max=2)
    x, ref, feats = fixed_problem(quad, ctrl)  # 0.37 m off, moving: HPIPM takes more than 2 iterations
    r = ctrl.step(x, ref, feats)
    assert r.failure is Failure.QP_ITERATION_LIMIT and r.status is SolverStatus.FALLBACK_HOVER  # no plan yet
    assert r.qp_iterations == 2 and ctrl.failure_counts[Failure.QP_ITERATION_LIMIT] == 1
    t_lo, t_hi = quad.torque_bounds
    assert np.all((r.motor_torque >= t_lo) & (r.motor_torque <= t_hi))
    # (HPIPM never finishes in 2 iterations, so this controller keeps falling back, within the range;
    # that the next step recovers with the real limit is checked in the closed loops: no two
    # fallbacks in a row in tests/test_closed_loop.py and tests/test_multi_feature.py)
    for _ in range(3):
        r = ctrl.step(x, ref, feats)
        assert r.failure is Failure.QP_ITERATION_LIMIT and np.all((r.motor_torque >= t_lo) & (r.motor_torque <= t_hi))
    full = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    r = full.step(x, ref, feats)
    assert 2 < r.qp_iterations < full.options.qp_solver_iter_max and r.status is SolverStatus.SUCCESS


# --------------------------------------------------------------------- hostile arguments (issue #11)
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(control_period_s=math.inf), r"'control_period_s' must be a number in \(0.0001, 1\] s, got inf"),
        (dict(control_period_s=1e30), r"'control_period_s' must be a number in"),
        (dict(control_period_s="0.005"), r"'control_period_s' must be a number in .* got '0.005'"),
        (dict(qp_tol=float("nan")), r"'qp_tol' must be a number"),
        (dict(slack_l1=-1.0), r"'slack_l1' must be a number"),
        (dict(qp_solver_iter_max=10**9), r"'qp_solver_iter_max' must be an integer in \[1, 1000\]"),
        (dict(compile_flags="-O2; rm -rf /"), r"'compile_flags' must be compiler options"),
        (dict(horizon_steps=2, horizon_s=3.0), r"shooting interval .* = 1.5 s must be in \[0.001, 1\] s"),
        (dict(horizon_steps=2, horizon_s=1e-3), r"shooting interval"),
    ],
)
def test_out_of_range_options_are_refused_before_any_code_is_generated(quad, kwargs, match, monkeypatch):
    from pnmpc import _solver_cache

    def no_build(*args, **kw):  # pragma: no cover - reaching it is the failure
        raise AssertionError("a solver was built for refused options")

    monkeypatch.setattr(_solver_cache, "get_or_build", no_build)
    with pytest.raises(ControllerArgumentError, match=match):
        pnmpc.NMPC(quad, n_features=1, **kwargs)


def test_non_numeric_step_arguments_raise_typed_errors_and_keep_the_warm_start(quad, ctrl):
    """Refused calls leave the solver as it was: the next step equals, bit for bit, that of a twin
    controller that never saw them."""
    twin = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    ctrl.reset()
    x, ref, feats = fixed_problem(quad, ctrl)
    _assert_identical_steps(ctrl.step(x, ref, feats), twin.step(x, ref, feats), 0)
    for bad_x, bad_ref, bad_feats, name in (
        (np.array(["a"] * x.size), ref, feats, "x"),
        (x, [["p"] * 18] * (ctrl.N + 1), feats, "reference"),
        (x, ref, {"not": "an array"}, "features"),
    ):
        with pytest.raises(ControllerArgumentError, match=rf"^{name} must be an array of numbers"):
            ctrl.step(bad_x, bad_ref, bad_feats)
    _assert_identical_steps(ctrl.step(x, ref, feats), twin.step(x, ref, feats), 1)


@pytest.mark.parametrize("thrust", [-1.0, 0.0, 1e3])
def test_commands_from_impossible_forces_are_finite_and_inside_the_motor_range(quad, ctrl, thrust):
    """A force estimate of -1 N, 0 N (stopped rotors, below speed_min) or 1000 N: whatever the solver
    makes of it, the command leaving the controller is finite and within [tau_min, tau_max]."""
    ctrl.reset()
    x, ref, feats = fixed_problem(quad, ctrl)
    x[ctrl.layout.gamma] = thrust
    t_lo, t_hi = quad.torque_bounds
    for _ in range(3):
        r = ctrl.step(x, ref, feats)
        assert np.all(np.isfinite(r.motor_torque)) and np.all(np.isfinite(r.u)) and np.all(np.isfinite(r.rotor_speed))
        assert np.all(r.motor_torque >= t_lo - 1e-12) and np.all(r.motor_torque <= t_hi + 1e-12)


def test_the_longest_horizon_solves_from_hover(quad):
    """N = 500 over 60 s, both at their limits, failed every QP from an exact hover with a fixed
    5-block partial condensing (100 stages a block); with about N/4 blocks it solves."""
    ctrl = pnmpc.NMPC(quad, n_features=1, horizon_steps=500, horizon_s=60.0)
    x = hover_state(quad, 1)
    x[2] = 1.0
    feats = static_feature([0.0, 0.0, 0.0])(np.zeros(ctrl.N + 1))
    for _ in range(3):
        r = ctrl.step(x, ctrl.hover_reference((0.0, 0.0, 1.0)), feats)
        assert r.status is SolverStatus.SUCCESS and r.qp_iterations < 10
        assert_allclose(
            r.motor_torque, quad.drag_coefficients * quad.speed_from_thrust(quad.hover_thrusts()) ** 2, rtol=1e-3
        )


def test_run_time_slack_weights_reach_the_solver(quad):
    """The FoV slack weights are run-time options (set with cost_set): one solver, different plans.

    A feature outside the cone: with the default stiff slack the plan brings it back to the cone's
    edge within a few nodes; with a slack 1e4 times cheaper the QP pays the slack instead, and its
    plan keeps the feature outside for longer.
    """
    stiff = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD)
    cheap = pnmpc.NMPC(quad, n_features=1, control_period_s=CONTROL_PERIOD, slack_l1=0.02, slack_l2=1e-3)
    assert cheap.cache_entry.directory == stiff.cache_entry.directory  # no new solver for new slack weights
    x = hover_state(quad, 1)
    x[0:3] = [0.0, 0.0, 1.5]
    radius = 1.55 * math.tan(quad.sensor.fov_half_angle)
    feats = static_feature([1.3 * radius, 0.0, 0.0])(np.zeros(stiff.N + 1))
    x[-1:] = c_beta_from_pose(quad, x, feats[0])
    ref = stiff.hover_reference((0.0, 0.0, 1.5))
    for _ in range(5):
        rs, rc = stiff.step(x, ref, feats), cheap.step(x, ref, feats)
    assert rs.ok and rc.ok
    cb = stiff.layout.c_beta
    plan_s, plan_c = rs.predicted_x[:8, cb][:, 0], rc.predicted_x[:8, cb][:, 0]
    cos_alpha = quad.sensor.cos_fov
    # Measured: the stiff plan is back at the cone's edge by node 4 (0.766), the cheap one is at 0.66
    # there and still outside at node 7 (0.74): it pays the slack instead of turning the camera.
    assert plan_s[4] >= cos_alpha - 0.005
    assert plan_c[4] <= cos_alpha - 0.05
    assert np.all(plan_c[1:] < plan_s[1:])


def test_hover_reference_holds_the_point_and_refuses_a_bad_one(ctrl):
    ref = ctrl.hover_reference((0.5, -1.0, 2.0), yaw=0.3)
    assert ref.shape == (ctrl.N + 1, 18)
    np.testing.assert_array_equal(ref[:, 0:3], np.tile([0.5, -1.0, 2.0], (ctrl.N + 1, 1)))
    np.testing.assert_array_equal(ref[:, 8], 0.3)
    assert not ref[:, [3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14, 15, 16, 17]].any()
    for position, yaw in (((0.0, 0.0), 0.0), ((0.0, 0.0, np.nan), 0.0), ((0, 0, 1), "north"), ((0, 0, 1), [0, 1])):
        with pytest.raises(ControllerArgumentError, match=r"position must be|yaw must be"):
            ctrl.hover_reference(position, yaw)
