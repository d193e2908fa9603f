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
 * It returns PNMPC_RC_OK, or a PNMPC_RC_* code before touching the solver.
 *
 * The buffer layout (doubles) is mirrored by pnmpc.controller._StepBuffer:
 *
 *   [0]            command, a bit mask of PNMPC_CMD_*
 *   [1]            warm-start shift, in shooting nodes (may be fractional)
 *   [2, 2+NX)      in/out: x0 (its c_beta is recomputed from the pose)
 *   next (N+1)*NP  in/out: parameters of every node (the weights are written here)
 *   next (N+1)*NX  in/out: state trajectory
 *   next N*NU      in/out: input trajectory
 *   next 9         out: status, qp_iter, time_tot (s, all phases run), time_lin,
 *                       time_qp, max lower slack, sqp_iter, feedback-phase time,
 *                       how far the plan's first torque left the motor range (N m)
 *   next 4*NU      out: gamma_dot, gamma at the end of the period, rotor speed,
 *                       motor torque (always inside the motor's range)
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
#include "pnmpc_lean_rti.c"
/* CasADi-generated from pnmpc.model: @MODEL@_motor_command, @MODEL@_guess_input, and
 * @MODEL@_x0_c_beta with features */
#include "pnmpc_helpers.c"

#define NX @MODEL_UPPER@_NX
#define NU @MODEL_UPPER@_NU
#define NP @MODEL_UPPER@_NP
#define NN @MODEL_UPPER@_N
#define N_STATS 9

/* Return codes; the step has not touched the solver when it returns one. */
enum {
    PNMPC_RC_OK = 0,
    PNMPC_RC_BUFFER = -1,         /* the buffer is shorter than the layout */
    PNMPC_RC_X0_NOT_FINITE = 1,
    PNMPC_RC_X0_OUT_OF_RANGE = 2, /* |x0| beyond PNMPC_X_LIMITS */
    PNMPC_RC_PARAMS_NOT_FINITE = 3 /* reference or features */
};

enum {
    PNMPC_CMD_PREPARE = 1,  /* set parameters, shift the iterate, RTI phase 1 */
    PNMPC_CMD_FEEDBACK = 2, /* set x0, RTI phase 2, read the solution */
    PNMPC_CMD_SOLVE = 4,    /* set parameters and x0, full solve (SQP), read */
    PNMPC_CMD_LOAD = 8,     /* start from x0 at every node and the input that holds its forces */
    PNMPC_CMD_SHIFT = 16,   /* shift the iterate before a SOLVE */
    PNMPC_CMD_WEIGHTS = 32, /* evaluate the adaptive c_beta weights (eq. 12) */
    PNMPC_CMD_LEAN_RTI = 64 /* RTI phases through pnmpc_lean_rti.c (not with LOAD or SOLVE) */
};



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

/* sqrt(q(c_beta)) of eq. 12 / Fig. 2 at the iterate's c_beta of every node:
 * the previous solution's prediction, after the shift. */
static void adaptive_weights(@MODEL@_solver_capsule *c, double *params)
{
#if PNMPC_NCB > 0
    double xk[NX];
    const double lo = PNMPC_WEIGHT_LOW, hi = PNMPC_WEIGHT_HIGH;
    const double c_hi = PNMPC_WEIGHT_C_HIGH, c_lo = PNMPC_WEIGHT_C_LOW;
    for (int k = 0; k <= NN; k++) {
        get_x(c, k, xk);
        for (int j = 0; j < PNMPC_NCB; j++) {
            double cb = xk[PNMPC_CB_START + j], q;
            if (cb <= c_hi) q = hi;
            else if (cb >= c_lo) q = lo;
            else q = hi + (lo - hi) * (cb - c_hi) / (c_lo - c_hi);
            params[k * NP + PNMPC_SQRT_WEIGHT_OFFSET + j] = sqrt(q);
        }
    }
#else
    (void)c;
    (void)params;
#endif
}

static void set_x0(@MODEL@_solver_capsule *c, double *x0)
{
    ocp_nlp_constraints_model_set(c->nlp_config, c->nlp_dims, c->nlp_in, 0, "lbx", x0);
    ocp_nlp_constraints_model_set(c->nlp_config, c->nlp_dims, c->nlp_in, 0, "ubx", x0);
}

/* The first input as motor commands (pnmpc.model.motor_command_function):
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
    stats[0] = status;
    stats[1] = qp_iter;
    stats[2] = t_tot;
    stats[3] = t_lin;
    stats[4] = t_qp;
    stats[5] = max_slack;
    stats[6] = sqp_iter;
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
    const int need = 2 + NX + (NN + 1) * NP + (NN + 1) * NX + NN * NU + N_STATS + 4 * NU;
    if (data_len < need) return PNMPC_RC_BUFFER;
    int cmd = (int)data[0];
    double shift = data[1];
    double *x0 = data + 2;
    double *params = x0 + NX;
    double *xs = params + (NN + 1) * NP;
    double *us = xs + (NN + 1) * NX;
    double *stats = us + NN * NU;
    double *commands = stats + N_STATS;
    int status = 0;
    double t_prepare = 0.0;
    int rc = check_inputs(cmd, x0, params);
    if (rc != PNMPC_RC_OK) return rc;

    if (cmd & (PNMPC_CMD_FEEDBACK | PNMPC_CMD_SOLVE)) recompute_c_beta(x0, params);
    if (cmd & PNMPC_CMD_LOAD) load_guess(capsule, x0);
    if (cmd & (PNMPC_CMD_PREPARE | PNMPC_CMD_SOLVE)) {
        if ((cmd & PNMPC_CMD_PREPARE) || (cmd & PNMPC_CMD_SHIFT)) shift_iterate(capsule, shift);
        if (cmd & PNMPC_CMD_WEIGHTS) adaptive_weights(capsule, params);
        for (int k = 0; k <= NN; k++) @MODEL@_acados_update_params(capsule, k, params + k * NP, NP);
    }
    if ((cmd & PNMPC_CMD_PREPARE) && (cmd & PNMPC_CMD_FEEDBACK)) {
        /* Both RTI phases in one acados call: the solver casts its workspace
         * once instead of twice (about 4 % of a step). */
        set_x0(capsule, x0);
        status = solve_phase(capsule, 0, cmd);
        read_solution(capsule, xs, us, stats, status);
        stats[7] = stats[2] - stats[3]; /* what the feedback phase alone would take */
        motor_commands(x0, us, commands, stats + 8);
        return PNMPC_RC_OK;
    }
    if (cmd & PNMPC_CMD_PREPARE) {
        status = solve_phase(capsule, 1, cmd);
        ocp_nlp_get(capsule->nlp_config, capsule->nlp_solver, "time_tot", &t_prepare);
        stats[0] = status;
        stats[2] = t_prepare;
        stats[7] = 0.0;
    }
    if (cmd & (PNMPC_CMD_FEEDBACK | PNMPC_CMD_SOLVE)) {
        set_x0(capsule, x0);
        status = solve_phase(capsule, (cmd & PNMPC_CMD_SOLVE) ? 0 : 2, cmd);
        read_solution(capsule, xs, us, stats, status);
        stats[7] = stats[2]; /* the phase that saw x0 */
        stats[2] += t_prepare;
        if (cmd & PNMPC_CMD_FEEDBACK) stats[3] = t_prepare; /* RTI: preparation = linearisation */
        motor_commands(x0, us, commands, stats + 8);
    }
    return PNMPC_RC_OK;
}
