/*
 * rtm_step.c -- the whole simultaneous MHE-MPC step (SimultaneousController.step
 * with sqp_iterations=1, disturbance="none", arrival="fixed"):
 * push y_k, shift the windows, condense around the shifted previous solution,
 * update + warm-start + solve the OSQP workspace, extract u_k and x_{k|k},
 * shift the solution into the next nominal, update the prior.
 * One static instance per prefix; no allocation, no recursion.
 */
#include <math.h>
#include "rtm_internal.h"

#define NX RTM_NX
#define NU RTM_NU
#define NY RTM_NY
#define NE RTM_NE
#define NC RTM_NC
#define NZ RTM_NZ
#define IW0 RTM_IW0
#define IU0 RTM_IU0

static struct {
    int initialised;
    int k;
    int nY, nU;                            /* entries held in the window */
    real Y[(NE + 1) * NY];
    unsigned char mask[(NE + 1) * NY];
    real U[RTM_UBUF];
    real prior[NX];
    real u_last[NU];
    real x0bar[NX];
    real wbar[RTM_WBUF];
    real ubar[NC * NU];
    real y_prev[RTM_MBUF];
    int ne_prev, have_dual;
    real y0[RTM_MBUF];
    real z[NZ];
    real Xs[RTM_NNODE * NX];
    real x_hat[NX];
    real plan[NC * NU];
    real costs[2];
    int iterations;
    int status;
    int qp_status;
    int faults;
} S;

static RTM(qp_t) QP;

static const char *const status_msg[] = {
    "ok",
    "fallback: QP failed, shifted previous plan applied (clipped to U and dU)",
    "bad argument (NULL pointer)",
};

static const char *const qp_status_msg[] = {
    "solved", "solved_inaccurate", "max_iter_reached", "infeasible", "failed", "none",
};

const char *RTM(status_message)(int status)
{
    if (status < 0 || status >= (int)(sizeof status_msg / sizeof status_msg[0])) return "unknown status";
    return status_msg[status];
}

const char *RTM(qp_status_message)(int status)
{
    if (status < 0 || status >= (int)(sizeof qp_status_msg / sizeof qp_status_msg[0])) return "unknown";
    return qp_status_msg[status];
}

static void clip_input(const real *u, const real *u_prev, real *out)
{
    for (int i = 0; i < NU; ++i) {
        real v = u[i];
        const real lo = u_prev[i] + RTM(d_du_lo)[i], up = u_prev[i] + RTM(d_du_up)[i];
        if (RTM_HAS_DU) { v = v < lo ? lo : v; v = v > up ? up : v; }
        if (RTM_HAS_U) {
            v = v < RTM(d_u_lo)[i] ? RTM(d_u_lo)[i] : v;
            v = v > RTM(d_u_up)[i] ? RTM(d_u_up)[i] : v;
        }
        out[i] = v;
    }
}

void RTM(init)(const real *x_prior, const real *u_prev)
{
    real u0[NU];
    S.k = 0;
    S.nY = S.nU = 0;
    for (int i = 0; i < NX; ++i) S.prior[i] = x_prior ? x_prior[i] : 0;
    for (int i = 0; i < NU; ++i) S.u_last[i] = u_prev ? u_prev[i] : 0;
    clip_input(S.u_last, S.u_last, u0);
    for (int i = 0; i < NX; ++i) S.x0bar[i] = S.x_hat[i] = S.prior[i];
    for (int i = 0; i < RTM_WBUF; ++i) S.wbar[i] = 0;
    for (int j = 0; j < NC; ++j)
        for (int i = 0; i < NU; ++i) S.ubar[j * NU + i] = S.plan[j * NU + i] = u0[i];
    S.have_dual = 0;
    S.ne_prev = 0;
    S.iterations = 0;
    S.status = RTM_OK;
    S.qp_status = RTM_QP_NONE;
    S.faults = 0;
    S.costs[0] = S.costs[1] = 0;
    S.initialised = 1;
    /* back to the initial step size so that a restarted run repeats the first one */
    (void)osqp_update_rho(&RTM(qp_solver), (OSQPFloat)RTM_RHO0);
}

static void push(const real *y)
{
    if (S.k > 0 && NE > 0) {               /* U.append(u_last), keep the last Ne */
        if (S.nU == NE) {
            for (int i = 0; i < (NE - 1) * NU; ++i) S.U[i] = S.U[i + NU];
            --S.nU;
        }
        for (int i = 0; i < NU; ++i) S.U[S.nU * NU + i] = S.u_last[i];
        ++S.nU;
    }
    if (S.nY == NE + 1) {                  /* Y.append(y), keep the last Ne+1 */
        for (int i = 0; i < NE * NY; ++i) {
            S.Y[i] = S.Y[i + NY];
            S.mask[i] = S.mask[i + NY];
        }
        --S.nY;
    }
    for (int i = 0; i < NY; ++i) {
        const int ok = isfinite(y[i]) ? 1 : 0;   /* non-finite channel = missing */
        S.Y[S.nY * NY + i] = ok ? y[i] : 0;
        S.mask[S.nY * NY + i] = (unsigned char)ok;
        if (!ok) S.faults |= RTM_FAULT_MEASUREMENT_NONFINITE;
    }
    ++S.nY;
}

static int map_qp_status(OSQPInt flag, OSQPInt val)
{
    if (flag) return RTM_QP_FAILED;
    switch (val) {
    case OSQP_SOLVED: return RTM_QP_SOLVED;
    case OSQP_SOLVED_INACCURATE: return RTM_QP_SOLVED_INACCURATE;
    case OSQP_MAX_ITER_REACHED:
    case OSQP_TIME_LIMIT_REACHED: return RTM_QP_MAX_ITER;
    case OSQP_PRIMAL_INFEASIBLE:
    case OSQP_PRIMAL_INFEASIBLE_INACCURATE:
    case OSQP_DUAL_INFEASIBLE:
    case OSQP_DUAL_INFEASIBLE_INACCURATE: return RTM_QP_INFEASIBLE;
    default: return RTM_QP_FAILED;
    }
}

RTM(status) RTM(step)(const real *y, real *u)
{
    OSQPSolver *solver = &RTM(qp_solver);
    int ok, ne, ne_next, shift;
    OSQPInt flag;

    if (!y || !u) return RTM_BAD_ARGUMENT;
    if (!S.initialised) RTM(init)(0, 0);
    S.faults = 0;
    push(y);
    ne = S.k < NE ? S.k : NE;

    /* warm start of the dual: rows follow their (kind, time, component) key */
    if (S.have_dual) {
        const int t = S.ne_prev < ne ? S.ne_prev : NE;
        const int32_t *map = &RTM(d_dual_map)[t * RTM_MBUF];
        for (int r = 0; r < RTM_M; ++r) S.y0[r] = map[r] >= 0 ? S.y_prev[map[r]] : 0;
    } else {
        for (int r = 0; r < RTM_M; ++r) S.y0[r] = 0;
    }

    RTM(condense)(&QP, ne, S.x0bar, S.wbar, S.ubar, S.Y, S.mask, S.U, S.prior, S.u_last);
    flag = osqp_update_data_vec(solver, QP.g, QP.l, QP.u);
    if (!flag) flag = osqp_update_data_mat(solver, QP.Px, OSQP_NULL, RTM_NNZP,
                                           QP.Ax, OSQP_NULL, RTM_NNZA);
    if (!flag) flag = osqp_warm_start(solver, QP.zbar, S.y0);
    if (!flag) flag = osqp_solve(solver);
    S.qp_status = map_qp_status(flag, solver->info->status_val);
    S.iterations = (int)solver->info->iter;
    ok = S.qp_status == RTM_QP_SOLVED || S.qp_status == RTM_QP_SOLVED_INACCURATE;
    if (ok)
        for (int i = 0; i < NZ; ++i)
            if (!isfinite(solver->solution->x[i])) { ok = 0; S.qp_status = RTM_QP_FAILED; }

    if (ok) {
        for (int i = 0; i < NZ; ++i) S.z[i] = solver->solution->x[i];
        /* project onto U and dU: the QP meets them only to its tolerance */
        clip_input(&S.z[IU0], S.u_last, u);
        for (int r = 0; r < RTM_M; ++r) S.y_prev[r] = solver->solution->y[r];
        S.have_dual = 1;
        S.status = RTM_OK;
    } else {                               /* apply the shifted previous plan */
        for (int i = 0; i < NZ; ++i) S.z[i] = QP.zbar[i];
        clip_input(S.ubar, S.u_last, u);
        S.have_dual = 0;
        S.status = RTM_FALLBACK;
    }
    RTM(states)(&QP, S.z, S.Xs);
    if (ok) {
        RTM(costs)(&QP, S.z, S.Xs, S.prior, S.costs);
    } else {
        S.costs[0] = S.costs[1] = (real)NAN;
    }

    /* shift into the next nominal */
    shift = S.k >= NE ? 1 : 0;
    ne_next = S.k + 1 < NE ? S.k + 1 : NE;
    for (int i = 0; i < NX; ++i) S.x0bar[i] = S.Xs[shift * NX + i];
    for (int j = 0; j < ne_next; ++j) {
        const int src = j + shift;
        for (int i = 0; i < NX; ++i) S.wbar[j * NX + i] = src < ne ? S.z[IW0 + src * NX + i] : 0;
    }
    for (int j = 0; j < NC; ++j) {
        const int src = j + 1 < NC ? j + 1 : NC - 1;
        for (int i = 0; i < NU; ++i) S.ubar[j * NU + i] = S.z[IU0 + src * NU + i];
    }
    S.ne_prev = ne;
    if (shift)
        for (int i = 0; i < NX; ++i) S.prior[i] = S.Xs[NX + i];
    for (int i = 0; i < NC * NU; ++i) S.plan[i] = S.z[IU0 + i];
    for (int i = 0; i < NX; ++i) S.x_hat[i] = S.Xs[ne * NX + i];
    for (int i = 0; i < NU; ++i) S.u_last[i] = u[i];
    ++S.k;
    return (RTM(status))S.status;
}

const real *RTM(x_hat)(void) { return S.x_hat; }
const real *RTM(plan)(void) { return S.plan; }
const real *RTM(prior)(void) { return S.prior; }
const real *RTM(u_last)(void) { return S.u_last; }
int RTM(last_iterations)(void) { return S.iterations; }
RTM(status) RTM(last_status)(void) { return (RTM(status))S.status; }
int RTM(last_qp_status)(void) { return S.qp_status; }
int RTM(last_faults)(void) { return S.faults; }
void RTM(last_costs)(real *psi) { psi[0] = S.costs[0]; psi[1] = S.costs[1]; }
int RTM(sample)(void) { return S.k; }
