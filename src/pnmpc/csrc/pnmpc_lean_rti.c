/*
 * pnmpc's lean RTI driver: acados's own SQP_RTI phases, without re-casting
 * the solver workspace at every call.  Included by pnmpc_rti.c.
 *
 * Why: acados's ocp_nlp_sqp_rti() starts every call by casting its
 * workspace (a static ocp_nlp_sqp_rti_cast_workspace() in libacados): it
 * re-creates every workspace struct and zeroes a copy of the QP that only
 * parameter sensitivities use.  That is 0.1 M of the step's 2.1 M
 * instructions and, because it walks memory the solve then has to fetch
 * again, about a tenth of the step's time (docs/design.md).  The cast writes
 * the same pointers into the same memory every time, so once acados has done
 * it, this driver makes the same calls as ocp_nlp_sqp_rti() without it:
 *
 *   phases 0 and 1: alias the memory to the submodules, initialise them,
 *                   linearise (ocp_nlp_approximate_qp_matrices), timed;
 *   phases 0 and 2: acados's RTI feedback step (QP, update of the iterate);
 *   all phases:     the total time, and the status acados's step left.
 *
 * The feedback step is static in libacados.  Its address is read off the
 * call instruction at byte PNMPC_RTI_FEEDBACK_CALL of ocp_nlp_sqp_rti(),
 * which pnmpc sets only for the libacados.so whose machine code it was read
 * from (pnmpc._acados.lean_rti_feedback_call checks its SHA-256); for any
 * other build it is 0 and every call goes through ocp_nlp_solve().  The
 * caller must let acados cast the workspace first: pnmpc_rti.c uses acados's
 * driver for every step that loads a new initial guess (after construction
 * and after every reset).  The results are bit-identical to acados's driver
 * (tests/test_controller.py).
 */
#include <stdint.h>
#include <time.h>

#include "acados/ocp_nlp/ocp_nlp_sqp_rti.h"

typedef void (*rti_feedback_step_fn)(ocp_nlp_config *, ocp_nlp_dims *, ocp_nlp_in *, ocp_nlp_out *,
                                     ocp_nlp_sqp_rti_opts *, ocp_nlp_sqp_rti_memory *,
                                     ocp_nlp_sqp_rti_workspace *);

#define X86_CALL_REL32 0xE8

/* acados's static feedback step, or NULL where this libacados is not the checked one. */
static rti_feedback_step_fn rti_feedback_step(void)
{
#if PNMPC_RTI_FEEDBACK_CALL > 0
    /* Decoded at every call (a few instructions) rather than cached in a
     * static that parallel controllers would race on. */
    const unsigned char *call = (const unsigned char *)(uintptr_t)&ocp_nlp_sqp_rti + PNMPC_RTI_FEEDBACK_CALL;
    if (call[0] != X86_CALL_REL32) return NULL;
    int32_t rel;
    memcpy(&rel, call + 1, sizeof rel);
    return (rti_feedback_step_fn)(uintptr_t)(call + 5 + rel);
#else
    return NULL;
#endif
}

/* Seconds on the monotonic clock.  Not acados_tic/toc: the size of their
 * acados_timer depends on how libacados was compiled (MEASURE_TIMINGS). */
static double lean_clock_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* acados points nlp_mem->sqp_iter at a zeroed local of its own call; the
 * RTI phases only read it, so one zero shared by every controller will do
 * (never written: controllers may step in parallel threads). */
static int lean_sqp_iter = 0;

/* RTI phase `phase` (0 both, 1 preparation, 2 feedback) on an already cast
 * workspace; through ocp_nlp_solve() where the feedback step is unknown. */
static int lean_rti_phase(ocp_nlp_solver *solver, ocp_nlp_in *in, ocp_nlp_out *out, int phase)
{
    ocp_nlp_config *config = solver->config;
    ocp_nlp_dims *dims = solver->dims;
    ocp_nlp_sqp_rti_opts *opts = solver->opts;
    ocp_nlp_sqp_rti_memory *mem = solver->mem;
    ocp_nlp_sqp_rti_workspace *work = solver->work;
    rti_feedback_step_fn feedback = rti_feedback_step();
    opts->rti_phase = phase;
    if (feedback == NULL) return ocp_nlp_solve(solver, in, out);

    ocp_nlp_memory *nlp_mem = mem->nlp_mem;
    ocp_nlp_workspace *nlp_work = work->nlp_work;
    const double t_start = lean_clock_s();
    if (phase != 2) {
        mem->time_lin = 0.0;
        mem->time_reg = 0.0;
        ocp_nlp_alias_memory_to_submodules(config, dims, in, out, opts->nlp_opts, nlp_mem, nlp_work);
        ocp_nlp_initialize_submodules(config, dims, in, out, opts->nlp_opts, nlp_mem, nlp_work);
        nlp_mem->sqp_iter = &lean_sqp_iter;
        const double t_lin = lean_clock_s();
        ocp_nlp_approximate_qp_matrices(config, dims, in, out, opts->nlp_opts, nlp_mem, nlp_work);
        mem->time_lin += lean_clock_s() - t_lin;
    }
    if (phase != 1) feedback(config, dims, in, out, opts, mem, work);
    mem->time_tot = lean_clock_s() - t_start;
    return mem->status;
}
