/*
 * rtm_daqp.c -- the condensed QP solved by DAQP (dense dual active-set), as
 * rtmhempc.qp.DAQPBackend does in Python (generate(qp_solver="daqp")):
 *   - every variable gets a DAQP simple bound (ms = nz): the bound rows of
 *     Condenser.bound_rows (pin, box of x_{k-ne}, W, U; +-INF where none); the
 *     other rows of A are DAQP's general rows, in their order;
 *   - Jacobi scaling per step: d = diag(H)^(-1/2), H~ = D H D, f~ = D g,
 *     A~ = A_gen D, simple bounds / d;
 *   - the active set is warm-started from the shifted duals of the previous step
 *     (ACTIVE, plus LOWER for a negative dual; l == u rows ACTIVE|IMMUTABLE).
 * The Cholesky factor U of H (H = U'U) that the step computed for the
 * unconstrained shortcut is reused: U D is the factor of H~, handed to DAQP as a
 * factored Hessian (problem_type 2) so DAQP inverts it instead of factorising again.
 * qp->H holds the factor on entry and is DAQP's Rinv (packed, in place) during
 * the solve; nothing reads H after it.
 *
 * The softened QP (RTM_SOFTEN; rtmhempc.soft.DAQPSoftCondenser) goes through the
 * same workspace: the state rows (and the V rows when phi = 0) are DAQP soft
 * constraints with their L1 rate w and rho = 1 / reg (reg = DAQP_REGULARISATION
 * max(diag H, 1)); a V row whose slack enters the residual of Psi_E gets one
 * slack variable t (z_soft = [z; t], RTM_NT of them): its row stays hard with
 * coefficient 1 on t, t has the soft simple bound 0 <= t <= 0. H of the softened
 * QP is rebuilt by the caller (qp->H, rows of NZ) and packed, scaled and factored
 * here. DAQP's working set holds up to n + (number of soft constraints) rows,
 * which sizes L and the working-set vectors.
 *
 * The Huber QP (RTM_NTH > 0; rtmhempc.huber.DAQPHuberCondenser) is the same slacked QP with
 * one slack per output and node that enters no hard row (the outlier parts), warm-started,
 * with the hard QP's settings; the softened QP of a Huber QP has both kinds of slacks,
 * [z; t_huber; t_v].
 *
 * Storage is static and sized by the generated config (no allocation); DAQP's
 * set-up routines in api.c (which allocate) are neither vendored nor called.
 */
#include <math.h>
#include "rtm_internal.h"

#if RTM_QP_DAQP
#include "daqp.h"
#include "utils.h"

#define DN RTM_NZ
#define DMG RTM_DAQP_MG                  /* general rows */
#define DMGB RTM_DAQP_MGBUF           /* max(DMG, 1): C99 has no empty arrays */
#if RTM_SOFTEN
#define NT RTM_NT                         /* slack variables of the softened QP's V rows */
#define NSC RTM_NSOFTC                    /* its soft constraints */
#else
#define NT 0
#define NSC 0
#endif
#define NTH RTM_NTH                       /* outlier parts of the Huber QP (rtm_huber.c) */
#define SLACKED (RTM_SOFTEN || NTH > 0)   /* a QP with slack columns is solved */
#define DNS (DN + NTH + NT)               /* variables of the largest QP: [z; t_huber; t_v] */
#define DM (DNS + DMG)                    /* its constraints: DNS simple bounds first */
#define DW (DNS + NSC + NTH)              /* largest working set */
#define DRPS (DNS * (DNS + 1) / 2)        /* packed factor of the largest QP */
/* DAQP's vectors that live only within one solve sit in qp->H behind the packed factor
 * (RTM_HBUF leaves room): lam, lam_star, D, xldl, zldl (DW + 1 each), xold, v (DNS), Mu;
 * RTM_DAQP_TAIL entries (generator._daqp_tail), checked against this layout */
#define TAIL RTM_DAQP_TAIL
typedef char rtm_daqp_tail_check[TAIL == 5 * (DW + 1) + 2 * DNS + DMGB ? 1 : -1];
typedef char rtm_daqp_hbuf_check[RTM_HBUF >= DRPS + TAIL ? 1 : -1];

static struct {
    c_float f[DNS];
    c_float A[DMGB * DNS];               /* A_gen D, row-major (n columns) */
    c_float bu[DM], bl[DM];
#if !RTM_DAQP_M_SHARED
    c_float M[DMGB * DNS];               /* else in qp->M during a solve (restore_state_map) */
#endif
    c_float dupper[DM], dlower[DM], scaling[DM];
    int sense[DM];
    c_float x[DNS];
    c_float L[(DW + 1) * (DW + 2) / 2];
    int WS[DW + 1];
    int prox_mask[DNS];
    real d[DNS];                         /* Jacobi scaling of this step */
    real div[DNS];                       /* a d_i of the bound row a z_i of variable i */
#if SLACKED
    c_float w[DM], rho[DM];              /* soft weights per constraint (both sides alike) */
    int state_hard, state_soft;          /* DAQP's persistent state bits of each QP */
#endif
} W;

#ifdef RTM_DAQP_PROFILE
/* rtmhempc.budget's Cortex-M4F replay only: instructions retired in daqp_ldp (the iterations),
 * read around it with the target's counter (the replay main zeroes it before each step) */
#include "rt_target.h"
uint32_t RTM(daqp_ldp_instructions);
#endif

static DAQPSettings settings = RTM_DAQP_SETTINGS;
#if RTM_SOFTEN
static DAQPSettings soft_settings = RTM_DAQP_SOFT_SETTINGS;
#endif
static DAQPProblem prob;
static DAQPWorkspace work;

/* DAQP row i of a QP of n variables -> condenser row (-1: a variable without a bound, a slack) */
static int crow(int i, int n)
{
    if (i >= n) return RTM(d_daqp_grow)[i - n];
    return i < DN ? RTM(d_daqp_brow)[i] : -1;
}

void RTM(daqp_reset)(void)
{
    static const DAQPWorkspace zero_work;
    static const DAQPProblem zero_prob;
    for (int i = 0; i < DMGB * DNS; ++i) W.A[i] = 0;
    for (int i = 0; i < DNS; ++i) W.x[i] = 0;
    prob = zero_prob;
    prob.n = DN; prob.m = DN + DMG; prob.ms = DN;
    prob.f = W.f;
    prob.bupper = W.bu; prob.blower = W.bl;
    prob.sense = W.sense;                /* in place: daqp_update_ldp keeps it */
    prob.problem_type = 2;               /* H holds its upper Cholesky factor, packed */
    work = zero_work;
    work.qp = &prob;
    work.n = DN; work.m = DN + DMG; work.ms = DN;
#if !RTM_DAQP_M_SHARED
    work.M = W.M;
#endif
    work.dupper = W.dupper; work.dlower = W.dlower;
    work.sense = W.sense; work.scaling = W.scaling;
    work.x = work.u = W.x;
    work.L = W.L;
    work.WS = W.WS; work.prox_mask = W.prox_mask;
    work.settings = &settings;
    work.outer_iter = 1;
    for (int i = 0; i < DM; ++i) W.sense[i] = W.scaling[i] = 0;
    reset_daqp_workspace(&work);
#if SLACKED
    W.state_hard = W.state_soft = work.state;
#endif
}

#if RTM_DAQP_M_SHARED
/* The kept rows of the state map qp->M back from their rows in A~ = A_gen D (n columns) after
 * DAQP used its storage for M = A R^-1 (generator.py _daqp_m_shared): the rows rtm_a reads are
 * x_{k-ne}'s ([I 0]; general rows only with the pin) and the general state rows, x_est's of
 * nodes n <= ne, x_ctl's and x_term's of nodes ne + node */
static void restore_state_map(RTM(qp_t) *qp, int n)
{
    const int ne = qp->ne;
    for (int c = 0; c < NX; ++c)
        if (RTM(d_mslot)[c] >= 0) {
            real *row = rtm_mrow(qp, 0, c);
            for (int i = 0; i < NZ; ++i) row[i] = 0;
            row[c] = 1;
        }
    for (int gi = 0; gi < DMG; ++gi) {
        const int r = RTM(d_daqp_grow)[gi], node = RTM(d_row_node)[r], c = RTM(d_row_comp)[r];
        const c_float *a = &W.A[gi * n];
        real *row;
        switch (RTM(d_row_kind)[r]) {
        case RTM_ROW_XE:
            if (node > ne) continue;     /* a window node not yet filled (its row is 0) */
            row = rtm_mrow(qp, node, c);
            break;
        case RTM_ROW_XC:
        case RTM_ROW_XT:
            row = rtm_mrow(qp, ne + node, c);
            break;
        default:
            continue;
        }
        for (int k = 0; k < DN; ++k) row[k] = a[k] / W.d[k];
    }
}
#endif

/* Form the LDP of the data in W / prob (n variables, DAQP's Rinv = the packed factor R) and
 * solve it; the RTM_QP_* status; z (NZ) and, for soft, t (NT, into t) on success. */
static int ldp_core(int n, c_float *R, real *z, real *t, real *y, real *ys, int *iterations)
{
    c_float *tail = R + DRPS;
    int ef;
    for (int i = 0; i < TAIL; ++i) tail[i] = 0;   /* as a fresh workspace's: no history */
    work.lam = tail; work.lam_star = tail + (DW + 1); work.D = tail + 2 * (DW + 1);
    work.xldl = tail + 3 * (DW + 1); work.zldl = tail + 4 * (DW + 1);
    work.xold = tail + 5 * (DW + 1); work.v = work.xold + DNS;
    work.Mu = DMG > 0 ? work.v + DNS : 0;
    prob.n = n; prob.m = n + DMG; prob.ms = n;
    prob.H = work.Rinv = R;
    prob.A = W.A;
    ef = daqp_update_ldp(DAQP_UPDATE_Rinv | DAQP_UPDATE_M | DAQP_UPDATE_v | DAQP_UPDATE_d |
                         DAQP_UPDATE_sense, &work, &prob);
    if (ef < 0) return RTM_QP_FAILED;    /* the LDP could not be formed (as DAQPBackend) */
    work.outer_iter = 1;                 /* daqp_solve without its equality elimination and BnB */
#ifdef RTM_DAQP_PROFILE
    {
        const uint64_t t0 = rt_insn_counter();
        ef = daqp_ldp(&work);
        RTM(daqp_ldp_instructions) = (uint32_t)(rt_insn_counter() - t0);
    }
#else
    ef = daqp_ldp(&work);
#endif
    if (ef > 0) {
        ldp2qp_solution(&work);
        daqp_refine_primal(&work);
        if ((work.state & DAQP_STATE_NOISE_FLOOR) && daqp_violates_hard(&work))
            ef = DAQP_EXIT_OPTIMAL_INEXACT;
    }
    *iterations = work.iterations;
    if (ef < RTM_DAQP_EF_MIN || ef > RTM_DAQP_EF_MAX) return RTM_QP_FAILED;
    ef = RTM(d_daqp_status)[ef - RTM_DAQP_EF_MIN];
    if (ef != RTM_QP_SOLVED && ef != RTM_QP_SOLVED_INACCURATE) return ef;
    for (int i = 0; i < n; ++i) {
        const real v = W.x[i] * W.d[i];
        if (!isfinite(v)) return RTM_QP_FAILED;
        if (i < DN) z[i] = v; else t[i - DN] = v;
    }
    /* duals in the condenser's rows (daqp_extract_result: a wrong-signed multiplier of a hard
     * inequality is 0) */
    for (int r = 0; r < RTM_M; ++r) y[r] = 0;
    if (ys) for (int i = DN; i < n; ++i) ys[i - DN] = 0;
    for (int k = 0; k < work.n_active; ++k) {
        const int id = work.WS[k], r = crow(id, n), sn = work.sense[id];
        real lam = work.lam_star[k];
        if (ys && id >= DN && id < n) ys[id - DN] = lam / W.div[id];   /* a slack's bound */
        if (r < 0) continue;
        if (!(sn & (DAQP_IMMUTABLE | DAQP_SOFT)) && ((sn & DAQP_LOWER) ? lam > 0 : lam < 0))
            lam = 0;
        y[r] = id < DN ? lam / W.div[id] : lam;
    }
    return ef;
}

static int ldp_solve(RTM(qp_t) *qp, int n, c_float *R, real *z, real *t, real *y, real *ys,
                     int *iterations)
{
    int st;
#if RTM_DAQP_M_SHARED
    work.M = qp->M;
#else
    (void)qp;
#endif
    st = ldp_core(n, R, z, t, y, ys, iterations);
#if RTM_DAQP_M_SHARED
    restore_state_map(qp, n);
#endif
    return st;
}

/* f, div, the general rows A~ (n columns; slack columns are set by the caller) and the bounds
 * of the hard rows, from qp and W.d */
static void fill_rows(const RTM(qp_t) *qp, int n)
{
    for (int i = 0; i < DN; ++i) {
        const int p = RTM(d_daqp_bpos)[i];
        W.f[i] = qp->g[i] * W.d[i];
        W.div[i] = p >= 0 ? rtm_a(qp, p, i) * W.d[i] : 1;
    }
    for (int i = 0; i < DMGB * n; ++i) W.A[i] = 0;
    for (int c = 0; c < DN; ++c)
        for (int p = RTM(d_A_p)[c]; p < RTM(d_A_p)[c + 1]; ++p) {
            const int gi = RTM(d_daqp_gidx)[RTM(d_A_i)[p]];
            if (gi >= 0) W.A[gi * n + c] = rtm_a(qp, p, c) * W.d[c];
        }
}

/* bounds of DAQP constraint i (condenser row r >= 0) */
static void row_bounds(const RTM(qp_t) *qp, int i, int r, int n)
{
    const real inf = (real)RTM_INF;
    real lo = qp->l[r], up = qp->u[r];
    if (i < n) {                         /* bound row a z_i, a > 0: bounds / (a d_i) */
        lo = lo > -inf ? lo / W.div[i] : -inf;
        up = up < inf ? up / W.div[i] : inf;
    }
    W.bl[i] = lo; W.bu[i] = up;
}

int RTM(daqp_solve)(RTM(qp_t) *qp, const real *hdiag, const real *y0, real *z, real *y,
                    int *iterations)
{
    const real inf = (real)RTM_INF;
    c_float *R = qp->H;                  /* packed U D, then DAQP's Rinv, in H's storage */
    *iterations = 0;
    for (int i = 0; i < DN; ++i) W.d[i] = hdiag[i] > 0 ? 1 / RTM_SQRT(hdiag[i]) : 1;
    /* factor of D H D: row k of U scaled column-wise, packed by rows in place (the packed
     * index never exceeds the row-major one, so no entry is overwritten before it is read) */
    for (int k = 0, p = 0; k < DN; ++k)
        for (int j = k; j < DN; ++j, ++p) R[p] = qp->H[k * DN + j] * W.d[j];
    fill_rows(qp, DN);
    for (int i = 0; i < DN + DMG; ++i) {
        const int r = crow(i, DN);
        int s = 0;
        W.bl[i] = -inf; W.bu[i] = inf;
        if (r >= 0) {
            row_bounds(qp, i, r, DN);
            if (y0 && y0[r] > 0) s = DAQP_ACTIVE;
            if (y0 && y0[r] < 0) s = DAQP_ACTIVE | DAQP_LOWER;
            if (W.bl[i] == W.bu[i]) s = DAQP_ACTIVE | DAQP_IMMUTABLE;
        }
        W.sense[i] = s;
    }
#if SLACKED
    work.state = W.state_hard;
    work.rho_ls = work.rho_us = work.w_ls = work.w_us = 0;
#endif
    work.settings = &settings;
    {
        const int st = ldp_solve(qp, DN, R, z, 0, y, 0, iterations);
#if SLACKED
        W.state_hard = work.state;
#endif
        return st;
    }
}

#if RTM_SOFTEN
/* 1 when hard row r is a DAQP soft constraint of the softened QP (a state row, or a V row
 * without a slack variable) */
static int native_soft(int r)
{
    const int kind = RTM(d_row_kind)[r];
    return kind == RTM_ROW_XE || kind == RTM_ROW_XC || kind == RTM_ROW_XT ||
           (kind == RTM_ROW_V && NT == 0);
}
#endif

#if SLACKED

/* Slack q of a slacked QP [z; t_huber (NTH); t_v (NT)]: column c of LRe at output node `node`
 * in Psi_E's residual; *row the hard row it enters with coefficient 1 (-1: none, an outlier
 * part), *rate its L1 rate; 1 when it is on (its node in the window and measured, its V row
 * not off), else it has no coupling */
static int slack_of(const RTM(qp_t) *qp, int q, int *node, int *c, int *row, real *rate)
{
#if NTH > 0
    if (q < NTH) {
        *node = q / NY;
        *c = q % NY;
        *row = -1;
        *rate = RTM(huber_rate)(q);
        return *node <= qp->ne && qp->mask[q];
    }
#endif
#if RTM_SOFTEN && NT > 0
    {
        const real inf = (real)RTM_INF;
        const int r = RTM_V0 + q - NTH;
        *row = r;
        *node = RTM(d_row_node)[r];
        *c = RTM(d_row_comp)[r];
        *rate = RTM(d_soft_w)[r];
        return !(qp->l[r] <= -inf && qp->u[r] >= inf);
    }
#else
    (void)qp; (void)q;
    *node = *c = *row = -1;
    *rate = 0;
    return 0;
#endif
}

/* The QP with ns slack columns (soft.with_slacks; H itself in qp->H, rows of NZ, scratch
 * afterwards): the couplings B = 2 phi JE' E, C = 2 phi E' E and g_t = -2 phi E' rE of the
 * slacks' columns E of LRe, every slack's bound 0 <= t <= 0 a DAQP soft constraint with its
 * L1 rate. native: the softened QP (the state rows soft too, its own settings and state, cold);
 * else the Huber QP (warm: y0 the hard rows', yt0 the outlier rows' duals, start their sense
 * bits, rtm_huber.c). z, y (hard rows' duals), ys (the slacks' duals, or NULL), t (the
 * slacks); returns an RTM_QP_* status. */
static int slacked_solve(RTM(qp_t) *qp, int ns, int native, const real *y0, const real *yt0,
                         const int *start, real *z, real *y, real *ys, real *t, int *iterations)
{
    const real inf = (real)RTM_INF;
    const real phi2 = (real)(2 * RTM_PHI);
    c_float *R = qp->H;                  /* H (rows of NZ) in, packed factor of H_slacked~ out */
    const int N = DN + ns;
    real gt[NTH + NT > 0 ? NTH + NT : 1];
    real dmax = 0, reg;
    int st;
    *iterations = 0;
    for (int i = 0; i < DN; ++i) {
        W.d[i] = qp->H[i * DN + i];
        dmax = W.d[i] > dmax ? W.d[i] : dmax;
    }
    for (int q = 0; q < ns; ++q) {       /* diag(C) and g_t */
        int node, c, row;
        real rate, cc = 0;
        const int on = slack_of(qp, q, &node, &c, &row, &rate);
        if (on)
            for (int i = 0; i < NY; ++i) cc += RTM(d_LRe)[i * NY + c] * RTM(d_LRe)[i * NY + c];
        gt[q] = on ? -phi2 * RTM(v_slack_r)(qp, node, c) : 0;
        W.d[DN + q] = phi2 * cc * (q < NTH ? 1 + (real)RTM_HUBER_RIDGE : 1);
        dmax = W.d[DN + q] > dmax ? W.d[DN + q] : dmax;
    }
    reg = (real)RTM_DAQP_REG * (dmax > 1 ? dmax : 1);
    for (int i = DN; i < N; ++i) if (!(W.d[i] > 0)) W.d[i] = reg;   /* a slack with no cost */
    for (int i = 0; i < N; ++i) W.d[i] = W.d[i] > 0 ? 1 / RTM_SQRT(W.d[i]) : 1;
    /* D H D packed by rows of N in place: row k's entry j moves from k NZ + j to
     * P_k + j - k, P_k = k N - k (k - 1) / 2; P_k - k (NZ + 1) = k (2 ns - 1 - k) / 2, so rows
     * k >= 2 ns - 1 move down (ascending order is safe) and rows below it move up (descending
     * order is safe); the two groups' sources and destinations do not overlap */
    {
        const int k0 = 2 * ns - 1;
        for (int k = k0 > 0 ? k0 : 0; k < DN; ++k) {
            const int pk = k * N - k * (k - 1) / 2 - k;
            for (int j = k; j < DN; ++j) R[pk + j] = qp->H[k * DN + j] * W.d[k] * W.d[j];
        }
        for (int k = (k0 < DN ? k0 : DN) - 1; k >= 0; --k) {
            const int pk = k * N - k * (k - 1) / 2 - k;
            for (int j = DN - 1; j >= k; --j) R[pk + j] = qp->H[k * DN + j] * W.d[k] * W.d[j];
        }
    }
    for (int q = 0; q < ns; ++q) {       /* slack columns: B (z rows), C (slack rows) */
        int node, c, row;
        real rate;
        const int on = slack_of(qp, q, &node, &c, &row, &rate);
        const int col = DN + q;
        for (int a = 0; a < DN; ++a)
            R[a * N - a * (a - 1) / 2 + col - a] =
                on ? phi2 * RTM(v_slack_z)(qp, node, c, a) * W.d[a] * W.d[col] : 0;
        for (int q2 = 0; q2 <= q; ++q2) {
            int node2, c2, row2;
            real rate2, v = 0;
            const int on2 = slack_of(qp, q2, &node2, &c2, &row2, &rate2), r = DN + q2;
            if (on && on2 && node2 == node)
                for (int i = 0; i < NY; ++i) v += RTM(d_LRe)[i * NY + c] * RTM(d_LRe)[i * NY + c2];
            v *= phi2;
            if (q2 == q && q < NTH) v *= 1 + (real)RTM_HUBER_RIDGE;   /* an outlier part's ridge */
            if (q2 == q && !(v > 0)) v = reg;
            R[r * N - r * (r - 1) / 2 + col - r] = v * W.d[r] * W.d[col];
        }
    }
    /* upper Cholesky factor of the packed matrix, in place (right-looking, rows contiguous) */
    for (int k = 0; k < N; ++k) {
        c_float *Rk = R + k * N - k * (k - 1) / 2;   /* row k from its diagonal */
        real dk = Rk[0];
        if (!(dk > 0)) return RTM_QP_FAILED;
        dk = RTM_SQRT(dk);
        Rk[0] = dk;
        for (int j = 1; j < N - k; ++j) Rk[j] /= dk;
        for (int i = k + 1; i < N; ++i) {
            c_float *Ri = R + i * N - i * (i - 1) / 2;
            rtm_axpy(Ri, Rk + (i - k), -Rk[i - k], N - i);
        }
    }
    fill_rows(qp, N);
    for (int q = 0; q < ns; ++q) {
        int node, c, row;
        real rate;
        (void)slack_of(qp, q, &node, &c, &row, &rate);
        W.f[DN + q] = gt[q] * W.d[DN + q];
        W.div[DN + q] = W.d[DN + q];    /* the bound row of t is 1 t */
        if (row >= 0 && RTM(d_daqp_gidx)[row] >= 0)
            W.A[RTM(d_daqp_gidx)[row] * N + DN + q] = W.d[DN + q];
    }
    for (int i = 0; i < N + DMG; ++i) {
        const int slack = i >= DN && i < N;
        const int r = crow(i, N);
        int s = 0, soft = 0;
        real rate = 0;
        W.bl[i] = -inf; W.bu[i] = inf;
        if (slack) {                     /* 0 <= t <= 0, soft */
            int node, c, row;
            const int q = i - DN;
            (void)slack_of(qp, q, &node, &c, &row, &rate);
            W.bl[i] = W.bu[i] = 0;
            soft = 1;
            if (yt0 && q < NTH && yt0[q] > 0) s = DAQP_ACTIVE;
            if (yt0 && q < NTH && yt0[q] < 0) s = DAQP_ACTIVE | DAQP_LOWER;
            if (start && q < NTH) s |= start[q];
        } else if (r >= 0) {
            row_bounds(qp, i, r, N);
            if (y0 && y0[r] > 0) s = DAQP_ACTIVE;
            if (y0 && y0[r] < 0) s = DAQP_ACTIVE | DAQP_LOWER;
#if RTM_SOFTEN
            soft = native && native_soft(r);
            rate = soft ? RTM(d_soft_w)[r] : 0;
#endif
            if (!soft && W.bl[i] == W.bu[i]) s = DAQP_ACTIVE | DAQP_IMMUTABLE;
        }
        if (soft) {                      /* in the units of the constraint: a bound is / div */
            const real sc = i < N ? W.div[i] : 1;
            s |= DAQP_SOFT;
            W.w[i] = rate * sc;
            W.rho[i] = 1 / (reg * sc * sc);
        } else {
            W.w[i] = W.rho[i] = 0;
        }
        W.sense[i] = s;
    }
    work.state = native ? W.state_soft : W.state_hard;
    work.rho_ls = work.rho_us = W.rho;
    work.w_ls = work.w_us = W.w;
#if RTM_SOFTEN
    work.settings = native ? &soft_settings : &settings;
#else
    work.settings = &settings;
#endif
    st = ldp_solve(qp, N, R, z, t, y, ys, iterations);
    if (native) W.state_soft = work.state; else W.state_hard = work.state;
    work.rho_ls = work.rho_us = work.w_ls = work.w_us = 0;
    return st;
}
#endif

#if NTH > 0
int RTM(daqp_solve_huber)(RTM(qp_t) *qp, const real *y0, const real *yt0, const int *start,
                          real *z, real *y, real *yt, real *t, int *iterations)
{
    return slacked_solve(qp, NTH, 0, y0, yt0, start, z, y, yt, t, iterations);
}
#endif

#if RTM_SOFTEN
int RTM(daqp_solve_soft)(RTM(qp_t) *qp, real *z, real *y, int *iterations, real *violation)
{
    real t[NTH + NT > 0 ? NTH + NT : 1], ys[NTH + NT > 0 ? NTH + NT : 1];
    const int st = slacked_solve(qp, NTH + NT, 1, 0, 0, 0, z, y, NTH > 0 ? ys : 0, t, iterations);
    if (st != RTM_QP_SOLVED && st != RTM_QP_SOLVED_INACCURATE) return st;
#if NTH > 0
    RTM(huber_softened)(t, ys);          /* the outlier parts and their duals (cold rows) */
#endif
    /* violation: the soft rows' distance to their bounds at z, and |t| of the V slacks */
    {
        real az[RTM_MBUF], sum = 0;
        for (int r = 0; r < RTM_M; ++r) az[r] = 0;
        for (int c = 0; c < DN; ++c)
            for (int p = RTM(d_A_p)[c]; p < RTM(d_A_p)[c + 1]; ++p)
                az[RTM(d_A_i)[p]] += rtm_a(qp, p, c) * z[c];
        for (int r = 0; r < RTM_M; ++r) {
            if (!native_soft(r)) continue;
            if (qp->l[r] - az[r] > 0) sum += qp->l[r] - az[r];
            if (az[r] - qp->u[r] > 0) sum += az[r] - qp->u[r];
        }
        for (int q = NTH; q < NTH + NT; ++q) sum += RTM_FABS(t[q]);
        *violation = sum;
    }
    return st;
}
#endif
#endif
