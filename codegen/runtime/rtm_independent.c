/*
 * rtm_independent.c -- the independent MHE + MPC step (IndependentController.step) behind
 * the public API of <prefix>controller.h, the one of the simultaneous controller.
 *
 * generate(..., scheme="independent") writes two sub-controllers, each the runtime of this
 * directory compiled with its own condensing data and solver workspaces:
 *   <prefix>mhe_ (mhe/): the MHE QP, phi = 1, Nc = 0 (RTM_ROLE 1); its window, arrival cost
 *                        and estimate x_{k|k};
 *   <prefix>mpc_ (mpc/): the MPC QP, phi = 0, Ne = 0, x_k pinned at the MHE's estimate
 *                        (RTM_ROLE 2); its plan, references, input and rate limits.
 * One step: the MHE with y_k (and u_{k-1}: the input applied, or the one returned), then the
 * MPC from its x_hat; with Ne = 0 the MHE's next prior is F(x_hat, u_k) (<prefix>mhe_predict).
 * Status FALLBACK when either QP fell back, else SOFTENED when either was softened, else OK;
 * the QP status is QP_FAILED after a fallback, else QP_SOLVED (as the Python controller);
 * faults are the union of both QPs' bits, iterations their sum, costs (Psi_E of the MHE,
 * Psi_C of the MPC) NaN after a fallback.
 * Static storage only; no allocation, no recursion.
 */
#include <math.h>
#include "rtm_config.h"
#include RTM_MHE_HEADER
#include RTM_MPC_HEADER

#define RTM_CAT_(a, b) a##b
#define RTM_CAT(a, b) RTM_CAT_(a, b)
#define TOP(name) RTM_CAT(RTM_PREFIX, name)
#define MHE(name) RTM_CAT(RTM_MHE_PREFIX, name)
#define MPC(name) RTM_CAT(RTM_MPC_PREFIX, name)

#define NX RTM_NX
#define NU RTM_NU
#define NP RTM_NP
#define NPB (NP > 0 ? NP : 1)

/* entry points of the sub-controllers outside their public headers (rtm_step.c) */
MPC(status) MPC(step_pinned)(const real *x_pin, real *u);
#if RTM_NE == 0
void MHE(predict)(const real *x_hat, const real *u, const real *p);
#endif

static struct {
    int initialised;
    int status, qp_status, faults, iterations;
    real costs[2];
    real violation;
    real p0[NPB];                  /* p of the first control stage (the preview's row 0) */
    int have_p0;                   /* 1: a preview was set for the next step */
} S;

TOP(status) TOP(init)(const real *x_prior, const real *u_prev)
{
    if ((int)MHE(init)(x_prior, u_prev) != RTM_OK) return RTM_BAD_ARGUMENT;   /* nothing done */
    (void)MPC(init)(x_prior, u_prev);     /* the same checks: accepted too */
    S.status = RTM_OK;
    S.qp_status = RTM_QP_NONE;
    S.faults = S.iterations = 0;
    S.costs[0] = S.costs[1] = 0;
    S.violation = 0;
    S.have_p0 = 0;
    S.initialised = 1;
    return RTM_OK;
}

TOP(status) TOP(step)(const real *y, real *u)
{
    return TOP(step_applied)(y, 0, u);
}

TOP(status) TOP(step_applied)(const real *y, const real *u_applied, real *u)
{
    real ua[NU], none[NU], psi[2];
    int st_e, st_c, fallback, softened;

    if (!y || !u) return RTM_BAD_ARGUMENT;
    if (u_applied)
        for (int i = 0; i < NU; ++i)
            if (!isfinite(u_applied[i])) return RTM_BAD_ARGUMENT;
    if (!S.initialised) (void)TOP(init)(0, 0);
    /* u_{k-1} of the estimation window: the input applied, else the one returned */
    for (int i = 0; i < NU; ++i) ua[i] = u_applied ? u_applied[i] : MPC(u_last)()[i];
    st_e = (int)MHE(step_applied)(y, ua, none);          /* writes no input (Nc = 0) */
    st_c = (int)MPC(step_pinned)(MHE(x_hat)(), u);
#if RTM_NE == 0
    MHE(predict)(MHE(x_hat)(), u, NP ? (S.have_p0 ? S.p0 : MPC(parameter)()) : 0);
#endif
    S.have_p0 = 0;
    fallback = st_e == RTM_FALLBACK || st_c == RTM_FALLBACK;
    softened = st_e == RTM_SOFTENED || st_c == RTM_SOFTENED;
    S.status = fallback ? RTM_FALLBACK : (softened ? RTM_SOFTENED : RTM_OK);
    S.qp_status = fallback ? RTM_QP_FAILED : RTM_QP_SOLVED;
    S.faults = MHE(last_faults)() | MPC(last_faults)();
    S.iterations = MHE(last_iterations)() + MPC(last_iterations)();
    S.violation = MHE(last_violation)() + MPC(last_violation)();
    if (fallback) {
        S.costs[0] = S.costs[1] = (real)NAN;
    } else {
        MHE(last_costs)(psi);
        S.costs[0] = psi[0];
        MPC(last_costs)(psi);
        S.costs[1] = psi[1];
    }
    return (TOP(status))S.status;
}

TOP(status) TOP(set_reference)(const real *x_ref, const real *u_ref)
{
    return (TOP(status))MPC(set_reference)(x_ref, u_ref);
}

TOP(status) TOP(set_parameter)(const real *p)
{
    if ((int)MHE(set_parameter)(p) != RTM_OK) return RTM_BAD_ARGUMENT;   /* nothing changed */
    return (TOP(status))MPC(set_parameter)(p);
}

TOP(status) TOP(set_parameter_preview)(const real *p_preview)
{
    const int st = (int)MPC(set_parameter_preview)(p_preview);
    if (st != RTM_OK) return (TOP(status))st;
    S.have_p0 = p_preview != 0;
    for (int i = 0; i < NP; ++i) S.p0[i] = p_preview ? p_preview[i] : 0;
    return RTM_OK;
}

TOP(status) TOP(set_bounds)(const real *x_lo, const real *x_up, const real *u_lo,
                            const real *u_up, const real *du_lo, const real *du_up)
{   /* the MPC checks every box; the MHE (the same generated x box) takes the state box */
    if ((int)MPC(set_bounds)(x_lo, x_up, u_lo, u_up, du_lo, du_up) != RTM_OK)
        return RTM_BAD_ARGUMENT;
    return (TOP(status))MHE(set_bounds)(x_lo, x_up, 0, 0, 0, 0);
}

TOP(status) TOP(add_late_measurement)(int d, const real *y)
{
    return (TOP(status))MHE(add_late_measurement)(d, y);
}

const real *TOP(parameter)(void) { return MPC(parameter)(); }
const real *TOP(x_ref)(void) { return MPC(x_ref)(); }
const real *TOP(u_ref)(void) { return MPC(u_ref)(); }
const real *TOP(x_hat)(void) { return MHE(x_hat)(); }
const real *TOP(theta_hat)(void) { return MHE(theta_hat)(); }
const real *TOP(d_hat)(void) { return MHE(d_hat)(); }
const real *TOP(plan)(void) { return MPC(plan)(); }
const real *TOP(prior)(void) { return MHE(prior)(); }
const real *TOP(u_last)(void) { return MPC(u_last)(); }
int TOP(last_iterations)(void) { return S.iterations; }
int TOP(last_sqp_iterations)(void) { return MHE(last_sqp_iterations)() + MPC(last_sqp_iterations)(); }
TOP(status) TOP(last_status)(void) { return (TOP(status))S.status; }
int TOP(last_qp_status)(void) { return S.qp_status; }
int TOP(last_faults)(void) { return S.faults; }
void TOP(arrival_weight)(real *P_inv) { MHE(arrival_weight)(P_inv); }
const real *TOP(worst_case_w)(void) { return MPC(worst_case_w)(); }
void TOP(last_costs)(real *psi) { psi[0] = S.costs[0]; psi[1] = S.costs[1]; }
real TOP(last_violation)(void) { return S.violation; }
int TOP(sample)(void) { return MHE(sample)(); }
const char *TOP(status_message)(int status) { return MHE(status_message)(status); }
const char *TOP(qp_status_message)(int qp_status) { return MHE(qp_status_message)(qp_status); }
