/*
 * rtm_step.c -- the whole simultaneous MHE-MPC step (SimultaneousController.step
 * with sqp_iterations=1; every arrival law, rtm_arrival.c, and disturbance mode,
 * rtm_worstcase.c, selected by <prefix>modes.h):
 * push y_k, shift the windows, condense around the shifted previous solution,
 * solve the QP (the unconstrained shortcut first; then DAQP, rtm_daqp.c, the
 * warm-started OSQP workspace, or the structured path, rtm_riccati.c), extract u_k and x_{k|k},
 * shift the solution into the next nominal, update the prior.
 * Faults as in Python: non-finite QP data is never handed to OSQP (fallback,
 * "qp_nonfinite"); an infeasible or failed hard QP is followed by the softened
 * QP of rtmhempc/soft.py (RTM_SOFTEN; status SOFTENED): with DAQP in the same
 * workspace (rtm_daqp.c, soft constraints), with OSQP in a second workspace;
 * a non-finite nominal is repaired (clipped into the state box).
 * Every entry point checks its arguments (NULL, NaN/Inf, u_prev outside U) and
 * refuses with BAD_ARGUMENT, state unchanged; u is only written with finite values.
 * The sample counter saturates at INT_MAX (only k < Ne changes the step).
 * After init() every output equals a fresh instance's bit for bit: OSQP's
 * scaling is recomputed from each step's own data (restart_scaling).
 * One static instance per prefix; no allocation, no recursion.
 * RTM_ROLE 1/2: the MHE and the MPC of the independent scheme (IndependentController; the
 * wrapper rtm_independent.c calls them): the MHE (Nc = 0) writes no input, and with Ne = 0
 * its next prior is predict()'s; the MPC (Ne = 0) has no measurement, step_pinned() pins x_k.
 */
#include <limits.h>
#include <math.h>
#include "rtm_internal.h"
#if RTM_USES_OSQP
#include "types.h"
#include "algebra_impl.h"
#endif

static struct {
    int initialised;
    int k;
    int nY, nU;                            /* entries held in the window */
    real Y[(NE + 1) * NY];
    unsigned char mask[(NE + 1) * NY];
    real U[RTM_UBUF];
    real Uo[(NE + 1) * NUB];               /* input held at each node's sample: u_{j-1} */
    real prior[NX];
    real u_last[NUB];
    real x0bar[NX];
    real wbar[RTM_WBUF];
    real ubar[RTM_NCUBUF];
    real y_prev[RTM_MBUF];
    int ne_prev, have_dual;
    real y0[RTM_MBUF];
    real z[NZ];
    real Xs[RTM_NNODE * NX];
    real x_hat[NX];
    real plan[RTM_NCUBUF];
    real costs[2];
    real violation;
    real hdiag[NZ];                        /* diag(H) before factor_H */
    int iterations;
    int n_qp;                              /* QPs solved in the last step (SQP) */
    int status;
    int qp_status;
    int faults;
    real late[NE > 0 ? NE * NY : 1];       /* add_late_measurement(d, y): y_{k-d}, for the next step */
    unsigned char late_on[NE > 0 ? NE * NY : 1];
    int fails;                             /* consecutive fallbacks (estimation roles) */
    real anchor[NX];                       /* the prior of init(): theta_prior, d = 0 */
} S;

static RTM(qp_t) QP;

#if RTM_SOFTEN && RTM_USES_OSQP
#define NS RTM_NS
#define NSOFT RTM_NSOFT
#define MSOFT RTM_MSOFT
#define NNZA_SOFT (RTM_NNZA + 4 * NS)   /* hard columns + (row k, row m+k) per slack column */
static struct {                         /* the softened QP of one step (SoftCondenser.soften) */
    real Px[RTM_NNZPS];
    real Ax[RTM_NNZAS];
    real q[NSOFT];
    real l[MSOFT], u[MSOFT];
    real x0[NSOFT];
    real y0[MSOFT];                     /* zero dual warm start, as Python */
} SQ;
#endif

static const char *const status_msg[] = {
    "ok",
    "fallback: QP failed, shifted previous plan applied (clipped to U and dU)",
    "bad argument (NULL pointer, non-finite value or u_prev outside U): nothing done",
    "softened: hard QP infeasible or failed, softened QP solved (see last_violation)",
};

static const char *const qp_status_msg[] = {
    "solved", "solved_inaccurate", "max_iter_reached", "infeasible", "failed", "none", "nonfinite",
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
{   /* onto the current boxes (rtm_bounds.c) */
    const real *ulo = RTM(box_lower)(RTM_BOX_U), *uup = RTM(box_upper)(RTM_BOX_U);
    const real *dlo = RTM(box_lower)(RTM_BOX_DU), *dup = RTM(box_upper)(RTM_BOX_DU);
    for (int i = 0; i < NU; ++i) {
        real v = u[i];
        const real lo = u_prev[i] + dlo[i], up = u_prev[i] + dup[i];
        if (RTM_HAS_DU) { v = v < lo ? lo : v; v = v > up ? up : v; }
        if (RTM_HAS_U) {
            v = v < ulo[i] ? ulo[i] : v;
            v = v > uup[i] ? uup[i] : v;
        }
        out[i] = v;
    }
}

static int all_finite(const real *v, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}

#if RTM_USES_OSQP
/* OSQP rescales its stored data with the previous step's scaling before it computes the new
 * one (osqp_update_data_mat: unscale, update, scale; update_data_vec scales with the old
 * factors), so the rounding of every step depended on all the steps before it and a run
 * after init() differed from a fresh instance's (4e-11, 1e-7 with faults). With the scaling
 * set to the identity before the update, the stored data are exactly this step's and the
 * scaling is computed from them alone: OSQP's numbers are a function of this step's QP. */
static void restart_scaling(OSQPSolver *sv)
{
    OSQPScaling *sc = sv->work->scaling;
    if (!sv->settings->scaling || !sc) return;
    sc->c = sc->cinv = 1;
    for (OSQPInt i = 0; i < sc->D->length; ++i) sc->D->values[i] = sc->Dinv->values[i] = 1;
    for (OSQPInt i = 0; i < sc->E->length; ++i) sc->E->values[i] = sc->Einv->values[i] = 1;
}
#endif

RTM(status) RTM(init)(const real *x_prior, const real *u_prev)
{
    real u0[NUB];
    if ((x_prior && !all_finite(x_prior, NX)) || (u_prev && !all_finite(u_prev, NU)))
        return RTM_BAD_ARGUMENT;
    if (u_prev && RTM_HAS_U)               /* as Python: an input U never allowed is refused */
        for (int i = 0; i < NU; ++i)
            if (u_prev[i] < RTM(d_u_lo)[i] || u_prev[i] > RTM(d_u_up)[i]) return RTM_BAD_ARGUMENT;
    S.k = 0;
    S.nY = S.nU = 0;
    for (int i = 0; i < NX; ++i) S.prior[i] = x_prior ? x_prior[i] : 0;
    for (int i = 0; i < NU; ++i) S.u_last[i] = u_prev ? u_prev[i] : 0;
    clip_input(S.u_last, S.u_last, u0);
    for (int i = 0; i < NX; ++i) S.x0bar[i] = S.x_hat[i] = S.anchor[i] = S.prior[i];
    for (int i = 0; i < RTM_WBUF; ++i) S.wbar[i] = 0;
    S.fails = 0;
    for (int j = 0; j < NC; ++j)
        for (int i = 0; i < NU; ++i) S.ubar[j * NU + i] = S.plan[j * NU + i] = u0[i];
    S.have_dual = 0;
    S.ne_prev = 0;
    S.iterations = 0;
    S.status = RTM_OK;
    S.qp_status = RTM_QP_NONE;
    S.faults = 0;
    S.costs[0] = S.costs[1] = 0;
    S.violation = 0;
    for (int i = 0; i < (NE > 0 ? NE * NY : 1); ++i) S.late_on[i] = 0;
    if (S.initialised) RTM(parameter_reset)();   /* a restart forgets p (set before the first step: kept) */
    S.initialised = 1;
    RTM(arrival_init)();                   /* P = P0 (rtm_arrival.c) */
    RTM(worst_case_init)();
    /* back to the initial solver state so that a restarted run repeats the first one */
#if RTM_QP_DAQP
    RTM(daqp_reset)();
    RTM(huber_reset)();
#elif RTM_USES_OSQP
    (void)osqp_update_rho(&RTM(qp_solver), (OSQPFloat)RTM_RHO0);
#endif
#if RTM_SOFTEN && RTM_USES_OSQP
    (void)osqp_update_rho(&RTM(sqp_solver), (OSQPFloat)RTM_RHO0);
#endif
    return RTM_OK;
}

#if RTM_ROLE != RTM_ROLE_CONTROL            /* the MPC of the independent scheme: no window */
static void push(const real *y, const real *u_applied)
{
    const real *ua = u_applied ? u_applied : S.u_last;
    if (S.k > 0 && NE > 0) {               /* U.append(u_applied or u_last), keep the last Ne */
        if (S.nU == NE) {
            for (int i = 0; i < (NE - 1) * NU; ++i) S.U[i] = S.U[i + NU];
            --S.nU;
        }
        for (int i = 0; i < NU; ++i) S.U[S.nU * NU + i] = ua[i];
        ++S.nU;
    }
    if (S.nY == NE + 1) {                  /* Y.append(y), Uo.append(ua), keep the last Ne+1 */
        for (int i = 0; i < NE * NY; ++i) {
            S.Y[i] = S.Y[i + NY];
            S.mask[i] = S.mask[i + NY];
        }
        for (int i = 0; i < NE * NU; ++i) S.Uo[i] = S.Uo[i + NU];
        --S.nY;
    }
    for (int i = 0; i < NU; ++i) S.Uo[S.nY * NU + i] = ua[i];   /* u_prev at k = 0 */
    for (int i = 0; i < NY; ++i) {
        const int ok = isfinite(y[i]) ? 1 : 0;   /* non-finite channel = missing */
        S.Y[S.nY * NY + i] = ok ? y[i] : 0;
        S.mask[S.nY * NY + i] = (unsigned char)ok;
        if (!ok) S.faults |= RTM_FAULT_MEASUREMENT_NONFINITE;
    }
    ++S.nY;
#if RTM_NE > 0                             /* late measurements fill their sample's missing entries */
    for (int d = 1; d <= NE; ++d) {
        const int j = S.nY - 1 - d;
        for (int i = 0; i < NY; ++i) {
            unsigned char *on = &S.late_on[(d - 1) * NY + i];
            if (*on && j >= 0 && !S.mask[j * NY + i]) {
                S.Y[j * NY + i] = S.late[(d - 1) * NY + i];
                S.mask[j * NY + i] = 1;
            }
            *on = 0;
        }
    }
#endif
}
#endif

/* A measurement of sample k-d (1 <= d <= Ne, k the next step's sample) that arrived late: its
 * finite entries fill the missing ones of that sample when the next step pushes y_k (online.py).
 * BAD_ARGUMENT (nothing kept) for NULL y, d outside 1..Ne or before sample 0, and in a tree
 * without an estimation window. */
RTM(status) RTM(add_late_measurement)(int d, const real *y)
{
#if RTM_ROLE != RTM_ROLE_CONTROL && RTM_NE > 0
    if (!y || d < 1 || d > NE || d > S.k) return RTM_BAD_ARGUMENT;
    for (int i = 0; i < NY; ++i)
        if (isfinite(y[i])) {
            S.late[(d - 1) * NY + i] = y[i];
            S.late_on[(d - 1) * NY + i] = 1;
        }
    return RTM_OK;
#else
    (void)d;
    (void)y;
    return RTM_BAD_ARGUMENT;
#endif
}

#if RTM_USES_OSQP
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
#endif

#if !RTM_QP_RICCATI
static int finite_qp(void)
{   /* _finite_qp: H, g, A finite, bounds not NaN, l <= u (already clipped to +-INF) */
    for (int i = 0; i < NZ; ++i)
        for (int j = i; j < NZ; ++j) if (!isfinite(QP.H[i * NZ + j])) return 0;
    for (int c = 0; c < NZ; ++c)
        for (int p = RTM(d_A_p)[c]; p < RTM(d_A_p)[c + 1]; ++p)
            if (!isfinite(rtm_a(&QP, p, c))) return 0;
    for (int i = 0; i < NZ; ++i) if (!isfinite(QP.g[i])) return 0;
    for (int r = 0; r < RTM_M; ++r)
        if (isnan(QP.l[r]) || isnan(QP.u[r]) || QP.l[r] > QP.u[r]) return 0;
    return 1;
}
#endif

/* controllers.INACCURATE: the solver stopped at its cap or short of its tolerance */
static int inaccurate(int qp_status)
{
    return qp_status == RTM_QP_SOLVED_INACCURATE || qp_status == RTM_QP_MAX_ITER;
}

static int qp_fault(int qp_status)
{
    switch (qp_status) {
    case RTM_QP_INFEASIBLE: return RTM_FAULT_QP_INFEASIBLE;
    case RTM_QP_MAX_ITER: return RTM_FAULT_QP_MAX_ITER;
    case RTM_QP_NONFINITE: return RTM_FAULT_QP_NONFINITE;
    case RTM_QP_FAILED: return RTM_FAULT_QP_FAILED;
    default: return 0;
    }
}

/* controllers._usable: 1 when the states of S.z (into S.Xs) are finite and the estimated ones
 * (nodes 0..ne; none in the control role) within the state box's width of it (a zero-width
 * component: max(1, |lo|)). A solution a solver calls usable with an estimate further out is
 * none (a diverging window rollout's -2.6e6 against a box of +-5): a failed QP. */
static int in_reach(int ne)
{
    const int nest = RTM_ROLE == RTM_ROLE_CONTROL ? -1 : ne;   /* estimated nodes 0..nest */
#if RTM_QP_RICCATI
    /* the multistage QP's own node states: a rollout of z over a long unstable horizon
     * amplifies float round-off past any box (cubic S02, Nc = 70) */
    RTM(riccati_states)(S.z, S.Xs);
    return RTM(riccati_iterate_in_reach)(nest);
#else
    RTM(states)(&QP, S.z, S.Xs);
    for (int n = 0; n <= ne + NC; ++n)
        for (int i = 0; i < NX; ++i) {
            const real v = S.Xs[n * NX + i];
            if (!isfinite(v)) return 0;
            if (n <= nest && !rtm_reachable(v, RTM(d_box_lo)[i], RTM(d_box_hi)[i])) return 0;
        }
    return 1;
#endif
}

/* A hard solve's verdict: a solution the solver calls usable (ok) that is out of reach is a
 * failed QP; an inaccurate status is a fault either way. */
static int accept_hard(int ok, int ne)
{
    if (ok && !in_reach(ne)) {
        ok = 0;
        S.qp_status = RTM_QP_FAILED;
    }
    if (inaccurate(S.qp_status)) S.faults |= RTM_FAULT_QP_INACCURATE;
    return ok;
}

#if RTM_SOFTEN && RTM_QP_DAQP
/* _LTVSolver._solve_soft with DAQP: 1 and S.z, S.y_prev, S.violation set when the softened QP
 * solved. The hard solve left DAQP's inverse factor in QP.H: the QP is condensed again (same
 * nominal and window, so the same QP) to have H itself. */
static int solve_soft(int ne)
{
    int st, it = 0;
    real viol = 0;
    RTM(condense)(&QP, ne, S.x0bar, S.wbar, S.ubar, S.Y, S.mask, S.U, S.Uo, S.prior, S.u_last);
#if RTM_WORST_CASE
    (void)RTM(worst_case_build)(&QP);      /* its faults are already counted */
#endif
    st = RTM(daqp_solve_soft)(&QP, S.z, S.y_prev, &it, &viol);
    S.iterations += it;
    if (st != RTM_QP_SOLVED && st != RTM_QP_SOLVED_INACCURATE) return 0;
    if (!in_reach(ne)) return 0;
    if (inaccurate(st)) S.faults |= RTM_FAULT_QP_INACCURATE;
    S.violation = viol;
    S.qp_status = st;
    return 1;
}
#elif RTM_SOFTEN && RTM_USES_OSQP
/* SoftCondenser.soften: A_soft = [A, D, -D; 0, I], l = [l; 0], u = [u; INF],
 * q = [g; rate; rate], H_soft = H plus, for the V slacks (phi > 0), the slack in the
 * residual of Psi_E: |LRe (C M z - rho + s e_c)|^2 at the slack's node. */
static void soft_build(int ne)
{
    const real phi2 = (real)(2 * RTM_PHI);
    int p = RTM_NNZA;
    for (int i = 0; i < RTM_NNZP; ++i) SQ.Px[i] = QP.Px[i];
    for (int i = 0; i < RTM_NNZA; ++i) SQ.Ax[i] = QP.Ax[i];
    for (int k = 0; k < NS; ++k) { SQ.Ax[p++] = 1; SQ.Ax[p++] = 1; }
    for (int k = 0; k < NS; ++k) { SQ.Ax[p++] = -1; SQ.Ax[p++] = 1; }
    for (int r = 0; r < RTM_M; ++r) { SQ.l[r] = QP.l[r]; SQ.u[r] = QP.u[r]; }
    for (int r = RTM_M; r < MSOFT; ++r) { SQ.l[r] = 0; SQ.u[r] = (real)RTM_INF; }
    for (int i = 0; i < NZ; ++i) SQ.q[i] = QP.g[i];
    for (int k = 0; k < NS; ++k) {           /* two statements: one element when NS = 0 */
        SQ.q[NZ + k] = RTM(d_s_rate)[k];
        SQ.q[NZ + NS + k] = RTM(d_s_rate)[k];
    }
#if RTM_NSV > 0                            /* softened V rows */
    if (!(RTM_PHI > 0)) return;
    p = RTM_NNZP;
    for (int j = 0; j < 2 * NS; ++j) {
        const int k = j % NS;
        if (RTM(d_row_kind)[k] != RTM_ROW_V) continue;
        const int node = RTM(d_row_node)[k], c = RTM(d_row_comp)[k];
        const real sj = j < NS ? 1 : -1;
        const int on = node <= ne && QP.mask[node * NY + c];
        /* z rows: 2 phi sj sum_i (LRe C M)_ia LRe_ic */
        for (int a = 0; a < NZ; ++a)
            SQ.Px[p++] = on ? phi2 * sj * RTM(v_slack_z)(&QP, node, c, a) : 0;
        /* coupled slack rows j2 <= j: 2 phi sj s2 (LRe' LRe)_{c c2} at the same node */
        for (int j2 = 0; j2 <= j; ++j2) {
            const int k2 = j2 % NS;
            if (RTM(d_row_kind)[k2] != RTM_ROW_V) continue;
            const int node2 = RTM(d_row_node)[k2], c2 = RTM(d_row_comp)[k2];
            const real s2 = j2 < NS ? 1 : -1;
            real v = 0;
            if (on && node2 == node && QP.mask[node * NY + c2]) {
                for (int i = 0; i < NY; ++i) v += RTM(d_LRe)[i * NY + c] * RTM(d_LRe)[i * NY + c2];
                v *= phi2 * sj * s2;
            }
            SQ.Px[p++] = v;
        }
        if (on)                            /* q -= 2 phi sj E' rE, rE = LRe rho */
            SQ.q[NZ + j] -= phi2 * sj * RTM(v_slack_r)(&QP, node, c);
    }
#else
    (void)ne;
    (void)phi2;
#endif
}

/* _LTVSolver._solve_soft: 1 and S.z, S.y_prev, S.violation set when the softened QP solved */
static int solve_soft(int ne)
{
    OSQPSolver *sv = &RTM(sqp_solver);
    OSQPInt flag;
    int st;
    soft_build(ne);
    for (int i = 0; i < NSOFT; ++i) SQ.x0[i] = i < NZ ? QP.zbar[i] : 0;
    for (int r = 0; r < MSOFT; ++r) SQ.y0[r] = 0;
    restart_scaling(sv);
    flag = osqp_update_data_vec(sv, SQ.q, SQ.l, SQ.u);
    if (!flag) flag = osqp_update_data_mat(sv, SQ.Px, OSQP_NULL, RTM_NNZPS,
                                           SQ.Ax, OSQP_NULL, NNZA_SOFT);
    if (!flag) flag = osqp_warm_start(sv, SQ.x0, SQ.y0);
    if (!flag) flag = osqp_solve(sv);
    st = map_qp_status(flag, sv->info->status_val);
    if (st != RTM_QP_SOLVED && st != RTM_QP_SOLVED_INACCURATE) return 0;
    for (int i = 0; i < NSOFT; ++i)
        if (!isfinite(sv->solution->x[i])) return 0;
    S.iterations += (int)sv->info->iter;
    for (int i = 0; i < NZ; ++i) S.z[i] = sv->solution->x[i];
    if (!in_reach(ne)) return 0;
    if (inaccurate(st)) S.faults |= RTM_FAULT_QP_INACCURATE;
    S.violation = 0;
    for (int i = NZ; i < NSOFT; ++i) S.violation += sv->solution->x[i] > 0 ? sv->solution->x[i] : 0;
    for (int r = 0; r < RTM_M; ++r) S.y_prev[r] = sv->solution->y[r];
    S.qp_status = st;
    return 1;
}
#endif

#if RTM_UNCONSTRAINED_FIRST && !RTM_QP_RICCATI
static int has_equality_row(void)
{
    for (int r = 0; r < RTM_M; ++r)
        if (QP.l[r] == QP.u[r]) return 1;
    return 0;
}
#endif

#if (RTM_UNCONSTRAINED_FIRST && !RTM_QP_RICCATI) || RTM_QP_DAQP
/* H = U'U: the upper Cholesky factor in place of QP.H's upper triangle (nothing reads H after
 * this: OSQP gets QP.Px, DAQP the factor); 0 when H is not positive definite. diag(H) is kept
 * in S.hdiag (DAQP's scaling). Right-looking in panels of four rows (rows contiguous): a panel is
 * factored with the updates of its own earlier rows, then the rows below take its four rank-1
 * updates in one pass (rtm_axpy4). */
#define PANEL 4
static int factor_H(void)
{
    real *H = QP.H;
    for (int k = 0; k < NZ; ++k) S.hdiag[k] = H[k * NZ + k];
    for (int k0 = 0; k0 < NZ; k0 += PANEL) {
        const int kb = NZ - k0 < PANEL ? NZ - k0 : PANEL;
        for (int p = k0; p < k0 + kb; ++p) {
            real *Hp = H + p * NZ;
            real d;
            for (int q = k0; q < p; ++q) rtm_axpy(Hp + p, H + q * NZ + p, -H[q * NZ + p], NZ - p);
            d = Hp[p];
            if (!(d > 0)) return 0;
            d = RTM_SQRT(d);
            Hp[p] = d;
            for (int j = p + 1; j < NZ; ++j) Hp[j] /= d;
        }
        for (int i = k0 + kb; i < NZ; ++i) {
            real *y = H + i * NZ + i;
            if (kb == PANEL) {
                const real a[PANEL] = {H[k0 * NZ + i], H[(k0 + 1) * NZ + i], H[(k0 + 2) * NZ + i],
                                       H[(k0 + 3) * NZ + i]};
                rtm_axpy4(y, H + k0 * NZ + i, H + (k0 + 1) * NZ + i, H + (k0 + 2) * NZ + i,
                          H + (k0 + 3) * NZ + i, a, NZ - i);
            } else {
                for (int q = k0; q < k0 + kb; ++q) rtm_axpy(y, H + q * NZ + i, -H[q * NZ + i], NZ - i);
            }
        }
    }
    return 1;
}
#endif

#if RTM_UNCONSTRAINED_FIRST && !RTM_QP_RICCATI
/* qp.unconstrained_minimiser, given the factor U of H: z = -H^-1 g; 1 when l <= A z <= u,
 * i.e. z is the QP's solution with all multipliers zero. */
static int unconstrained(real *z)
{
    const real *H = QP.H;
    real az[RTM_MBUF];
    for (int i = 0; i < NZ; ++i) z[i] = -QP.g[i];
    for (int k = 0; k < NZ; ++k) {         /* U' y = -g */
        const real *Hk = H + k * NZ;
        z[k] /= Hk[k];
        rtm_axpy(z + k + 1, Hk + k + 1, -z[k], NZ - k - 1);
    }
    for (int i = NZ - 1; i >= 0; --i) {    /* U z = y */
        const real *Hi = H + i * NZ;
        z[i] = (z[i] - rtm_dot(Hi + i + 1, z + i + 1, NZ - i - 1)) / Hi[i];
    }
    for (int i = 0; i < NZ; ++i)
        if (!isfinite(z[i])) return 0;
    for (int r = 0; r < RTM_M; ++r) az[r] = 0;
    for (int c = 0; c < NZ; ++c)
        for (int p = RTM(d_A_p)[c]; p < RTM(d_A_p)[c + 1]; ++p)
            az[RTM(d_A_i)[p]] += rtm_a(&QP, p, c) * z[c];
    for (int r = 0; r < RTM_M; ++r)
        if (!(az[r] >= QP.l[r] && az[r] <= QP.u[r])) return 0;
    return 1;
}
#endif

static real clip_state(real v, int i)
{
    v = v < RTM(d_box_lo)[i] ? RTM(d_box_lo)[i] : v;
    return v > RTM(d_box_hi)[i] ? RTM(d_box_hi)[i] : v;
}


#if RTM_UNCONSTRAINED_FIRST && !RTM_QP_RICCATI
/* The unconstrained minimiser is the solution: feasible and, with the Huber cost, every
 * outlier part's pull within its rate (HuberCondenser.unconstrained, rtm_huber.c) */
static int shortcut(int feasible)
{
#if RTM_NTH > 0
    return RTM(huber_inliers)(&QP, S.z, feasible) && feasible;
#else
    return feasible;
#endif
}
#endif

#if RTM_QP_DAQP && RTM_NTH > 0
/* The Huber QP through DAQP, which needs H itself: factor_H left U in QP.H's upper triangle,
 * H = U'U is formed back in place (rows from the last, each row's entries from the last: an
 * entry needs U's rows above it and its own row's diagonal, read before they are replaced;
 * NZ^3 / 6 multiply-adds against a second condensing of the window) */
static int huber_solve(void)
{
    real *H = QP.H;
    for (int k = NZ - 1; k >= 0; --k)
        for (int j = NZ - 1; j >= k; --j) {
            real s = 0;
            for (int i = 0; i <= k; ++i) s += H[i * NZ + k] * H[i * NZ + j];
            H[k * NZ + j] = s;
        }
    return RTM(huber_solve)(&QP, S.y0, S.z, S.y_prev, &S.iterations);
}
#endif

/* advance(): a non-finite nominal is repaired like Python (nan -> 0, +-inf -> the box's
 * extreme, all nodes clipped into the box; z: non-finite -> 0); after a fallback (the
 * nominal's rollout, which may diverge) the nodes are clipped into the box too */
static void repair_nominal(int nnode, int fallback)
{
    int bad = 0;
    real hmax = RTM(d_box_hi)[0], lmin = RTM(d_box_lo)[0];
    for (int i = 0; i < nnode * NX; ++i) bad |= !isfinite(S.Xs[i]);
    for (int i = 0; i < NZ; ++i) bad |= !isfinite(S.z[i]);
    if (!bad) {
        if (fallback)
            for (int i = 0; i < nnode * NX; ++i) S.Xs[i] = clip_state(S.Xs[i], i % NX);
        return;
    }
    S.faults |= RTM_FAULT_NOMINAL_NONFINITE;
    for (int i = 1; i < NX; ++i) {
        hmax = RTM(d_box_hi)[i] > hmax ? RTM(d_box_hi)[i] : hmax;
        lmin = RTM(d_box_lo)[i] < lmin ? RTM(d_box_lo)[i] : lmin;
    }
    for (int n = 0; n < nnode; ++n)
        for (int i = 0; i < NX; ++i) {
            real v = S.Xs[n * NX + i];
            v = isnan(v) ? 0 : (isinf(v) ? (v > 0 ? hmax : lmin) : v);
            S.Xs[n * NX + i] = clip_state(v, i);
        }
    for (int i = 0; i < NZ; ++i) if (!isfinite(S.z[i])) S.z[i] = 0;
}

#if RTM_ROLE != RTM_ROLE_CONTROL && RTM_NE > 0
/* _Base._estimator_outcome: a solved step resets the count of consecutive fallbacks; from the
 * RTM_REANCHOR_AFTER-th consecutive fallback on, each re-anchors the arrival: prior = (its
 * physical states, theta and d of init()'s prior) clipped into the box, P = P0, nominal =
 * that prior with w = 0 */
static void estimator_outcome(int ok)
{
    if (ok) {
        S.fails = 0;
        return;
    }
    if (S.fails < INT_MAX) ++S.fails;
    if (S.fails < RTM_REANCHOR_AFTER) return;
    for (int i = 0; i < NX; ++i)
        S.prior[i] = S.x0bar[i] = clip_state(i < RTM_NXP ? S.prior[i] : S.anchor[i], i);
    for (int i = 0; i < RTM_WBUF; ++i) S.wbar[i] = 0;
    RTM(arrival_init)();
    S.faults |= RTM_FAULT_REANCHORED;
}
#endif

static RTM(status) step_core(const real *y, const real *u_applied, real *u);

RTM(status) RTM(step)(const real *y, real *u)
{
    return RTM(step_applied)(y, 0, u);
}

RTM(status) RTM(step_applied)(const real *y, const real *u_applied, real *u)
{
    if (!y || !u) return RTM_BAD_ARGUMENT;
    if (u_applied && !all_finite(u_applied, NU)) return RTM_BAD_ARGUMENT;
    if (!S.initialised) (void)RTM(init)(0, 0);
    S.faults = 0;
    S.violation = 0;
#if RTM_ROLE != RTM_ROLE_CONTROL
    push(y, u_applied);
#endif
    return step_core(y, u_applied, u);
}

#if RTM_ROLE == RTM_ROLE_CONTROL
/* The MPC of the independent scheme: x_k pinned at x_pin (the MHE's estimate), which is also
 * the nominal first node (_LTVSolver.solve(x_pin=...)); no measurement. */
RTM(status) RTM(step_pinned)(const real *x_pin, real *u)
{
    if (!x_pin || !u || !all_finite(x_pin, NX)) return RTM_BAD_ARGUMENT;
    if (!S.initialised) (void)RTM(init)(0, 0);
    S.faults = 0;
    S.violation = 0;
    /* x_hat = x_pin before the step: offset-free targets this step's d_hat (apply_target), as
     * IndependentController (the simultaneous step uses k-1's) */
    for (int i = 0; i < NX; ++i) S.x0bar[i] = S.prior[i] = S.x_hat[i] = x_pin[i];
    return step_core(0, 0, u);
}
#endif

#if RTM_ROLE == RTM_ROLE_CONTROL
/* The state-feedback MPC (rtmhempc.MPCController.step): u_k for the measured state x_k. */
RTM(status) RTM(step_state)(const real *x, real *u)
{
    return RTM(step_pinned)(x, u);
}
#endif

#if RTM_ROLE == RTM_ROLE_ESTIMATION && RTM_NE == 0
void RTM(predict)(const real *x_hat, const real *u, const real *p);
#endif

#if RTM_ROLE == RTM_ROLE_ESTIMATION
/* The estimator (rtmhempc.Estimator.step): push y_k with u_applied = u_{k-1} (held until given
 * again; NULL = the held one) and write x_{k|k}. Without a window (Ne = 0) the prior is first
 * predicted from x_{k-1|k-1}, the held input and p_{k-1}. */
RTM(status) RTM(estimate)(const real *y, const real *u_applied, real *x_hat)
{
    real none[NUB];
    RTM(status) st;
    if (!y || !x_hat || (u_applied && !all_finite(u_applied, NU))) return RTM_BAD_ARGUMENT;
    if (!S.initialised) (void)RTM(init)(0, 0);
    if (u_applied)
        for (int i = 0; i < NU; ++i) S.u_last[i] = u_applied[i];
#if RTM_NE == 0
    if (S.k > 0) RTM(predict)(S.x_hat, S.u_last, RTM(p_node)(0));
#endif
    st = RTM(step_applied)(y, S.u_last, none);
    for (int i = 0; i < NX; ++i) x_hat[i] = S.x_hat[i];
    return st;
}
#endif

#if RTM_ROLE == RTM_ROLE_ESTIMATION && RTM_NE == 0
/* The MHE of the independent scheme without a backward window (Ne = 0): after the MPC, the
 * arrival step at (x_hat, u) and the next prior and nominal x_{k+1|k} = F(x_hat, u, p)
 * (IndependentController.step), NaN -> 0 and +-Inf -> the box's extremes, clipped into it. */
void RTM(predict)(const real *x_hat, const real *u, const real *p)
{
    real xn[NX], A[NX * NX], B[NX * NUB];
    real hmax = RTM(d_box_hi)[0], lmin = RTM(d_box_lo)[0];
#if RTM_ARRIVAL
    S.faults |= RTM(arrival_update)(x_hat, u, S.Uo, S.prior, S.Y, S.mask);
#endif
    rtm_stage_eval(x_hat, u, p, xn, A, B);
    for (int i = 1; i < NX; ++i) {
        hmax = RTM(d_box_hi)[i] > hmax ? RTM(d_box_hi)[i] : hmax;
        lmin = RTM(d_box_lo)[i] < lmin ? RTM(d_box_lo)[i] : lmin;
    }
    for (int i = 0; i < NX; ++i) {
        real v = xn[i];
        v = isnan(v) ? 0 : (isinf(v) ? (v > 0 ? hmax : lmin) : v);
        v = v < RTM(d_box_lo)[i] ? RTM(d_box_lo)[i] : v;
        S.prior[i] = S.x0bar[i] = v > RTM(d_box_hi)[i] ? RTM(d_box_hi)[i] : v;
    }
}
#endif

#if RTM_QP_RICCATI
/* One structured QP at the nominal (x0b, wb, ub) (_LTVSolver.solve's body); the softened QP
 * when the hard one is infeasible or fails. Returns 1 when z holds a solution (S.qp_status
 * says which), 0 otherwise. */
static int riccati_qp(int ne, const real *x0b, const real *wb, const real *ub)
{
    real viol;
    int it = 0, ok;
    RTM(riccati_build)(&QP, ne, x0b, wb, ub, S.Y, S.mask, S.U, S.Uo, S.prior, S.u_last);
    if (!RTM(riccati_finite)()) { S.qp_status = RTM_QP_NONFINITE; return 0; }
    S.qp_status = RTM(riccati_solve)(0, S.z, &it, &viol);
    S.iterations += it;
    ok = S.qp_status == RTM_QP_SOLVED || S.qp_status == RTM_QP_SOLVED_INACCURATE;
    ok = accept_hard(ok, ne);
#if RTM_SOFTEN
    if (!ok && (S.qp_status == RTM_QP_INFEASIBLE || S.qp_status == RTM_QP_FAILED)) {
        const int hard = S.qp_status;
        int st;
        it = 0;
        st = RTM(riccati_solve)(1, S.z, &it, &viol);
        S.iterations += it;
        if ((st == RTM_QP_SOLVED || st == RTM_QP_SOLVED_INACCURATE) && in_reach(ne)) {
            if (inaccurate(st)) S.faults |= RTM_FAULT_QP_INACCURATE;
            S.violation = viol;
            S.qp_status = st;
            S.faults |= qp_fault(hard) | RTM_FAULT_SOFTENED;
            return 1;
        }
    }
#endif
    return ok;
}

/* The SQP loop (_LTVSolver.solve, generate(sqp_iterations=...)): up to RTM_SQP_ITERATIONS
 * QPs, each linearised at the previous one's solution, stopping when the solution moves the
 * nominal by at most RTM_SQP_TOL; a softened or failed QP ends the loop (the step then
 * softens or falls back, as in Python). S.n_qp: the QPs solved. */
static void riccati_sqp(int ne)
{
    static real xb[NX], wb[RTM_WBUF], ub[RTM_NCUBUF];
    const real *x0b = S.x0bar, *w = S.wbar, *u = S.ubar;
    for (int it = 0; it < RTM_SQP_ITERATIONS; ++it) {
        real step = 0;
        S.n_qp = it + 1;
        if (!riccati_qp(ne, x0b, w, u) || (S.faults & RTM_FAULT_SOFTENED)) return;
        if (it + 1 == RTM_SQP_ITERATIONS) return;
        for (int i = 0; i < NZ; ++i) {
            const real d = fabs(S.z[i] - QP.zbar[i]);
            step = d > step ? d : step;
        }
        for (int i = 0; i < NX; ++i) xb[i] = S.z[i];
        for (int i = 0; i < ne * NWS; ++i) wb[i] = S.z[IW0 + i];
        for (int j = 0; j < NC; ++j)       /* per stage, each block's input held (u_plan) */
            for (int i = 0; i < NU; ++i) ub[j * NU + i] = S.z[IU0 + RTM_UBLK(j) * NU + i];
        if (step <= RTM_SQP_TOL) return;
        x0b = xb;
        w = wb;
        u = ub;
    }
}
#endif

static RTM(status) step_core(const real *y, const real *u_applied, real *u)
{
    int ok, softened = 0, ne, ne_next, shift;

    (void)y;
    (void)u_applied;
    (void)u;                               /* role estimation: no input */
    RTM(parameter_push)();                 /* p_k joins the window (rtm_parameter.c) */
    ne = S.k < NE ? S.k : NE;
    S.n_qp = 1;

#if RTM_QP_RICCATI
#if RTM_ND
    RTM(apply_target)(S.x_hat);            /* offset-free: d_hat of step k-1 (Python alike) */
#endif
    S.iterations = 0;
    riccati_sqp(ne);
    ok = S.qp_status == RTM_QP_SOLVED || S.qp_status == RTM_QP_SOLVED_INACCURATE;
    softened = ok && (S.faults & RTM_FAULT_SOFTENED) != 0;
#else
    /* warm start of the dual: rows follow their (kind, time, component) key */
    if (S.have_dual) {
        const int t = S.ne_prev < ne ? S.ne_prev : NE;
        const rtm_idx *map = &RTM(d_dual_map)[t * RTM_MBUF];
        for (int r = 0; r < RTM_M; ++r) S.y0[r] = map[r] >= 0 ? S.y_prev[map[r]] : 0;
    } else {
        for (int r = 0; r < RTM_M; ++r) S.y0[r] = 0;
    }

#if RTM_NTH > 0
    RTM(huber_shift)(S.have_dual, S.ne_prev, ne);   /* the outlier rows' warm duals */
#endif
#if RTM_ND
    RTM(apply_target)(S.x_hat);            /* offset-free: d_hat of step k-1 (Python alike) */
#endif
    RTM(condense)(&QP, ne, S.x0bar, S.wbar, S.ubar, S.Y, S.mask, S.U, S.Uo, S.prior, S.u_last);
#if RTM_WORST_CASE                         /* the maximised disturbances: H and g change */
    S.faults |= RTM(worst_case_build)(&QP);
#endif
    S.iterations = 0;
    ok = 0;
    if (!finite_qp()) {                    /* overflowed linearisation: never hand it to a solver */
        S.qp_status = RTM_QP_NONFINITE;
    } else {
        int factored = -1;                 /* -1 not tried, 0 H not positive definite, 1 U in QP.H */
#if RTM_UNCONSTRAINED_FIRST
        if (!has_equality_row()) {         /* an equality row: the solver's job (as Python) */
            factored = factor_H();
#if RTM_NTH > 0
            if (factored) RTM(huber_leverage)(&QP);   /* the parts' rates of this QP */
#endif
            if (factored && shortcut(unconstrained(S.z))) {   /* no bound active: the solution */
                S.qp_status = RTM_QP_SOLVED;
                ok = 1;
                for (int r = 0; r < RTM_M; ++r) S.y_prev[r] = 0;
            }
        }
#endif
        if (!ok) {
#if RTM_QP_DAQP && RTM_NTH > 0
            if (factored < 0 && (factored = factor_H()) != 0) RTM(huber_leverage)(&QP);
            S.qp_status = factored ? huber_solve() : RTM_QP_FAILED;
            ok = S.qp_status == RTM_QP_SOLVED || S.qp_status == RTM_QP_SOLVED_INACCURATE;
#elif RTM_QP_DAQP
            if (factored < 0) factored = factor_H();
            S.qp_status = factored ? RTM(daqp_solve)(&QP, S.hdiag, S.y0, S.z, S.y_prev,
                                                     &S.iterations)
                                   : RTM_QP_FAILED;
            ok = S.qp_status == RTM_QP_SOLVED || S.qp_status == RTM_QP_SOLVED_INACCURATE;
#else
            OSQPSolver *solver = &RTM(qp_solver);
            OSQPInt flag;
            (void)factored;
            restart_scaling(solver);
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
                for (int r = 0; r < RTM_M; ++r) S.y_prev[r] = solver->solution->y[r];
            }
#endif
        }
#ifdef RTM_TEST_QP_FAIL_AT
        /* test hook (tests/test_faults_c.py): the hard QP of step RTM_TEST_QP_FAIL_AT fails
         * numerically, as a solver that returns an unusable solution */
        if (S.k == RTM_TEST_QP_FAIL_AT) { ok = 0; S.qp_status = RTM_QP_FAILED; }
#endif
        ok = accept_hard(ok, ne);
#if RTM_SOFTEN
        if (!ok && (S.qp_status == RTM_QP_INFEASIBLE || S.qp_status == RTM_QP_FAILED)) {
            const int hard = S.qp_status;
            if (solve_soft(ne)) {
                ok = softened = 1;
                S.faults |= qp_fault(hard) | RTM_FAULT_SOFTENED;
            }
        }
#endif
    }
#endif /* RTM_QP_RICCATI */

    if (ok) {
        /* project onto U and dU: the QP meets them only to its tolerance */
#if RTM_NC > 0
        clip_input(&S.z[IU0], S.u_last, u);
#endif
        S.have_dual = 1;
        S.status = softened ? RTM_SOFTENED : RTM_OK;
    } else {                               /* apply the shifted previous plan */
        S.faults |= qp_fault(S.qp_status);
        for (int i = 0; i < NZ; ++i) S.z[i] = QP.zbar[i];
#if RTM_NC > 0
        clip_input(S.ubar, S.u_last, u);
#endif
        S.have_dual = 0;
        S.status = RTM_FALLBACK;
    }
    /* the states of S.z: in_reach() computed them for an accepted solution */
#if RTM_QP_RICCATI
    if (!ok) RTM(riccati_states)(S.z, S.Xs);
    if (ok) {
        RTM(riccati_costs)(S.z, S.Xs, S.costs);
    } else {
#else
    if (!ok) RTM(states)(&QP, S.z, S.Xs);
    if (ok) {
        RTM(costs)(&QP, S.z, S.Xs, S.prior, S.costs);
#if RTM_NTH > 0
        RTM(huber_costs)(&QP, S.z, S.costs);
#endif
    } else {
#endif
        S.costs[0] = S.costs[1] = (real)NAN;
    }
#if RTM_WORST_CASE                         /* w*(z); reported as Python for status OK only */
    RTM(worst_case_finish)(&QP, S.z, S.Xs, ok, ok && !softened, S.costs);
#endif
    repair_nominal(ne + NC + 1, !ok);

    /* shift into the next nominal */
    shift = S.k >= NE ? 1 : 0;
#if RTM_ROLE == RTM_ROLE_ESTIMATION && RTM_NE == 0
    shift = 0;                             /* the next prior is predict()'s */
#endif
    ne_next = S.k + 1 < NE ? S.k + 1 : NE;
    for (int i = 0; i < NX; ++i) S.x0bar[i] = S.Xs[shift * NX + i];
#if RTM_NE > 0
    for (int j = 0; j < ne_next; ++j) {
        const int src = j + shift;
        for (int i = 0; i < NWS; ++i) S.wbar[j * NWS + i] = src < ne ? S.z[IW0 + src * NWS + i] : 0;
    }
#else
    (void)ne_next;
#endif
    for (int j = 0; j < NC; ++j) {         /* the plan shifted, each block's input held */
        const int src = j + 1 < NC ? j + 1 : NC - 1;
        for (int i = 0; i < NU; ++i) S.ubar[j * NU + i] = S.z[IU0 + RTM_UBLK(src) * NU + i];
    }
    S.ne_prev = ne;
    if (shift) {
#if RTM_ARRIVAL                            /* next arrival weight, from the smoothed first node */
        S.faults |= RTM(arrival_update)(S.Xs, ne ? S.U : u, S.Uo, S.prior, S.Y, S.mask);
#endif
        for (int i = 0; i < NX; ++i) S.prior[i] = S.Xs[NX + i];
    }
    for (int j = 0; j < NC; ++j)
        for (int i = 0; i < NU; ++i) S.plan[j * NU + i] = S.z[IU0 + RTM_UBLK(j) * NU + i];
    for (int i = 0; i < NX; ++i) S.x_hat[i] = S.Xs[ne * NX + i];
#if RTM_ROLE != RTM_ROLE_CONTROL && RTM_NE > 0
    estimator_outcome(ok);
#endif
#if RTM_NC > 0                             /* the MHE (Nc = 0) writes no input */
    for (int i = 0; i < NU; ++i) S.u_last[i] = u[i];
#endif
    RTM(parameter_step_done)();
    if (S.k < INT_MAX) ++S.k;              /* saturates: every k >= Ne steps alike, never wraps */
#ifdef RTM_TEST_K_JUMP
    /* test hook (tests/test_adversarial_c.py): once the window is full, jump the counter to
     * RTM_TEST_K_JUMP, as if 2^31 steps had run */
    if (S.k == NE + 1) S.k = RTM_TEST_K_JUMP;
#endif
    return (RTM(status))S.status;
}

const real *RTM(x_hat)(void) { return S.x_hat; }
const real *RTM(theta_hat)(void) { return &S.x_hat[RTM_NXP]; }
const real *RTM(d_hat)(void) { return &S.x_hat[RTM_NXP + RTM_NTHETA]; }
const real *RTM(plan)(void) { return S.plan; }
const real *RTM(prior)(void) { return S.prior; }
const real *RTM(u_last)(void) { return S.u_last; }
int RTM(last_iterations)(void) { return S.iterations; }
int RTM(last_sqp_iterations)(void) { return S.n_qp; }
RTM(status) RTM(last_status)(void) { return (RTM(status))S.status; }
int RTM(last_qp_status)(void) { return S.qp_status; }
int RTM(last_faults)(void) { return S.faults; }
void RTM(last_costs)(real *psi) { psi[0] = S.costs[0]; psi[1] = S.costs[1]; }
real RTM(last_violation)(void) { return S.violation; }
int RTM(sample)(void) { return S.k; }   /* saturates at INT_MAX */
