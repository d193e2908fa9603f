/*
 * pnmpc's batched step for an acados OCP solver, compiled into the generated
 * solver library through acados's custom_update hook.
 *
 * One call moves all per-step data between Python and the solver, so a
 * control step costs one ctypes call instead of 3 x (N+1) Python set() calls.
 * The buffer layout (doubles) is mirrored by pnmpc.controller._StepBuffer:
 *
 *   [0]            command, a bit mask of PNMPC_CMD_*
 *   [1]            warm-start shift, in shooting nodes (may be fractional)
 *   [2, 2+NX)      in/out: x0 (its c_beta is recomputed from the pose)
 *   next (N+1)*NP  parameters of every node
 *   next (N+1)*NX  in/out: state trajectory
 *   next N*NU      in/out: input trajectory
 *   next 8         out: status, qp_iter, time_tot (s, all phases run), time_lin,
 *                       time_qp, max lower slack, sqp_iter, feedback-phase time
 *
 * @MODEL@ is replaced by the acados model name when the file is rendered.
 */
#include <math.h>
#include <string.h>

#include "acados_c/ocp_nlp_interface.h"
#include "acados_solver_@MODEL@.h"
#include "pnmpc_rti.h"
#include "pnmpc_config.h"   /* sizes and offsets, written at build time */
#if PNMPC_NCB > 0
#include "pnmpc_helpers.c"  /* CasADi-generated @MODEL@_x0_c_beta from pnmpc.model */
#endif

#define NX @MODEL_UPPER@_NX
#define NU @MODEL_UPPER@_NU
#define NP @MODEL_UPPER@_NP
#define NN @MODEL_UPPER@_N

enum {
    PNMPC_CMD_PREPARE = 1,  /* set parameters, shift the iterate, RTI phase 1 */
    PNMPC_CMD_FEEDBACK = 2, /* set x0, RTI phase 2, read the solution */
    PNMPC_CMD_SOLVE = 4,    /* set parameters and x0, full solve (SQP), read */
    PNMPC_CMD_LOAD = 8,     /* write the buffer's trajectory into the iterate */
    PNMPC_CMD_SHIFT = 16    /* shift the iterate before a SOLVE */
};

#define STAT_BUF 4096
static double stat_buf[STAT_BUF];
static double traj_x[(NN + 1) * NX];
static double traj_u[NN * (NU > 0 ? NU : 1)];

int custom_update_init_function(@MODEL@_solver_capsule *capsule) { (void)capsule; return 0; }
int custom_update_terminate_function(@MODEL@_solver_capsule *capsule) { (void)capsule; return 0; }

static void shift_iterate(@MODEL@_solver_capsule *c, double shift)
{
    ocp_nlp_config *cfg = c->nlp_config;
    ocp_nlp_dims *dims = c->nlp_dims;
    ocp_nlp_out *out = c->nlp_out;
    if (shift <= 0.0) return;
    for (int k = 0; k <= NN; k++) ocp_nlp_out_get(cfg, dims, out, k, "x", traj_x + k * NX);
    for (int k = 0; k < NN; k++) ocp_nlp_out_get(cfg, dims, out, k, "u", traj_u + k * NU);
    double xk[NX], uk[NU > 0 ? NU : 1];
    for (int k = 0; k <= NN; k++) {
        double s = k + shift;
        int i = (int)floor(s);
        double f = s - i;
        if (i >= NN) { i = NN; f = 0.0; }
        for (int j = 0; j < NX; j++) {
            double a = traj_x[i * NX + j];
            double b = (i < NN) ? traj_x[(i + 1) * NX + j] : a;
            xk[j] = (1.0 - f) * a + f * b;
        }
        ocp_nlp_out_set(cfg, dims, out, k, "x", xk);
        if (k < NN) {
            double su = k + shift;
            int iu = (int)floor(su);
            double fu = su - iu;
            if (iu >= NN - 1) { iu = NN - 1; fu = 0.0; }
            for (int j = 0; j < NU; j++) {
                double a = traj_u[iu * NU + j];
                double b = (iu < NN - 1) ? traj_u[(iu + 1) * NU + j] : a;
                uk[j] = (1.0 - fu) * a + fu * b;
            }
            ocp_nlp_out_set(cfg, dims, out, k, "u", uk);
        }
    }
}

#if PNMPC_NCB > 0
static casadi_real cb_w[PNMPC_CB_SZ_W + 1];
static casadi_int cb_iw[PNMPC_CB_SZ_IW + 1];
#endif

/* x0's perception states from its pose and the features of node 0: the
 * augmented c_beta starts from the measurement, never from the prediction. */
static void recompute_c_beta(double *x0, const double *params0)
{
#if PNMPC_NCB > 0
    double cb[PNMPC_NCB];
    const casadi_real *arg[2] = {x0, params0 + PNMPC_FEATURE_OFFSET};
    casadi_real *res[1] = {cb};
    @MODEL@_x0_c_beta(arg, res, cb_iw, cb_w, 0);
    for (int j = 0; j < PNMPC_NCB; j++) x0[PNMPC_CB_START + j] = cb[j];
#else
    (void)x0;
    (void)params0;
#endif
}

static void set_x0(@MODEL@_solver_capsule *c, double *x0)
{
    ocp_nlp_constraints_model_set(c->nlp_config, c->nlp_dims, c->nlp_in, 0, "lbx", x0);
    ocp_nlp_constraints_model_set(c->nlp_config, c->nlp_dims, c->nlp_in, 0, "ubx", x0);
}

static void read_solution(@MODEL@_solver_capsule *c, double *xs, double *us, double *stats, int status)
{
    ocp_nlp_config *cfg = c->nlp_config;
    ocp_nlp_dims *dims = c->nlp_dims;
    ocp_nlp_out *out = c->nlp_out;
    for (int k = 0; k <= NN; k++) ocp_nlp_out_get(cfg, dims, out, k, "x", xs + k * NX);
    for (int k = 0; k < NN; k++) ocp_nlp_out_get(cfg, dims, out, k, "u", us + k * NU);

    int sqp_iter = 0, stat_m = 0, stat_n = 0;
    ocp_nlp_get(cfg, c->nlp_solver, "sqp_iter", &sqp_iter);
    ocp_nlp_get(cfg, c->nlp_solver, "stat_m", &stat_m);
    ocp_nlp_get(cfg, c->nlp_solver, "stat_n", &stat_n);
    int rows = stat_m < sqp_iter + 1 ? stat_m : sqp_iter + 1;
    double qp_iter = 0.0;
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

    double max_slack = 0.0, sl[64];
    for (int k = 1; k <= NN; k++) {
        int ns = ocp_nlp_dims_get_from_attr(cfg, dims, out, k, "sl");
        if (ns <= 0 || ns > 64) continue;
        ocp_nlp_out_get(cfg, dims, out, k, "sl", sl);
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

int custom_update_function(@MODEL@_solver_capsule *capsule, double *data, int data_len)
{
    const int need = 2 + NX + (NN + 1) * NP + (NN + 1) * NX + NN * NU + 8;
    if (data_len < need) return -1;
    int cmd = (int)data[0];
    double shift = data[1];
    double *x0 = data + 2;
    double *params = x0 + NX;
    double *xs = params + (NN + 1) * NP;
    double *us = xs + (NN + 1) * NX;
    double *stats = us + NN * NU;
    ocp_nlp_config *cfg = capsule->nlp_config;
    int status = 0;
    double t_prepare = 0.0;

    if (cmd & PNMPC_CMD_LOAD) {
        if (cmd & (PNMPC_CMD_FEEDBACK | PNMPC_CMD_SOLVE)) {
            /* a fresh guess starts at x0, perception states included */
            recompute_c_beta(x0, params);
            for (int k = 0; k <= NN; k++) memcpy(xs + k * NX, x0, NX * sizeof(double));
        }
        for (int k = 0; k <= NN; k++) ocp_nlp_out_set(cfg, capsule->nlp_dims, capsule->nlp_out, k, "x", xs + k * NX);
        for (int k = 0; k < NN; k++) ocp_nlp_out_set(cfg, capsule->nlp_dims, capsule->nlp_out, k, "u", us + k * NU);
    }
    if (cmd & (PNMPC_CMD_PREPARE | PNMPC_CMD_SOLVE)) {
        for (int k = 0; k <= NN; k++) @MODEL@_acados_update_params(capsule, k, params + k * NP, NP);
    }
    if (cmd & PNMPC_CMD_PREPARE) {
        shift_iterate(capsule, shift);
        int phase = 1;
        ocp_nlp_solver_opts_set(cfg, capsule->nlp_opts, "rti_phase", &phase);
        status = @MODEL@_acados_solve(capsule);
        ocp_nlp_get(cfg, capsule->nlp_solver, "time_tot", &t_prepare);
        stats[0] = status;
        stats[2] = t_prepare;
        stats[7] = 0.0;
    }
    if (cmd & PNMPC_CMD_FEEDBACK) {
        recompute_c_beta(x0, params);
        set_x0(capsule, x0);
        int phase = 2;
        ocp_nlp_solver_opts_set(cfg, capsule->nlp_opts, "rti_phase", &phase);
        status = @MODEL@_acados_solve(capsule);
        read_solution(capsule, xs, us, stats, status);
        stats[7] = stats[2];  /* the feedback phase alone */
        stats[2] += t_prepare;
        stats[3] = t_prepare;  /* RTI: the preparation phase is the linearisation */
    }
    if (cmd & PNMPC_CMD_SOLVE) {
        if (cmd & PNMPC_CMD_SHIFT) shift_iterate(capsule, shift);
        recompute_c_beta(x0, params);
        set_x0(capsule, x0);
        int phase = 0;
        ocp_nlp_solver_opts_set(cfg, capsule->nlp_opts, "rti_phase", &phase);
        status = @MODEL@_acados_solve(capsule);
        read_solution(capsule, xs, us, stats, status);
        stats[7] = stats[2];
    }
    return 0;
}
