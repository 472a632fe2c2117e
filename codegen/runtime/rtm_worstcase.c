/*
 * rtm_worstcase.c -- the max over the future disturbances in C (disturbance="worst_case";
 * RTM_WORST_CASE 1): WorstCaseCondenser.build of rtmhempc/worstcase.py, in closed form
 * without a W box, as the dualised QP with one (RTM_WC_BOX, see its build below).
 *
 * On the control window the states are affine in w_0..w_{Nc-1}: x_i = M_i z + m_i + Gam_i w
 * (x_{i+1} = A_i x_i + B_i u_i + w_i, A_i the control stages' Jacobians kept by the
 * condensing in qp->SA). With G the w-columns of the weighted control rows (LQc Gam_i, LS Gam_Nc)
 *
 *     H_w = Qwc_blk - G'G,   E = G' JC,   e0 = G' rC        (only the state rows of JC count)
 *
 * the inner max is strictly concave iff H_w > 0, checked every step as Cholesky of
 * H_w - tau I (tau = CONCAVITY_TOL * max(1, |eig(Qwc)|), Python's eigenvalue test). Then, with
 * H_w = R R', F = R^-1 E and f0 = R^-1 e0 (c = 1 - phi; x_ref: the run-time reference RTM(ref_x)):
 *
 *     H += 2c F'F,   g -= 2c F' f0,   w*(z) = R^-T (F z - f0).
 *
 * (closed form). A step that loses concavity keeps H and g (w = 0) and reports
 * RTM_FAULT_WORST_CASE_NONCONCAVE. Static storage only; no allocation, no recursion.
 */
#include <math.h>
#include "rtm_internal.h"

#if RTM_WORST_CASE
#define NW RTM_NW
#ifndef RTM_NZB
#define RTM_NZB RTM_NZ                /* closed form: the QP keeps its size */
#endif
#define NZB RTM_NZB

static struct {
    real Gam[(NC + 1) * NX * NW];  /* d x_i / d w of the control nodes, node-major */
    real G[(NC + 1) * NX * NW];    /* weighted rows, node-major: row (i, a) */
    real R[NW * NW];               /* lower Cholesky factor of H_w */
    real F[NW * NZ];               /* R^-1 E */
    real f0[NW];                   /* R^-1 e0 */
    real w[NW];                    /* worst case of the last step (accessor) */
    int active;                    /* the maximiser is in this step's QP */
#if RTM_WC_BOX
    real last[NW];                 /* w of the last solved dual QP (its warm start) */
#endif
    int have_last;
} W;

/* L_i of control node i (0..Nc): LQc, LS at the terminal node */
static const real *weight_sqrt(int i) { return i < NC ? RTM(d_LQc) : RTM(d_LS); }

/* Gam, G = L Gam, H_w = Qwc_blk - G'G of this step; 1 when H_w - tau I > 0 (W.R its factor) */
static int linearised(const RTM(qp_t) *qp, real *Hw)
{
    real *Gam = W.Gam;
    /* Gam_0 = 0, Gam_{i+1} = A_i Gam_i + [G at w_i] (qp->SA from stage ne, column-major; G = I
     * without Problem(G=...), NWS = NX noise components per stage) */
    for (int i = 0; i < NX * NW; ++i) Gam[i] = 0;
    for (int i = 0; i < NC; ++i) {
        const real *A = &qp->SA[(qp->ne + i) * NX * NX];
        const real *Gi = &Gam[i * NX * NW];
        real *Gn = &Gam[(i + 1) * NX * NW];
        for (int a = 0; a < NX; ++a)
            for (int col = 0; col < NW; ++col) {
                real s = 0;
                if (col < i * NWS)
                    for (int k = 0; k < NX; ++k) s += A[a + k * NX] * Gi[k * NW + col];
#if RTM_HAS_G
                if (col >= i * NWS && col < (i + 1) * NWS) s += RTM(d_G)[a * NWS + col - i * NWS];
                Gn[a * NW + col] = s;
#else
                Gn[a * NW + col] = s + (col == i * NX + a ? 1 : 0);
#endif
            }
    }
    for (int i = 0; i <= NC; ++i) {                /* G_i = L_i Gam_i */
        const real *L = weight_sqrt(i);
        for (int a = 0; a < NX; ++a)
            for (int col = 0; col < NW; ++col) {
                real s = 0;
                for (int k = 0; k < NX; ++k) s += L[a * NX + k] * Gam[(i * NX + k) * NW + col];
                W.G[(i * NX + a) * NW + col] = s;
            }
    }
    for (int p = 0; p < NW; ++p)                   /* H_w = Qwc_blk - G'G */
        for (int q = 0; q <= p; ++q) {
            real s = 0;
            for (int r = 0; r < (NC + 1) * NX; ++r) s += W.G[r * NW + p] * W.G[r * NW + q];
            if (p / NWS == q / NWS) s = RTM(d_Qwc)[(p % NWS) * NWS + q % NWS] - s;
            else s = -s;
            Hw[p * NW + q] = Hw[q * NW + p] = s;
        }
    return rtm_chol(Hw, (real)RTM_WC_TAU, W.R, NW);
}

/* E = G' JC = sum_i G_i' L_i M_{ne+i} (into W.F, nw x NZB of stride NZ) and
 * e0 = G' rC = sum_i G_i' L_i (x_ref_i - m_{ne+i}) (into W.f0) */
static void coupling(const RTM(qp_t) *qp)
{
    const int ne = qp->ne;
    for (int i = 0; i < NW * NZ; ++i) W.F[i] = 0;
    for (int i = 0; i < NW; ++i) W.f0[i] = 0;
    for (int i = 0; i <= NC; ++i) {
        const real *L = weight_sqrt(i);
        const int n = ne + i;
        for (int a = 0; a < NX; ++a) {
            real Jrow[NZB], r = 0;
            for (int col = 0; col < NZB; ++col) Jrow[col] = 0;
            for (int k = 0; k < NX; ++k) {
                const real lk = L[a * NX + k];
                if (lk == 0) continue;
                for (int col = 0; col < NZB; ++col) Jrow[col] += lk * qp->M[(n * NX + k) * NZ + col];
                r += lk * (RTM(ref_x)[i * NX + k] - qp->m[n * NX + k]);
            }
            for (int p = 0; p < i * NWS; ++p) {   /* G_i is zero beyond w_{i-1} */
                const real gp = W.G[(i * NX + a) * NW + p];
                if (gp == 0) continue;
                for (int col = 0; col < NZB; ++col) W.F[p * NZ + col] += gp * Jrow[col];
                W.f0[p] += gp * r;
            }
        }
    }
}

#if RTM_USES_OSQP                          /* (DAQP reads H itself) */
/* triu(H) in CSC order over the pattern's columns (the dense block first: a prefix of the
 * full triangle) */
static void refresh_Px(RTM(qp_t) *qp, int ncol)
{
    for (int col = 0, p = 0; col < ncol; ++col)
        for (int a = 0; a <= col; ++a) qp->Px[p++] = qp->H[a * NZ + col];
}
#endif

#if RTM_WC_BOX
/* WorstCaseCondenser.build with a W box: the dual QP in (z, w, lam+, lam-). With the
 * maximiser (c = 1 - phi > 0, concave): H_ww = 2c H_w, g_lam+ = c wup, g_lam- = -c wlo,
 * stationarity rows H_w w - E z + lam+/2 - lam-/2 = -e0, lam >= 0; without it w = 0, lam = 0
 * (H_ww = I, rows w = 0). The W box rows have constant data. */
int RTM(worst_case_build)(RTM(qp_t) *qp)
{
    real Hw[NW * NW];
    const real c = (real)(1 - RTM_PHI);
    const int concave = linearised(qp, Hw);
    const int active = concave && RTM_PHI < 1;
    const real inf = (real)RTM_INF;

    W.active = active;
    if (active) coupling(qp);
    for (int p = 0; p < NW; ++p)
        for (int q = p; q < NW; ++q)
            qp->H[(RTM_WC_IW + p) * NZ + RTM_WC_IW + q] = active ? 2 * c * Hw[p * NW + q]
                                                                 : (real)(p == q ? 1 : 0);
    for (int j = 0; j < RTM_WC_NPL; ++j)
        qp->g[RTM_WC_ILP + j] = active ? c * RTM(d_wc_up)[RTM(d_wc_ip)[j]] : 0;
    for (int j = 0; j < RTM_WC_NMI; ++j)
        qp->g[RTM_WC_ILM + j] = active ? -c * RTM(d_wc_lo)[RTM(d_wc_im)[j]] : 0;
    for (int p = 0; p < NW; ++p)
        qp->l[RTM_WC_REQ + p] = qp->u[RTM_WC_REQ + p] = active ? -W.f0[p] : 0;
    for (int j = 0; j < RTM_WC_NPL + RTM_WC_NMI; ++j) {
        qp->l[RTM_WC_RLAM + j] = 0;
        qp->u[RTM_WC_RLAM + j] = active ? inf : 0;
    }
    for (int col = 0; col < NZ; ++col)             /* values of the stationarity rows */
        for (int p = RTM(d_A_p)[col]; p < RTM(d_A_p)[col + 1]; ++p) {
            const int r = RTM(d_A_i)[p];
            int pr;
            real v;
            if (RTM(d_row_kind)[r] != RTM_ROW_WC_EQ) continue;
            pr = r - RTM_WC_REQ;
            if (col < NZB) v = active ? -W.F[pr * NZ + col] : 0;
            else if (col < RTM_WC_ILP)
                v = active ? Hw[pr * NW + col - RTM_WC_IW] : (real)(pr == col - RTM_WC_IW);
            else if (col < RTM_WC_ILM) v = active ? (real)0.5 : 0;
            else v = active ? (real)-0.5 : 0;
            qp->Ax[p] = v;
        }
    /* primal warm start of w: the last maximiser shifted by one stage (warm_primal) */
    for (int p = 0; p < NW; ++p)
        qp->zbar[RTM_WC_IW + p] = W.have_last && p + NWS < NW ? W.last[p + NWS] : 0;
    refresh_Px(qp, RTM_WC_ILP);
    return concave ? 0 : RTM_FAULT_WORST_CASE_NONCONCAVE;
}
#else
/* x := R^-1 x (forward) for a column x of stride ld */
static void forward(const real *R, real *x, int ld)
{
    for (int i = 0; i < NW; ++i) {
        real s = x[i * ld];
        for (int k = 0; k < i; ++k) s -= R[i * NW + k] * x[k * ld];
        x[i * ld] = s / R[i * NW + i];
    }
}

int RTM(worst_case_build)(RTM(qp_t) *qp)
{
    real Hw[NW * NW];
    const real c2 = (real)(2 * (1 - RTM_PHI));

    W.active = 0;
    if (!linearised(qp, Hw)) return RTM_FAULT_WORST_CASE_NONCONCAVE;
    if (!(RTM_PHI < 1)) return 0;
    if (!rtm_chol(Hw, 0, W.R, NW)) return RTM_FAULT_WORST_CASE_NONCONCAVE;
    coupling(qp);
    for (int col = 0; col < NZ; ++col) forward(W.R, &W.F[col], NZ);
    forward(W.R, W.f0, 1);
    for (int p = 0; p < NW; ++p) {                 /* H += 2c F'F (upper), g -= 2c F' f0 */
        const real *Fp = &W.F[p * NZ];
        for (int a = 0; a < NZ; ++a) qp->g[a] -= c2 * W.f0[p] * Fp[a];
        for (int a = 0; a < NZ; ++a)
            if (Fp[a] != 0)
                for (int b = a; b < NZ; ++b) qp->H[a * NZ + b] += c2 * Fp[a] * Fp[b];
    }
#if RTM_USES_OSQP
    refresh_Px(qp, NZ);
#endif
    W.active = 1;
    return 0;
}
#endif

/* w*(z): the closed form R^-T (F z - f0), or the dual QP's w clipped to the box */
static void maximiser(const real *z, real *w)
{
#if RTM_WC_BOX
    for (int p = 0; p < NW; ++p) {
        const real v = z[RTM_WC_IW + p];
        w[p] = v < RTM(d_wc_lo)[p] ? RTM(d_wc_lo)[p] : (v > RTM(d_wc_up)[p] ? RTM(d_wc_up)[p] : v);
        W.last[p] = v;
    }
    W.have_last = 1;
#else
    for (int p = 0; p < NW; ++p) {
        real s = -W.f0[p];
        for (int col = 0; col < NZ; ++col) s += W.F[p * NZ + col] * z[col];
        w[p] = s;
    }
    for (int i = NW - 1; i >= 0; --i) {            /* w := R^-T w */
        real s = w[i];
        for (int k = i + 1; k < NW; ++k) s -= W.R[k * NW + i] * w[k];
        w[i] = s / W.R[i * NW + i];
    }
#endif
}

void RTM(worst_case_finish)(const RTM(qp_t) *qp, const real *z, const real *X, int solved,
                            int report, real *psi)
{
    real w[NW];
    for (int p = 0; p < NW; ++p) w[p] = 0;
    if (solved && W.active) {
        maximiser(z, w);
        /* Psi_C = |eC + G w|^2 - w' Qwc_blk w (WorstCaseQP.costs): the state rows change */
        {
            real d = 0;
            for (int i = 0; i <= NC; ++i) {
                const real *L = weight_sqrt(i);
                for (int a = 0; a < NX; ++a) {
                    real e = 0;
                    real gw = 0;
                    for (int p = 0; p < NW; ++p) gw += W.G[(i * NX + a) * NW + p] * w[p];
                    for (int k = 0; k < NX; ++k)
                        e += L[a * NX + k] * (X[(qp->ne + i) * NX + k] - RTM(ref_x)[i * NX + k]);
                    d += (2 * e + gw) * gw;
                }
            }
            for (int j = 0; j < NC; ++j)
                for (int a = 0; a < NWS; ++a)
                    for (int b = 0; b < NWS; ++b)
                        d -= w[j * NWS + a] * RTM(d_Qwc)[a * NWS + b] * w[j * NWS + b];
            psi[1] += d;
        }
    }
    for (int p = 0; p < NW; ++p) W.w[p] = report ? w[p] : 0;
}

void RTM(worst_case_init)(void) { W.have_last = 0; }

const real *RTM(worst_case_w)(void) { return W.w; }

#else   /* disturbance="none": no maximiser */

static const real zeros[RTM_NC * RTM_NX > 0 ? RTM_NC * RTM_NX : 1];
const real *RTM(worst_case_w)(void) { return zeros; }
void RTM(worst_case_init)(void) {}

#endif
