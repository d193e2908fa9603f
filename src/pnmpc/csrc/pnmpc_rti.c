/*
 * pnmpc's batched step for an acados OCP solver, compiled into the generated
 * solver library through acados's custom_update hook.
 *
 * One call does everything that happens between two control steps: it checks
 * the inputs, moves the per-node data of the whole horizon into the solver,
 * shifts the warm start, evaluates the adaptive perception weights, runs the
 * RTI phases and turns the first input into motor commands.  A control step
 * therefore costs one call (see pnmpc_stepper.c) instead of 3 x (N+1) Python
 * set() calls.
 * It returns PNMPC_RC_OK, or another PNMPC_RC_* code before touching the solver.
 *
 * The buffer layout, the command bits, the statistic slots and the return
 * codes are defined once, in pnmpc._step_abi, which writes them into the
 * generated header pnmpc_step_abi.h.
 *
 * @MODEL@ is replaced by the acados model name when the file is rendered;
 * pnmpc_config.h holds the sizes, offsets and platform constants.
 */
#define _POSIX_C_SOURCE 200112L /* clock_gettime, for the lean driver's timers */
#include <math.h>
#include <string.h>

#include "acados_c/ocp_nlp_interface.h"
#include "blasfeo_d_aux.h"
#include "acados_solver_@MODEL@.h"
#include "pnmpc_rti.h"
#include "pnmpc_config.h"
#include "pnmpc_step_abi.h"
#include "pnmpc_lean_rti.c"
/* CasADi-generated from pnmpc.model: @MODEL@_motor_command, @MODEL@_guess_input, and
 * @MODEL@_x0_c_beta and @MODEL@_sqrt_weight with features */
#include "pnmpc_helpers.c"

#define NX @MODEL_UPPER@_NX
#define NU @MODEL_UPPER@_NU
#define NP @MODEL_UPPER@_NP
#define NN @MODEL_UPPER@_N
/* No mutable statics: controllers of the same problem share this library,
 * and each may step in its own thread (the C step runs without the GIL). */
#define STAT_BUF 4096

int custom_update_init_function(@MODEL@_solver_capsule *capsule) { (void)capsule; return 0; }
int custom_update_terminate_function(@MODEL@_solver_capsule *capsule) { (void)capsule; return 0; }

/* Linear interpolation of a trajectory of n rows of width w at row s. */
static void interpolate(const double *traj, int rows, int w, double s, double *out)
{
    int i = (int)floor(s);
    double f = s - i;
    if (i >= rows - 1) { i = rows - 1; f = 0.0; }
    for (int j = 0; j < w; j++) {
        double a = traj[i * w + j];
        double b = (f > 0.0) ? traj[(i + 1) * w + j] : a;
        out[j] = (1.0 - f) * a + f * b;
    }
}

/* The iterate of stage k lives in one vector [u_k, x_k, lower slacks, upper
 * slacks] (ocp_nlp_out.ux in ocp_nlp_common.h; the terminal stage has no u).
 * Reading and writing it directly, as ocp_nlp_out_get/set do once they have
 * matched the field name, saves about 100 calls a step. */
#define STAGE_NU(c, k) (((ocp_nlp_dims *)(c)->nlp_dims)->nu[k])

static void get_x(@MODEL@_solver_capsule *c, int k, double *x)
{
    blasfeo_unpack_dvec(NX, ((ocp_nlp_out *)c->nlp_out)->ux + k, STAGE_NU(c, k), x, 1);
}

static void get_u(@MODEL@_solver_capsule *c, int k, double *u)
{
    blasfeo_unpack_dvec(NU, ((ocp_nlp_out *)c->nlp_out)->ux + k, 0, u, 1);
}

/* Move the iterate forward by `shift` nodes; the tail repeats the last node. */
static void shift_iterate(@MODEL@_solver_capsule *c, double shift)
{
    struct blasfeo_dvec *ux = ((ocp_nlp_out *)c->nlp_out)->ux;
    double traj_x[(NN + 1) * NX], traj_u[NN * NU];
    if (shift <= 0.0) return;
    for (int k = 0; k <= NN; k++) get_x(c, k, traj_x + k * NX);
    for (int k = 0; k < NN; k++) get_u(c, k, traj_u + k * NU);
    double xk[NX], uk[NU];
    for (int k = 0; k <= NN; k++) {
        interpolate(traj_x, NN + 1, NX, k + shift, xk);
        blasfeo_pack_dvec(NX, xk, 1, ux + k, STAGE_NU(c, k));
        if (k < NN) {
            interpolate(traj_u, NN, NU, k + shift, uk);
            blasfeo_pack_dvec(NU, uk, 1, ux + k, 0);
        }
    }
}

/* x0's perception states from its pose and the features of node 0: the
 * augmented c_beta starts from the measurement, never from the prediction. */
static void recompute_c_beta(double *x0, const double *params0)
{
#if PNMPC_NCB > 0
    double cb[PNMPC_NCB];
    casadi_real cb_w[PNMPC_FN_SZ_W + 1];
    casadi_int cb_iw[PNMPC_FN_SZ_IW + 1];
    const casadi_real *arg[2] = {x0, params0 + PNMPC_FEATURE_OFFSET};
    casadi_real *res[1] = {cb};
    @MODEL@_x0_c_beta(arg, res, cb_iw, cb_w, 0);
    for (int j = 0; j < PNMPC_NCB; j++) x0[PNMPC_CB_START + j] = cb[j];
#else
    (void)x0;
    (void)params0;
#endif
}

/* sqrt(q(c_beta)) of eq. 12 / Fig. 2 (@MODEL@_sqrt_weight, from pnmpc.weights.c_beta_weight_of_levels)
 * at the iterate's c_beta of every node: the previous solution's prediction, after the shift.
 * `levels` = [low, high, c_high, c_low], from the buffer: the law is a run-time option. */
static void adaptive_weights(@MODEL@_solver_capsule *c, double *params, const double *levels)
{
#if PNMPC_NCB > 0
    double xk[NX];
    casadi_real w[PNMPC_FN_SZ_W + 1];
    casadi_int iw[PNMPC_FN_SZ_IW + 1];
    for (int k = 0; k <= NN; k++) {
        get_x(c, k, xk);
        const casadi_real *arg[2] = {xk + PNMPC_CB_START, levels};
        casadi_real *res[1] = {params + k * NP + PNMPC_SQRT_WEIGHT_OFFSET};
        @MODEL@_sqrt_weight(arg, res, iw, w, 0);
    }
#else
    (void)c;
    (void)params;
    (void)levels;
#endif
}

static void set_x0(@MODEL@_solver_capsule *c, double *x0)
{
    ocp_nlp_constraints_model_set(c->nlp_config, c->nlp_dims, c->nlp_in, 0, "lbx", x0);
    ocp_nlp_constraints_model_set(c->nlp_config, c->nlp_dims, c->nlp_in, 0, "ubx", x0);
}

/* The first input as motor commands (pnmpc.motor_model.motor_command_function):
 * out = [gamma_dot, gamma_next, w, tau] (4 NU), and the plan's torque excess. */
static void motor_commands(const double *x0, const double *u_plan, double *out, double *excess)
{
    casadi_real w[PNMPC_FN_SZ_W + 1];
    casadi_int iw[PNMPC_FN_SZ_IW + 1];
    const casadi_real *arg[2] = {x0 + PNMPC_GAMMA_START, u_plan};
    casadi_real *res[5] = {out, out + NU, out + 2 * NU, out + 3 * NU, excess};
    @MODEL@_motor_command(arg, res, iw, w, 0);
}

static int all_finite(const double *v, int n)
{
    double s = 0.0;
    for (int i = 0; i < n; i++) s += v[i] * 0.0;  /* NaN or inf poisons the sum */
    return s == 0.0;
}

static void read_solution(@MODEL@_solver_capsule *c, double *xs, double *us, double *stats, int status)
{
    ocp_nlp_config *cfg = c->nlp_config;
    ocp_nlp_dims *dims = c->nlp_dims;
    struct blasfeo_dvec *ux = ((ocp_nlp_out *)c->nlp_out)->ux;
    static const double input_scale[NU] = PNMPC_INPUT_SCALE;
    for (int k = 0; k <= NN; k++) get_x(c, k, xs + k * NX);
    for (int k = 0; k < NN; k++) {
        get_u(c, k, us + k * NU);
        for (int i = 0; i < NU; i++) us[k * NU + i] /= input_scale[i]; /* the solver's u is scaled */
    }
    if (!all_finite(xs, (NN + 1) * NX) || !all_finite(us, NN * NU)) status = ACADOS_NAN_DETECTED;

    int sqp_iter = 0, stat_m = 0, stat_n = 0;
    ocp_nlp_get(cfg, c->nlp_solver, "sqp_iter", &sqp_iter);
    ocp_nlp_get(cfg, c->nlp_solver, "stat_m", &stat_m);
    ocp_nlp_get(cfg, c->nlp_solver, "stat_n", &stat_n);
    int rows = stat_m < sqp_iter + 1 ? stat_m : sqp_iter + 1;
    double qp_iter = 0.0, stat_buf[STAT_BUF];
    if (rows > 0 && (stat_n + 1) * rows <= STAT_BUF) {
        ocp_nlp_get(cfg, c->nlp_solver, "statistics", stat_buf);
        /* column-major (rows x (stat_n+1)); RTI keeps qp_iter in column 2, SQP in column 6 */
        int col = (stat_n >= 6) ? 6 : 2;
        for (int i = 0; i < rows; i++) qp_iter += stat_buf[col * rows + i];
    }
    double t_tot = 0, t_lin = 0, t_qp = 0;
    ocp_nlp_get(cfg, c->nlp_solver, "time_tot", &t_tot);
    ocp_nlp_get(cfg, c->nlp_solver, "time_lin", &t_lin);
    ocp_nlp_get(cfg, c->nlp_solver, "time_qp", &t_qp);

    /* the FoV slacks come first among the soft boxes (pnmpc.ocp.StateBoxes) */
    double max_slack = 0.0, sl[64];
    for (int k = 1; k <= NN && PNMPC_N_FOV_SLACKS > 0; k++) { /* x0 is fixed: its slack says nothing */
        int ns = dims->ns[k] < PNMPC_N_FOV_SLACKS ? dims->ns[k] : PNMPC_N_FOV_SLACKS;
        if (ns <= 0 || ns > 64) continue;
        blasfeo_unpack_dvec(ns, ux + k, dims->nu[k] + dims->nx[k], sl, 1); /* the lower slacks */
        for (int j = 0; j < ns; j++) if (sl[j] > max_slack) max_slack = sl[j];
    }
    stats[PNMPC_STAT_STATUS] = status;
    stats[PNMPC_STAT_QP_ITER] = qp_iter;
    stats[PNMPC_STAT_TIME_TOT] = t_tot;
    stats[PNMPC_STAT_TIME_LIN] = t_lin;
    stats[PNMPC_STAT_TIME_QP] = t_qp;
    stats[PNMPC_STAT_MAX_SLACK] = max_slack;
    stats[PNMPC_STAT_SQP_ITER] = sqp_iter;
}

/* x0 at every node, and the input that holds x0's forces (@MODEL@_guess_input, in the solver's scale). */
static void load_guess(@MODEL@_solver_capsule *c, const double *x0)
{
    double u[NU];
    casadi_real w[PNMPC_FN_SZ_W + 1];
    casadi_int iw[PNMPC_FN_SZ_IW + 1];
    const casadi_real *arg[1] = {x0 + PNMPC_GAMMA_START};
    casadi_real *res[1] = {u};
    @MODEL@_guess_input(arg, res, iw, w, 0);
    for (int k = 0; k <= NN; k++) ocp_nlp_out_set(c->nlp_config, c->nlp_dims, c->nlp_out, k, "x", (void *)x0);
    for (int k = 0; k < NN; k++) ocp_nlp_out_set(c->nlp_config, c->nlp_dims, c->nlp_out, k, "u", u);
}

static int solve_phase(@MODEL@_solver_capsule *c, int phase, int cmd)
{
    /* acados casts the workspace on the steps that load a guess, so the lean
     * driver always finds it cast (see pnmpc_lean_rti.c). */
    if ((cmd & PNMPC_CMD_LEAN_RTI) && !(cmd & (PNMPC_CMD_LOAD | PNMPC_CMD_SOLVE)))
        return lean_rti_phase(c->nlp_solver, c->nlp_in, c->nlp_out, phase);
    ocp_nlp_solver_opts_set(c->nlp_config, c->nlp_opts, "rti_phase", &phase);
    return @MODEL@_acados_solve(c);
}

static int check_inputs(int cmd, const double *x0, const double *params)
{
    static const double limits[NX] = PNMPC_X_LIMITS;
    if (cmd & (PNMPC_CMD_FEEDBACK | PNMPC_CMD_SOLVE)) {
        if (!all_finite(x0, NX)) return PNMPC_RC_X0_NOT_FINITE;
        for (int i = 0; i < NX; i++)
            if (!(fabs(x0[i]) < limits[i])) return PNMPC_RC_X0_OUT_OF_RANGE;
    }
    if (cmd & (PNMPC_CMD_PREPARE | PNMPC_CMD_SOLVE)) {
        for (int k = 0; k <= NN; k++)
            if (!all_finite(params + k * NP, PNMPC_N_USER_PARAMS)) return PNMPC_RC_PARAMS_NOT_FINITE;
    }
    return PNMPC_RC_OK;
}

int custom_update_function(@MODEL@_solver_capsule *capsule, double *data, int data_len)
{
    if (data_len < PNMPC_BUFFER_LEN(NX, NU, NP, NN)) return PNMPC_RC_BUFFER;
    int cmd = (int)data[PNMPC_OFF_HEADER(NX, NU, NP, NN) + PNMPC_HDR_COMMAND];
    double shift = data[PNMPC_OFF_HEADER(NX, NU, NP, NN) + PNMPC_HDR_SHIFT];
    double *x0 = data + PNMPC_OFF_X0(NX, NU, NP, NN);
    double *params = data + PNMPC_OFF_PARAMS(NX, NU, NP, NN);
    double *xs = data + PNMPC_OFF_XS(NX, NU, NP, NN);
    double *us = data + PNMPC_OFF_US(NX, NU, NP, NN);
    double *stats = data + PNMPC_OFF_STATS(NX, NU, NP, NN);
    double *commands = data + PNMPC_OFF_GAMMA_DOT(NX, NU, NP, NN); /* the four command segments, in order */
    const double *law = data + PNMPC_OFF_WEIGHT_LAW(NX, NU, NP, NN);
    int status = 0;
    double t_prepare = 0.0;
    int rc = check_inputs(cmd, x0, params);
    if (rc != PNMPC_RC_OK) return rc;

    if (cmd & (PNMPC_CMD_FEEDBACK | PNMPC_CMD_SOLVE)) recompute_c_beta(x0, params);
    if (cmd & PNMPC_CMD_LOAD) load_guess(capsule, x0);
    if (cmd & (PNMPC_CMD_PREPARE | PNMPC_CMD_SOLVE)) {
        if ((cmd & PNMPC_CMD_PREPARE) || (cmd & PNMPC_CMD_SHIFT)) shift_iterate(capsule, shift);
        if (cmd & PNMPC_CMD_WEIGHTS) adaptive_weights(capsule, params, law);
        for (int k = 0; k <= NN; k++) @MODEL@_acados_update_params(capsule, k, params + k * NP, NP);
    }
    if ((cmd & PNMPC_CMD_PREPARE) && (cmd & PNMPC_CMD_FEEDBACK)) {
        /* Both RTI phases in one acados call: the solver casts its workspace
         * once instead of twice (about 4 % of a step). */
        set_x0(capsule, x0);
        status = solve_phase(capsule, 0, cmd);
        read_solution(capsule, xs, us, stats, status);
        /* what the feedback phase alone would take */
        stats[PNMPC_STAT_TIME_FEEDBACK] = stats[PNMPC_STAT_TIME_TOT] - stats[PNMPC_STAT_TIME_LIN];
        motor_commands(x0, us, commands, stats + PNMPC_STAT_TORQUE_EXCESS);
        return PNMPC_RC_OK;
    }
    if (cmd & PNMPC_CMD_PREPARE) {
        status = solve_phase(capsule, 1, cmd);
        ocp_nlp_get(capsule->nlp_config, capsule->nlp_solver, "time_tot", &t_prepare);
        stats[PNMPC_STAT_STATUS] = status;
        stats[PNMPC_STAT_TIME_TOT] = t_prepare;
        stats[PNMPC_STAT_TIME_FEEDBACK] = 0.0;
    }
    if (cmd & (PNMPC_CMD_FEEDBACK | PNMPC_CMD_SOLVE)) {
        set_x0(capsule, x0);
        status = solve_phase(capsule, (cmd & PNMPC_CMD_SOLVE) ? 0 : 2, cmd);
        read_solution(capsule, xs, us, stats, status);
        stats[PNMPC_STAT_TIME_FEEDBACK] = stats[PNMPC_STAT_TIME_TOT]; /* the phase that saw x0 */
        stats[PNMPC_STAT_TIME_TOT] += t_prepare;
        if (cmd & PNMPC_CMD_FEEDBACK) stats[PNMPC_STAT_TIME_LIN] = t_prepare; /* RTI: preparation = linearisation */
        motor_commands(x0, us, commands, stats + PNMPC_STAT_TORQUE_EXCESS);
    }
    return PNMPC_RC_OK;
}
