/*
 * rtm_huber.c -- the Huber measurement cost of Problem(v_huber=...) (rtmhempc/huber.py,
 * DAQPHuberCondenser): every output residual of the window splits into an inlier and an
 * outlier part, v = s + t; t are RTM_NTH = (Ne + 1) ny extra QP columns (outlier part q of
 * output q % ny at node q / ny) in Psi_E's residual, each with the DAQP soft bound
 * 0 <= t <= 0 at the L1 rate phi c_i, c_i = 2 Re_ii delta_i (the QP: rtm_daqp.c's slacked
 * solve). Here: the unconstrained shortcut's test (every part's pull within its rate), the
 * warm start of the outlier rows (their shifted duals, the sense DAQP starts them with: an
 * inlier with its slack fixed unless the dual reached the rate), the parts of the last
 * solution and their share of Psi_E. Each part's rate carries its Schweppe factor sqrt(1 - h_q)
 * (huber.leverage_scale; h_q its leverage in the least-squares QP, from the factor of H).
 */
#include <math.h>
#include "rtm_internal.h"

#if RTM_NTH > 0
#include "daqp.h"

#define NTH RTM_NTH

static struct {
    real y_prev[NTH];                    /* the outlier rows' duals of the last solve */
    real y0[NTH];                        /* ... shifted to this step's nodes */
    real guess[NTH];                     /* duals at the unconstrained minimiser */
    int have_guess;
    int start[NTH];                      /* DAQP sense bits the rows start with */
    real t[NTH];                         /* the outlier parts of the last solution */
    real scale[NTH];                     /* sqrt(1 - h_q) of this step's QP */
} H;

void RTM(huber_reset)(void)
{
    for (int q = 0; q < NTH; ++q) {
        H.y_prev[q] = H.y0[q] = H.t[q] = 0;
        H.scale[q] = 1;
    }
    H.have_guess = 0;
}

/* HuberCondenser.dual_shift: part (j, i) now takes the dual of (j - ne + 1 + ne_prev, i) */
void RTM(huber_shift)(int have_dual, int ne_prev, int ne)
{
    for (int j = 0; j <= NE; ++j) {
        const int jp = j - ne + 1 + ne_prev;
        const int from = have_dual && j <= ne && jp >= 0 && jp <= ne_prev;
        for (int i = 0; i < NY; ++i) H.y0[j * NY + i] = from ? H.y_prev[jp * NY + i] : 0;
    }
    for (int q = 0; q < NTH; ++q) H.scale[q] = 1;   /* until huber_leverage of this QP */
    H.have_guess = 0;
}

static int part_on(const RTM(qp_t) *qp, int q)
{
    return q / NY <= qp->ne && qp->mask[q];
}

/* The objective's gradient in part q at (z, t = 0): 2 phi E_q' (JE z - rE) (0 when off) */
static real gradient(const RTM(qp_t) *qp, int q, const real *z)
{
    const int node = q / NY, c = q % NY;
    real s = 0;
    if (!part_on(qp, q)) return 0;
    for (int col = 0; col < NZ; ++col) s += RTM(v_slack_z)(qp, node, c, col) * z[col];
    return (real)(2 * RTM_PHI) * (s - RTM(v_slack_r)(qp, node, c));
}

/* The QP's L1 rate of part q this step */
real RTM(huber_rate)(int q)
{
    return RTM(d_hub_rate)[q % NY] * H.scale[q];
}

/* huber.leverage_scale from U (H = U'U, rows of NZ in qp->H's upper triangle): per part,
 * h_q = 2 phi |U^-T V_q|^2 / |E_q|^2 with V_q = JE' E_q (rtm_v_slack_z), E_q = LRe[:, q % NY] */
void RTM(huber_leverage)(const RTM(qp_t) *qp)
{
    real w[NZ];
    for (int q = 0; q < NTH; ++q) {
        const int node = q / NY, c = q % NY;
        real n2 = 0, h = 0, r;
        H.scale[q] = 1;
        if (!part_on(qp, q)) continue;
        for (int i = 0; i < NY; ++i) n2 += RTM(d_LRe)[i * NY + c] * RTM(d_LRe)[i * NY + c];
        if (!(n2 > 0)) continue;
        for (int col = 0; col < NZ; ++col) w[col] = RTM(v_slack_z)(qp, node, c, col);
        for (int k = 0; k < NZ; ++k) {   /* U' w = V_q */
            const real *Uk = qp->H + k * NZ;
            w[k] /= Uk[k];
            for (int j = k + 1; j < NZ; ++j) w[j] -= Uk[j] * w[k];
            h += w[k] * w[k];
        }
        r = 1 - (real)(2 * RTM_PHI) * h / n2;
        r = r < (real)RTM_LEVERAGE_FLOOR ? (real)RTM_LEVERAGE_FLOOR : (r > 1 ? 1 : r);
        H.scale[q] = RTM_SQRT(r);        /* NaN h: the floor (a comparison false) */
    }
}

int RTM(huber_inliers)(const RTM(qp_t) *qp, const real *z, int feasible)
{
    real g[NTH];
    for (int q = 0; q < NTH; ++q) {
        g[q] = gradient(qp, q, z);
        if (!(RTM_FABS(g[q]) <= RTM(huber_rate)(q))) return 0;   /* also NaN */
    }
    if (feasible) {                      /* the Huber QP's solution with t = 0 */
        for (int q = 0; q < NTH; ++q) H.t[q] = H.y_prev[q] = 0;
    } else {                             /* a hard row active: these duals start DAQP */
        for (int q = 0; q < NTH; ++q) H.guess[q] = -g[q];
        H.have_guess = 1;
    }
    return 1;
}

/* qp.DAQPBackend._fixed_start: the dual guess, else the warm dual, else the one the gradient
 * at the nominal (zbar, t = 0) implies */
static void start_bits(const RTM(qp_t) *qp)
{
    for (int q = 0; q < NTH; ++q) {
        real yc = H.have_guess ? H.guess[q] : H.y0[q];
        int s = DAQP_ACTIVE;
        if (!H.have_guess && yc == 0) yc = -gradient(qp, q, qp->zbar);
        if (RTM_FABS(yc) < RTM(huber_rate)(q)) s |= DAQP_SLACK_FIXED;
        if (yc < 0) s |= DAQP_LOWER;
        H.start[q] = s;
    }
}

int RTM(huber_solve)(RTM(qp_t) *qp, const real *y0, real *z, real *y, int *iterations)
{
    real yt[NTH];
    int st;
    start_bits(qp);
    st = RTM(daqp_solve_huber)(qp, y0, H.y0, H.start, z, y, yt, H.t, iterations);
    if (st == RTM_QP_SOLVED || st == RTM_QP_SOLVED_INACCURATE)
        for (int q = 0; q < NTH; ++q) H.y_prev[q] = yt[q];
    return st;
}

void RTM(huber_softened)(const real *t, const real *yt)
{
    for (int q = 0; q < NTH; ++q) {
        H.t[q] = t[q];
        H.y_prev[q] = yt[q];
    }
}

/* HuberQP.costs: Psi_E of the split, |e + LRe t|^2 - |e|^2 + c'|t| over the least-squares
 * Psi_E, per node (e = LRe (C M z - rho), the output residual rows; off parts: no coupling) */
void RTM(huber_costs)(const RTM(qp_t) *qp, const real *z, real *psi)
{
    real add = 0;
    for (int q = 0; q < NTH; ++q) {
        add += RTM(d_hub_cost)[q % NY] * H.scale[q] * RTM_FABS(H.t[q]);
        if (!part_on(qp, q) || H.t[q] == 0) continue;
        add += H.t[q] * gradient(qp, q, z) / (real)RTM_PHI;          /* 2 e' LRe t */
        for (int q2 = q - q % NY; q2 < q - q % NY + NY; ++q2) {      /* t' Re t, same node */
            real v = 0;
            if (!part_on(qp, q2)) continue;
            for (int i = 0; i < NY; ++i)
                v += RTM(d_LRe)[i * NY + q % NY] * RTM(d_LRe)[i * NY + q2 % NY];
            add += H.t[q] * v * H.t[q2];
        }
    }
    psi[0] += add;
}
#else
void RTM(huber_reset)(void) {}
#endif
