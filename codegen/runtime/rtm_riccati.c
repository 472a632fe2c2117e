/*
 * rtm_riccati.c -- the structured path (qp_solver="riccati"): the window's LTV QP kept as a
 * multistage QP and solved by the Riccati recursion (rtmhempc/stages.py, rtmhempc/riccati.py).
 *
 * Stages n = 0..N (N = ne + Nc): state x_n (nx, plus u_{i-1} at the control nodes whose stage
 * holds it, inside an input block, or rates it, stages.StageCondenser.carries), input q_n (w_n,
 * NWS components entering through G, in the estimation window; u_i at a block's first control
 * stage; none inside a block and at the last node; a softened V row adds its slack t to its
 * node's input), dynamics x_{n+1} = A_n x_n + B_n q_n + b_n from the condenser's linearisation along
 * the nominal (one CasADi call per stage, as rtm_condense.c), stage costs from the residual
 * blocks, and the QP's rows as sides G z - h >= 0 of their stage (the row tables of the dense
 * pattern, read per step). The solve: the unconstrained Riccati pass, which is the solution when
 * it meets every side; else a Mehrotra predictor-corrector interior point whose Newton step is
 * one Riccati recursion on H + G' D G (the sides' slacks and multipliers, and a soft side's
 * slack, eliminated per side), with the fixed cap RTM_RC_ITER (RTM_RC_SOFT_ITER softened).
 * The dynamics [B_n A_n] are kept by columns without their exact zeros (G's selection, the
 * carried inputs' identities, the plant's structural zeros), so the recursion's products cost
 * their nonzeros (factor_stage). Every array is static and sized by the stage count: memory
 * O(N (nx + nq)^2). No allocation, no recursion.
 */
#include <math.h>
#include "rtm_internal.h"

#if RTM_QP_RICCATI

#define NXM RTM_RC_NXM                     /* largest stage state */
#define NQM RTM_RC_NQM                     /* largest stage input (softened V slacks included) */
#define NW (NXM + NQM)
#define NST (NE + NC + 1)
#define SBUF RTM_RC_SBUF                   /* sides of the softened QP (the most) */
#define NV RTM_RC_NV                       /* V rows per output node */
#define GRM RTM_RC_GRM                     /* the Gram matrices' largest side */
/* nonzeros of a stage's [B A]: the plant's A and B (or G), the carried inputs' identity */
#define NNZM RTM_RC_NNZ
#define NQP (NXM * (NXM + 1) / 2)          /* a packed lower triangle of NXM */
#define QL(a, b) ((a) * ((a) + 1) / 2 + (b))   /* its entry (a, b), b <= a */

#if NXM < 256
typedef unsigned char rc_idx;              /* row index of [B A] */
#else
typedef int16_t rc_idx;
#endif

typedef struct {                          /* one side: G row (sparse part + C_j row) and h */
    short n;                               /* stage */
    short c1, c2;                          /* columns of [x_n; q_n] (-1: none) */
    short v;                               /* C row (node * NY + comp) times av (-1: none) */
    real a1, a2;
    real av;
    real h;
    real rate;                             /* L1 rate of a soft side, < 0: hard */
} side_t;

static struct {
    int ne, N, soft, infeasible;
    int nx[NST], nq[NST], nq0[NST], toff[NST];
    real prior[NX], u_prev[NU];
    /* linearisation (rtm_condense.c's outputs) */
    real C[(NE + 1) * NY * NX], rv[(NE + 1) * NY];
    unsigned char mask[(NE + 1) * NY];
    /* the multistage QP */
    real Q[NST][NQP], S[NST][NQM * NXM], R[NST][NQM * NQM], q[NST][NXM], r[NST][NQM];
    int16_t cp[NST][NW + 1];               /* [B A] by columns (ab_mul) */
    rc_idx ci[NST][NNZM];
    real cv[NST][NNZM], b[NST][NXM];
    real x0[NX];
    real reg;
    int ns;
    side_t sd[SBUF];
    /* the Newton system's matrices and its Riccati factorisation */
    real qt[NST][NXM], rt[NST][NQM];       /* the Newton system's linear terms (its Hessian
                                              H_n + G_n' D G_n is formed in the recursion) */
    int soff[NST + 1], sord[SBUF];         /* the sides of stage n: sord[soff[n] .. soff[n+1]) */
    real bt[NST][NXM];
    real P[NST][NXM * NXM], p[NST][NXM], k[NST][NQM];
    real K[NST][NXM * NQM];                /* Y = S^' L^-T of the pivots, nx x nq */
    real H[NW * NW], Ut[NW * NXM], U[NXM * NW];   /* one stage's factorisation (factor_stage) */
    real gram[6][GRM * GRM];               /* L'L of the weights' square roots (grams()) */
    int gram_ready;
    real Lr[NST][NQM * NQM], Li[NST][NQM], L0[NXM * NXM];   /* the pivots' Cholesky factors
                                                 and their inverse diagonals (kept for the
                                                 corrector's solve: one factorisation per step) */
    /* iterates and steps */
    real x[NST][NXM], u[NST][NQM], nu[NST][NXM];
    real dx[NST][NXM], du[NST][NQM], dnu[NST][NXM];
    real gx[NST][NXM], gu[NST][NQM];      /* dual residuals */
    real s1[SBUF], l1[SBUF], s2[SBUF], l2[SBUF], sig[SBUF];
    real ds1[SBUF], dl1[SBUF], ds2[SBUF], dl2[SBUF], dsig[SBUF];
    real rp1[SBUF], rp2[SBUF], rds[SBUF], rc1[SBUF], rc2[SBUF], Dh[SBUF];
} W;

/* control stage i starts an input block (has a free input) */
static int block_start(int i)
{
#if RTM_BLOCKED
    return RTM_USTART(RTM_UBLK(i)) == i;
#else
    (void)i;
    return 1;
#endif
}

/* control node i carries u_{i-1} in its state (stages.StageCondenser.carries) */
static int carries(int i)
{
    return i > 0 && i < NC && (RTM_RC_RATE || !block_start(i));
}

/* ---- small dense kernels (row-major, leading dimension given) ---- */

/* rtm_dot and rtm_axpy (unrolled by four) with the remainder as at most three guarded steps:
 * arm-none-eabi-gcc -O2 flags the remainder loop of the inlined kernels on the 12-state plants'
 * workspace with a false -Waggressive-loop-optimizations (an error under -Werror) */
static inline real dotv(const real *restrict a, const real *restrict b, int n)
{
    real s0 = 0, s1 = 0, s2 = 0, s3 = 0;
    int k = 0;
    for (; k + 4 <= n; k += 4) {
        s0 += a[k] * b[k];
        s1 += a[k + 1] * b[k + 1];
        s2 += a[k + 2] * b[k + 2];
        s3 += a[k + 3] * b[k + 3];
    }
    if (k < n) {
        s0 += a[k] * b[k];
        if (k + 1 < n) {
            s1 += a[k + 1] * b[k + 1];
            if (k + 2 < n) s2 += a[k + 2] * b[k + 2];
        }
    }
    return (s0 + s1) + (s2 + s3);
}

/* a plain dot for the inputs' short vectors (n <= NQM) */
static inline real dots(const real *a, const real *b, int n)
{
    real s = 0;
    for (int k = 0; k < n; ++k) s += a[k] * b[k];
    return s;
}

static inline void axpy(real *restrict y, const real *restrict x, real alpha, int n)
{
    int k = 0;
    for (; k + 4 <= n; k += 4) {
        y[k] += alpha * x[k];
        y[k + 1] += alpha * x[k + 1];
        y[k + 2] += alpha * x[k + 2];
        y[k + 3] += alpha * x[k + 3];
    }
    if (k < n) {
        y[k] += alpha * x[k];
        if (k + 1 < n) {
            y[k + 1] += alpha * x[k + 1];
            if (k + 2 < n) y[k + 2] += alpha * x[k + 2];
        }
    }
}

/* y (m) = M (m x n, ld) x */
static void matvec(const real *M, int ld, const real *x, real *y, int m, int n)
{
    for (int i = 0; i < m; ++i) y[i] = dotv(M + i * ld, x, n);
}

/* y (n) += M' x, M m x n (ld) */
static void matvec_t_add(const real *M, int ld, const real *x, real *y, int m, int n)
{
    for (int i = 0; i < m; ++i) axpy(y, M + i * ld, x[i], n);
}

/* Lower Cholesky factor of the n x n M (ld) into L (n x n contiguous); 0 if not definite */
static int chol(const real *M, int ld, real *L, int n)
{
    real tmp[NXM * NXM];
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) tmp[i * n + j] = M[i * ld + j];
    return rtm_chol(tmp, 0, L, n);
}

/* x = M^-1 x with M = L L' (L n x n contiguous) */
static void chol_solve(const real *L, real *x, int n)
{
    for (int i = 0; i < n; ++i) x[i] = (x[i] - dotv(L + i * n, x, i)) / L[i * n + i];
    for (int i = n - 1; i >= 0; --i) {
        real s = x[i];
        for (int j = i + 1; j < n; ++j) s -= L[j * n + i] * x[j];
        x[i] = s / L[i * n + i];
    }
}

/* ---- the stage dynamics [B_n A_n] by columns (the nq0 columns of q without the softened V
 * slacks, which enter no dynamics, then x's), exact zeros dropped: the noise channels, the
 * carried inputs' identities and the plant's structural zeros cost nothing in the recursion;
 * built once per step by linearise() ---- */

/* y += [B_n A_n] [q; x] */
static void ab_mul(int n, const real *q, const real *x, real *y)
{
    const int nq = W.nq0[n], nw = nq + W.nx[n];
    const int16_t *cp = W.cp[n];
    const rc_idx *ci = W.ci[n];
    const real *cv = W.cv[n];
    for (int j = 0; j < nw; ++j) {
        const real z = j < nq ? q[j] : x[j - nq];
        for (int p = cp[j]; p < cp[j + 1]; ++p) y[ci[p]] += cv[p] * z;
    }
}

/* gq += B_n' c, gx += A_n' c */
static void ab_tmul(int n, const real *c, real *gq, real *gx)
{
    const int nq = W.nq0[n], nw = nq + W.nx[n];
    const int16_t *cp = W.cp[n];
    const rc_idx *ci = W.ci[n];
    const real *cv = W.cv[n];
    for (int j = 0; j < nw; ++j) {
        real s = 0;
        for (int p = cp[j]; p < cp[j + 1]; ++p) s += cv[p] * c[ci[p]];
        if (j < nq) gq[j] += s; else gx[j - nq] += s;
    }
}

static void side_outer(const side_t *s, real w, real *H);

/* ---- the Riccati factorisation of stage n: H = [R S; S' Q] (+ G' D G of its sides) +
 * [B A]' P_{n+1} [B A], lower triangle in the order [q; x]; its first nq columns factored
 * (L of the pivot R^, Y = S^' L^-T below it) and the Schur complement P_n = Q^ - Y Y'. Costs
 * nnz([B A]) (nx_{n+1} + (nq + nx) / 2) for H and nq (nq + nx)^2 / 2 for the factor; 0 when the
 * pivot is not positive definite or P_n not finite ---- */
static int factor_stage(int n, int with_sides)
{
    real *H = W.H, *Ut = W.Ut, *U = W.U;
    const int nx = W.nx[n], nq = W.nq[n], nw = nx + nq;
    real *P = W.P[n];
    for (int i = 0; i < nq; ++i)
        for (int j = 0; j <= i; ++j) H[i * NW + j] = W.R[n][i * NQM + j];
    for (int a = 0; a < nx; ++a) {
        real *h = H + (nq + a) * NW;
        for (int i = 0; i < nq; ++i) h[i] = W.S[n][i * NXM + a];
        for (int b = 0; b <= a; ++b) h[nq + b] = W.Q[n][QL(a, b)];
    }
    if (with_sides)
        for (int t = W.soff[n]; t < W.soff[n + 1]; ++t)
            side_outer(&W.sd[W.sord[t]], W.Dh[W.sord[t]], H);
    if (n < W.N) {                         /* + [B A]' P1 [B A]: Ut = (P1 [B A])' first */
        const int nx1 = W.nx[n + 1];
        const int16_t *cp = W.cp[n];
    const rc_idx *ci = W.ci[n];
        const real *cv = W.cv[n], *P1 = W.P[n + 1];
        const int nc = W.nq0[n] + nx, sh = nq - W.nq0[n];   /* column j is H's row j (+ sh
                                                                 past the slacks' rows) */
        for (int j = W.nq0[n]; j < nq; ++j)   /* the slacks' columns enter no dynamics */
            for (int i = 0; i < nx1; ++i) U[i * NW + j] = 0;
        for (int j = 0; j < nc; ++j) {
            real *u = Ut + j * NXM;
            const int hj = j < W.nq0[n] ? j : j + sh;
            for (int i = 0; i < nx1; ++i) u[i] = 0;
            for (int p = cp[j]; p < cp[j + 1]; ++p) axpy(u, P1 + ci[p] * NXM, cv[p], nx1);
            for (int i = 0; i < nx1; ++i) U[i * NW + hj] = u[i];   /* U = P1 [B A] by rows:
                                                                     the products below run
                                                                     contiguous */
        }
        for (int k = 0; k < nc; ++k) {     /* H[k][0..k] += [B A]_k' U[:, 0..k] */
            const int hk = k < W.nq0[n] ? k : k + sh;
            for (int p = cp[k]; p < cp[k + 1]; ++p) axpy(H + hk * NW, U + ci[p] * NW, cv[p], hk + 1);
        }
    }
    for (int k = 0; k < nw; ++k) {         /* Cholesky of the first nq columns, by rows */
        real *hk = H + k * NW;
        const int lim = k < nq ? k : nq;
        for (int l = 0; l < lim; ++l) hk[l] = (hk[l] - dotv(hk, H + l * NW, l)) * W.Li[n][l];
        if (k < nq) {
            const real d = hk[k] - dotv(hk, hk, k);
            if (!(d > 0)) return 0;
            hk[k] = RTM_SQRT(d);
            W.Li[n][k] = 1 / hk[k];
        }
    }
    for (int i = 0; i < nq; ++i)
        for (int j = 0; j <= i; ++j) W.Lr[n][i * NQM + j] = H[i * NW + j];
    {
        real acc = 0;                      /* NaN or inf if an entry of P is */
        for (int a = 0; a < nx; ++a) {     /* Y and P = Q^ - Y Y' (symmetric) */
            const real *ha = H + (nq + a) * NW;
            for (int i = 0; i < nq; ++i) W.K[n][a * NQM + i] = ha[i];
            for (int b = 0; b <= a; ++b) {
                const real v = ha[nq + b] - dots(ha, H + (nq + b) * NW, nq);
                acc += 0 * v;
                P[a * NXM + b] = v;    /* two statements: one element when NXM = 1 */
                P[b * NXM + a] = v;
            }
        }
        return isfinite(acc);
    }
}

/* v = L^-1 v, L the stage's pivot factor */
static void lsolve(int n, real *v)
{
    const int nq = W.nq[n];
    for (int i = 0; i < nq; ++i) v[i] = (v[i] - dots(W.Lr[n] + i * NQM, v, i)) * W.Li[n][i];
}

/* v = L^-T v */
static void ltsolve(int n, real *v)
{
    const int nq = W.nq[n];
    for (int i = nq - 1; i >= 0; --i) {
        real s = v[i];
        for (int j = i + 1; j < nq; ++j) s -= W.Lr[n][j * NQM + i] * v[j];
        v[i] = s * W.Li[n][i];
    }
}

static void forward(real (*x)[NXM], real (*u)[NQM], real (*nu)[NXM], const real *x0);

/* ---- the vector part of the recursion on the kept factorisation: linear terms qt, rt and
 * offsets bt; k_n = L^-1 r^ and p_n = q^ - Y k_n with [r^; q^] = [rt; qt] + [B A]' (P1 bt +
 * p1); then the forward pass; 0 if not finite ---- */
static int lq_vector(real (*x)[NXM], real (*u)[NQM], real (*nu)[NXM], const real *x0)
{
    real c[NXM], qh[NXM], rh[NQM];
    for (int n = W.N; n >= 0; --n) {
        const int nx = W.nx[n], nq = W.nq[n];
        for (int i = 0; i < nx; ++i) qh[i] = W.qt[n][i];
        for (int i = 0; i < nq; ++i) rh[i] = W.rt[n][i];
        if (n < W.N) {
            const int nx1 = W.nx[n + 1];
            for (int i = 0; i < nx1; ++i) c[i] = dotv(W.P[n + 1] + i * NXM, W.bt[n], nx1) + W.p[n + 1][i];
            ab_tmul(n, c, rh, qh);
        }
        lsolve(n, rh);
        for (int i = 0; i < nq; ++i) W.k[n][i] = rh[i];
        for (int a = 0; a < nx; ++a) {
            const real v = qh[a] - dots(W.K[n] + a * NQM, rh, nq);
            if (!isfinite(v)) return 0;
            W.p[n][a] = v;
        }
    }
    forward(x, u, nu, x0);
    return 1;
}

/* ---- the equality-constrained LQ problem (riccati.lq_solve) on the stage Hessians (plus
 * G' D G of the sides when with_sides), qt, rt and the offsets bt: x, u, nu; x0 given (pin) or
 * free. 0 when a pivot is not positive definite or not finite ---- */
static int lq_solve(real (*x)[NXM], real (*u)[NQM], real (*nu)[NXM], const real *x0,
                    int with_sides)
{
    for (int n = W.N; n >= 0; --n)
        if (!factor_stage(n, with_sides)) return 0;
    if (!x0 && !chol(W.P[0], NXM, W.L0, W.nx[0])) return 0;
    return lq_vector(x, u, nu, x0);
}

/* forward pass: x_0 (given, or -P_0^-1 p_0), q_n = -L^-T (Y' x_n + k_n), the dynamics, the
 * multipliers nu_n = P_{n+1} x_{n+1} + p_{n+1} */
static void forward(real (*x)[NXM], real (*u)[NQM], real (*nu)[NXM], const real *x0)
{
    const int N = W.N;
    if (x0) {
        for (int i = 0; i < W.nx[0]; ++i) x[0][i] = x0[i];
    } else {
        for (int i = 0; i < W.nx[0]; ++i) x[0][i] = -W.p[0][i];
        chol_solve(W.L0, x[0], W.nx[0]);
    }
    for (int n = 0; n <= N; ++n) {
        const int nx = W.nx[n], nq = W.nq[n];
        for (int i = 0; i < nq; ++i) u[n][i] = W.k[n][i];
        for (int a = 0; a < nx; ++a) axpy(u[n], W.K[n] + a * NQM, x[n][a], nq);
        ltsolve(n, u[n]);
        for (int i = 0; i < nq; ++i) u[n][i] = -u[n][i];
        if (n < N) {
            const int nx1 = W.nx[n + 1];
            for (int i = 0; i < nx1; ++i) x[n + 1][i] = W.bt[n][i];
            ab_mul(n, u[n], x[n], x[n + 1]);
            matvec(W.P[n + 1], NXM, x[n + 1], nu[n], nx1, nx1);
            for (int i = 0; i < nx1; ++i) nu[n][i] += W.p[n + 1][i];
        }
    }
}

/* ---- the stage QP of one window (stages.StageCondenser.build, StageQP._assemble) ---- */

static void clear_stage(int n)
{
    for (int i = 0; i < NQP; ++i) W.Q[n][i] = 0;
    for (int i = 0; i < NQM * NXM; ++i) W.S[n][i] = 0;
    for (int i = 0; i < NQM * NQM; ++i) W.R[n][i] = 0;
    for (int i = 0; i < NXM; ++i) W.q[n][i] = 0;
    for (int i = 0; i < NQM; ++i) W.r[n][i] = 0;
}

/* Gram matrices L'L of the residual blocks' square roots: the constant weights' once, the
 * arrival's (in RAM with an EKF arrival) at every build */
enum { GR_LP, GR_LQE, GR_LQC, GR_LS, GR_LRC, GR_LRD };

static void gram(int k, const real *L, int m)
{
    for (int a = 0; a < m; ++a)
        for (int c = 0; c < m; ++c) {
            real s = 0;
            for (int i = 0; i < m; ++i) s += L[i * m + a] * L[i * m + c];
            W.gram[k][a * m + c] = s;
        }
}

static void grams(void)
{
    gram(GR_LP, RTM_LP, NX);
    if (W.gram_ready) return;
    gram(GR_LQE, RTM(d_LQe), NWS);
    gram(GR_LQC, RTM(d_LQc), NX);
    gram(GR_LS, RTM(d_LS), NX);
    gram(GR_LRC, RTM(d_LRc), NU);
    gram(GR_LRD, RTM(d_LRd), NU);
    W.gram_ready = 1;
}

/* residual block wt |L (v - ref)|^2 on m entries at offset off of stage n's x (x = 1) or q:
 * 2 wt L'L into Q or R, -2 wt L'L ref into q or r (ref NULL: zero); L'L = Gram k */
static void add_block(int n, int x, int off, int k, const real *ref, int m, real wt)
{
    const real *Gm = W.gram[k];
    real *g = x ? W.q[n] : W.r[n];
    for (int a = 0; a < m; ++a) {
        if (ref) g[off + a] -= 2 * wt * dotv(Gm + a * m, ref, m);
        if (x)                             /* Q packed (its lower triangle) */
            axpy(W.Q[n] + QL(off + a, off), Gm + a * m, 2 * wt, a + 1);
        else
            axpy(W.R[n] + (off + a) * NQM + off, Gm + a * m, 2 * wt, m);
    }
}

/* stage sizes of the hard stage QP (stages.StageCondenser.node_dim / input_dim) */
static void stage_sizes(void)
{
    for (int n = 0; n <= W.N; ++n) {
        W.nx[n] = NX + (n > W.ne && carries(n - W.ne) ? NU : 0);
        W.nq0[n] = W.nq[n] = n < W.ne ? NWS : (n < W.N && block_start(n - W.ne) ? NU : 0);
    }
}

static void push_entry(int n, int *c, int i, real v)
{
    if (v == 0) return;
    W.ci[n][*c] = (rc_idx)i;
    W.cv[n][(*c)++] = v;
}

/* [B_n A_n] of stage n by columns from the plant's A, B (column-major): x+ = A x + G w
 * (estimation), A x + B u (a block's first stage) or A x + B u_carried (inside a block); the
 * next node's carried u_i; b_n's carried rows zero */
static void stage_columns(int n, const real *An, const real *Bn)
{
    const int ne = W.ne, nq0 = W.nq0[n], nx = W.nx[n], carry = W.nx[n + 1] > NX;
    int c = 0;
    for (int j = 0; j < nq0; ++j) {        /* q's columns */
        W.cp[n][j] = (int16_t)c;
        if (n < ne) {
#if RTM_HAS_G
            for (int i = 0; i < NX; ++i) push_entry(n, &c, i, RTM(d_G)[i * NWS + j]);
#else
            push_entry(n, &c, j, 1);
#endif
        } else {
            for (int i = 0; i < NX; ++i) push_entry(n, &c, i, Bn[i + j * NX]);
            if (carry) push_entry(n, &c, NX + j, 1);
        }
    }
    for (int a = 0; a < nx; ++a) {         /* x's: A, then a carried input's B (held stage) */
        W.cp[n][nq0 + a] = (int16_t)c;
        if (a < NX) {
            for (int i = 0; i < NX; ++i) push_entry(n, &c, i, An[i + a * NX]);
        } else if (!nq0 && n >= ne) {
            for (int i = 0; i < NX; ++i) push_entry(n, &c, i, Bn[i + (a - NX) * NX]);
            if (carry) push_entry(n, &c, a, 1);
        }
    }
    W.cp[n][nq0 + nx] = (int16_t)c;
    for (int i = NX; i < W.nx[n + 1]; ++i) W.b[n][i] = 0;
}

/* roll out and linearise (rtm_condense.c rollout, without the state maps): the stage
 * dynamics' columns and offsets */
static void linearise(int ne, const real *x0c, const real *wbar, const real *ubar, const real *U,
                      real *X)
{
    real xn[NX], An[NX * NX], Bn[NX * NUB];
    const int N = ne + NC;
    for (int i = 0; i < NX; ++i) X[i] = x0c[i];
    for (int n = 0; n < N; ++n) {
        /* a control stage's nominal input: its block's (the block's first stage of ubar) */
        const real *un = n < ne ? &U[n * NU] : &ubar[RTM_USTART(RTM_UBLK(n - ne)) * NU];
        rtm_stage_eval(&X[n * NX], un, RTM(p_stage)(n, ne), xn, An, Bn);
        for (int i = 0; i < NX; ++i) {
            real gw = 0, v, f = xn[i];
            if (n < ne) {                  /* the nominal noise on the states: G w (w without G) */
#if RTM_HAS_G
                for (int k = 0; k < NWS; ++k) gw += RTM(d_G)[i * NWS + k] * wbar[n * NWS + k];
#else
                gw = wbar[n * NX + i];
#endif
            }
            v = xn[i] + gw;
            v = v < RTM(d_box_lo)[i] ? RTM(d_box_lo)[i] : v;
            X[(n + 1) * NX + i] = v > RTM(d_box_hi)[i] ? RTM(d_box_hi)[i] : v;
            for (int t = 0; t < NX; ++t) f -= An[i + t * NX] * X[n * NX + t];
            if (n >= ne)
                for (int t = 0; t < NU; ++t) f -= Bn[i + t * NX] * un[t];
            W.b[n][i] = f;
        }
        stage_columns(n, An, Bn);
    }
}

#if RTM_ROLE != RTM_ROLE_CONTROL
static void outputs(int ne, const real *X, const real *Y, const unsigned char *mask,
                    const real *Uo)
{
    real hx[NY], Cc[NY * NX];
    for (int j = 0; j <= ne; ++j) {
        rtm_output_eval(&X[j * NX], &Uo[j * NU], RTM(p_node)(j), hx, Cc);
        for (int i = 0; i < NY; ++i) {
            const int on = mask[j * NY + i] != 0;
            real r = Y[j * NY + i] - hx[i];
            for (int t = 0; t < NX; ++t) {
                W.C[(j * NY + i) * NX + t] = Cc[i + t * NY];
                r += Cc[i + t * NY] * X[j * NX + t];
            }
            W.rv[j * NY + i] = on ? r : 0;
            W.mask[j * NY + i] = (unsigned char)on;
        }
    }
}
#endif

#if RTM_ROLE != RTM_ROLE_CONTROL
static void estimation_costs(void)
{
    const real phi = (real)RTM_PHI;
    add_block(0, 1, 0, GR_LP, W.prior, NX, phi);
    for (int n = 0; n < W.ne; ++n) add_block(n, 0, 0, GR_LQE, 0, NWS, phi);
    for (int j = 0; j <= W.ne; ++j) {      /* |LRe (C_j x_j - r_j)|^2, masked outputs off */
        real J[NY * NX], lr[NY];
        for (int i = 0; i < NY; ++i) {
            real s = 0;
            for (int a = 0; a < NX; ++a) {
                real v = 0;
                for (int t = 0; t < NY; ++t)
                    v += RTM(d_LRe)[i * NY + t] * (W.mask[j * NY + t] ? W.C[(j * NY + t) * NX + a] : 0);
                J[i * NX + a] = v;
            }
            for (int t = 0; t < NY; ++t) s += RTM(d_LRe)[i * NY + t] * W.rv[j * NY + t];
            lr[i] = s;
        }
        for (int i = 0; i < NY; ++i) {
            axpy(W.q[j], J + i * NX, -2 * phi * lr[i], NX);
            for (int a = 0; a < NX; ++a)
                axpy(W.Q[j] + QL(a, 0), J + i * NX, 2 * phi * J[i * NX + a], a + 1);
        }
    }
}
#endif

#if RTM_NC > 0
static void control_costs(void)
{
    const real wt = (real)(1 - RTM_PHI);
    for (int i = 0; i <= NC; ++i)
        add_block(W.ne + i, 1, 0, i < NC ? GR_LQC : GR_LS, &RTM(ref_x)[i * NX], NX, wt);
    for (int i = 0; i < NC; ++i) {
        const int n = W.ne + i;
        if (!block_start(i)) {             /* the held input: Rc on the carried u_{i-1} */
            add_block(n, 1, NX, GR_LRC, &RTM(ref_u)[i * NU], NU, wt);
            continue;
        }
        add_block(n, 0, 0, GR_LRC, &RTM(ref_u)[i * NU], NU, wt);
#if RTM_HAS_RD                              /* |LRd (u_i - u_{i-1})|^2, u_{-1} = u_prev */
        add_block(n, 0, 0, GR_LRD, i ? 0 : W.u_prev, NU, wt);
        if (i) {
            add_block(n, 1, NX, GR_LRD, 0, NU, wt);
            for (int a = 0; a < NU; ++a)
                for (int c = 0; c < NU; ++c) W.S[n][a * NXM + NX + c] -= 2 * wt * RTM(d_Rd)[a * NU + c];
        }
#endif
    }
}
#endif

static void add_side(int n, int c1, real a1, int c2, real a2, int v, real av, real h, real rate)
{
    side_t *s = &W.sd[W.ns++];
    s->n = (short)n; s->c1 = (short)c1; s->a1 = a1; s->c2 = (short)c2; s->a2 = a2;
    s->v = (short)v; s->av = av;
    s->h = h; s->rate = W.soft ? rate : -1;
}

/* both finite sides of lo <= a1 z[c1] + a2 z[c2] + av C_v x <= up */
static void add_row(int n, int c1, real a1, int c2, real a2, int v, real av, real lo, real up,
                    real rate)
{
    if (lo > -(real)RTM_INF) add_side(n, c1, a1, c2, a2, v, av, lo, rate);
    if (up < (real)RTM_INF) add_side(n, c1, -a1, c2, -a2, v, -av, -up, rate);
}

/* the rows of the dense pattern (d_row_*) as sides of their stage; the pinned x_0's own rows
 * are constants: met (dropped) or infeasible */
static void sides(void)
{
    const int ne = W.ne;
    W.ns = 0;
    W.infeasible = 0;
    for (int r = 0; r < RTM_M; ++r) {
        const int node = RTM(d_row_node)[r], c = RTM(d_row_comp)[r];
        real lo, up;
        int n;
        rtm_row_bounds(r, &lo, &up);       /* the run-time boxes on x, u, du (rtm_bounds.c) */
        switch (RTM(d_row_kind)[r]) {
        case RTM_ROW_XE:
        case RTM_ROW_XC:
        case RTM_ROW_XT:
            n = RTM(d_row_kind)[r] == RTM_ROW_XE ? node : ne + node;
            if (RTM(d_row_kind)[r] == RTM_ROW_XE && node > ne) break;
            if (RTM_ROLE == RTM_ROLE_CONTROL && n == 0 && !W.soft) {
                if (W.x0[c] < lo || W.x0[c] > up) W.infeasible = 1;
                break;
            }
            add_row(n, c, 1, -1, 0, -1, 0, lo, up, (real)RTM_RC_XRATE);
            break;
        case RTM_ROW_V:
            if (node > ne || !W.mask[node * NY + c]) break;
            {
                const int k = RTM(d_row_comp)[r] >= 0 ? r - RTM_V0 - node * NV : 0;   /* V index */
                const real l = W.rv[node * NY + c] - up, u = W.rv[node * NY + c] - lo;
                if (W.soft && W.nq[node] > W.nq0[node]) {   /* l <= C x + t <= u hard, t soft */
                    const int tc = W.nx[node] + W.nq0[node] + k;
                    add_row(node, tc, 1, -1, 0, node * NY + c, 1, l, u, -1);
                    add_row(node, tc, 1, -1, 0, -1, 0, 0, 0, (real)RTM_RC_VRATE);
                } else {
                    add_row(node, -1, 0, -1, 0, node * NY + c, 1, l, u, (real)RTM_RC_VRATE);
                }
            }
            break;
        case RTM_ROW_W:
            if (node < ne) add_row(node, W.nx[node] + c, 1, -1, 0, -1, 0, lo, up, -1);
            break;
        case RTM_ROW_U:                    /* once per block: on its first stage's input */
            n = ne + RTM_USTART(node);
            add_row(n, W.nx[n] + c, 1, -1, 0, -1, 0, lo, up, -1);
            break;
        case RTM_ROW_DU:                   /* between blocks: u_b - u_{b-1} */
            n = ne + RTM_USTART(node);
            if (node == 0)
                add_row(n, W.nx[n] + c, 1, -1, 0, -1, 0, lo + W.u_prev[c], up + W.u_prev[c], -1);
            else
                add_row(n, W.nx[n] + c, 1, NX + c, -1, -1, 0, lo, up, -1);
            break;
        default:                           /* the pin: x_0 given */
            break;
        }
    }
    for (int n = 0; n <= NST; ++n) W.soff[n] = 0;   /* the sides by stage (counting sort) */
    for (int k = 0; k < W.ns; ++k) ++W.soff[W.sd[k].n + 1];
    for (int n = 0; n < NST; ++n) W.soff[n + 1] += W.soff[n];
    {
        int pos[NST];
        for (int n = 0; n < NST; ++n) pos[n] = W.soff[n];
        for (int k = 0; k < W.ns; ++k) W.sord[pos[W.sd[k].n]++] = k;
    }
}

/* the softened V rows' slacks t (phi > 0): columns of their node's input, in the residual */
static void soft_slacks(void)
{
#if RTM_ROLE != RTM_ROLE_CONTROL && NV > 0
    const real phi = (real)RTM_PHI;
    if (!(RTM_PHI > 0)) return;
    for (int j = 0; j <= W.ne; ++j) {
        const int o = W.nq0[j], nx = W.nx[j];
        real Jx[NY * NX], lr[NY], E[NY * NV];
        W.nq[j] = o + NV;
        for (int i = 0; i < NY; ++i) {     /* J = LRe Cm, E = LRe[:, vi] (present rows) */
            lr[i] = 0;
            for (int t = 0; t < NY; ++t) lr[i] += RTM(d_LRe)[i * NY + t] * W.rv[j * NY + t];
            for (int a = 0; a < NX; ++a) {
                real v = 0;
                for (int t = 0; t < NY; ++t)
                    v += RTM(d_LRe)[i * NY + t] * (W.mask[j * NY + t] ? W.C[(j * NY + t) * NX + a] : 0);
                Jx[i * NX + a] = v;
            }
            for (int k = 0; k < NV; ++k) {
                const int c = RTM(d_row_comp)[RTM_V0 + j * NV + k];
                E[i * NV + k] = W.mask[j * NY + c] ? RTM(d_LRe)[i * NY + c] : 0;
            }
        }
        for (int a = 0; a < NV; ++a) {
            real ga = 0;
            for (int i = 0; i < NY; ++i) ga += E[i * NV + a] * lr[i];
            W.r[j][o + a] -= 2 * phi * ga;
            for (int c = 0; c < nx; ++c) {
                real s = 0;
                for (int i = 0; i < NY; ++i) s += E[i * NV + a] * (c < NX ? Jx[i * NX + c] : 0);
                W.S[j][(o + a) * NXM + c] += 2 * phi * s;
            }
            for (int c = 0; c < NV; ++c) {
                real s = 0;
                for (int i = 0; i < NY; ++i) s += E[i * NV + a] * E[i * NV + c];
                W.R[j][(o + a) * NQM + o + c] += 2 * phi * s;
            }
        }
    }
#endif
}

/* stage sizes, costs, dynamics and sides of the stored linearisation (hard or softened) */
static void assemble(int soft)
{
    const int N = W.N;
    real dmax = 1;
    W.soft = soft;
    stage_sizes();
    for (int n = 0; n <= N; ++n) clear_stage(n);
#if RTM_ROLE != RTM_ROLE_CONTROL
    estimation_costs();
#endif
#if RTM_NC > 0
    control_costs();
#endif
    if (soft) soft_slacks();
    for (int n = 0; n <= N; ++n) {
        for (int i = 0; i < W.nx[n]; ++i) dmax = W.Q[n][QL(i, i)] > dmax ? W.Q[n][QL(i, i)] : dmax;
        for (int i = 0; i < W.nq[n]; ++i) dmax = W.R[n][i * NQM + i] > dmax ? W.R[n][i * NQM + i] : dmax;
    }
    W.reg = (real)RTM_RC_REG * dmax;
    for (int n = 0; n <= N; ++n)           /* a slack t without a cost (a missing measurement) */
        for (int i = W.nq0[n]; i < W.nq[n]; ++i)
            if (!(W.R[n][i * NQM + i] > 0)) W.R[n][i * NQM + i] += W.reg;
    sides();
}

/* ---- the interior point (riccati.solve / _interior_point) ---- */

/* G row of side k at stage vector (x, u): value */
static real side_val(const side_t *s, const real *x, const real *u)
{
    const int nx = W.nx[s->n];
    real v = 0;
    if (s->c1 >= 0) v += s->a1 * (s->c1 < nx ? x[s->c1] : u[s->c1 - nx]);
    if (s->c2 >= 0) v += s->a2 * (s->c2 < nx ? x[s->c2] : u[s->c2 - nx]);
    if (s->v >= 0) v += s->av * dotv(&W.C[s->v * NX], x, NX);
    return v;
}

/* gx, gu of its stage += w * G row */
static void side_grad(const side_t *s, real w, real *gx, real *gu)
{
    const int nx = W.nx[s->n];
    if (s->c1 >= 0) { if (s->c1 < nx) gx[s->c1] += w * s->a1; else gu[s->c1 - nx] += w * s->a1; }
    if (s->c2 >= 0) { if (s->c2 < nx) gx[s->c2] += w * s->a2; else gu[s->c2 - nx] += w * s->a2; }
    if (s->v >= 0) axpy(gx, &W.C[s->v * NX], w * s->av, NX);
}

/* a stage's H (factor_stage: [q; x] order, lower triangle, ld NW) += w * G row' G row */
static void side_outer(const side_t *s, real w, real *H)
{
    int idx[NX + 2];
    real val[NX + 2];
    int m = 0;
    const int n = s->n, nx = W.nx[n], nq = W.nq[n];
    if (s->v >= 0)
        for (int a = 0; a < NX; ++a) { idx[m] = nq + a; val[m++] = s->av * W.C[s->v * NX + a]; }
    if (s->c1 >= 0) { idx[m] = s->c1 < nx ? nq + s->c1 : s->c1 - nx; val[m++] = s->a1; }
    if (s->c2 >= 0) { idx[m] = s->c2 < nx ? nq + s->c2 : s->c2 - nx; val[m++] = s->a2; }
    for (int i = 0; i < m; ++i)
        for (int j = 0; j < m; ++j)
            if (idx[j] <= idx[i]) H[idx[i] * NW + idx[j]] += w * val[i] * val[j];
}

static void copy_stage_data(void)
{
    for (int n = 0; n <= W.N; ++n) {
        for (int i = 0; i < NXM; ++i) { W.qt[n][i] = W.q[n][i]; W.bt[n][i] = W.b[n][i]; }
        for (int i = 0; i < NQM; ++i) W.rt[n][i] = W.r[n][i];
    }
}

/* dual residuals gx, gu (x_0's absent with a given x_0: zeroed) */
static void dual_residual(void)
{
    for (int n = 0; n <= W.N; ++n) {
        const int nx = W.nx[n], nq = W.nq[n];
        for (int a = 0; a < nx; ++a) {     /* gx = Q x, Q packed symmetric */
            const real *qa = W.Q[n] + QL(a, 0);
            W.gx[n][a] = dotv(qa, W.x[n], a + 1);
            for (int b = 0; b < a; ++b) W.gx[n][b] += qa[b] * W.x[n][a];
        }
        matvec_t_add(W.S[n], NXM, W.u[n], W.gx[n], nq, nx);
        matvec(W.S[n], NXM, W.x[n], W.gu[n], nq, nx);
        for (int i = 0; i < nq; ++i) W.gu[n][i] += dotv(W.R[n] + i * NQM, W.u[n], nq) + W.r[n][i];
        for (int i = 0; i < nx; ++i) W.gx[n][i] += W.q[n][i];
        if (n < W.N) ab_tmul(n, W.nu[n], W.gu[n], W.gx[n]);
        if (n > 0)
            for (int i = 0; i < nx; ++i) W.gx[n][i] -= W.nu[n - 1][i];
    }
    for (int k = 0; k < W.ns; ++k) side_grad(&W.sd[k], -W.l1[k], W.gx[W.sd[k].n], W.gu[W.sd[k].n]);
    if (RTM_ROLE == RTM_ROLE_CONTROL)
        for (int i = 0; i < W.nx[0]; ++i) W.gx[0][i] = 0;
}

static real absmax(real m, real v)
{
    v = RTM_FABS(v);
    return v > m ? v : m;
}

/* one Newton step (riccati._newton) with complementarity residuals rc1, rc2; 0 on failure.
 * factor: build and factorise H + G' D G (the predictor); else reuse it (the corrector: D is
 * the same, only the linear terms change) */
static int newton(int factor)
{
    for (int n = 0; n <= W.N; ++n) {       /* bt: the dynamics residual (residuals()) */
        for (int i = 0; i < W.nx[n]; ++i) W.qt[n][i] = W.gx[n][i];
        for (int i = 0; i < W.nq[n]; ++i) W.rt[n][i] = W.gu[n][i];
    }
    for (int k = 0; k < W.ns; ++k) {       /* (e1, e2, T recomputed below: no arrays) */
        const side_t *s = &W.sd[k];
        const real D1 = W.l1[k] / W.s1[k];
        const real e1 = (W.rc1[k] + W.l1[k] * W.rp1[k]) / W.s1[k];
        real fh = e1;
        W.Dh[k] = D1;
        if (s->rate >= 0) {
            const real D2 = W.l2[k] / W.s2[k];
            const real e2 = (W.rc2[k] + W.l2[k] * W.rp2[k]) / W.s2[k];
            const real T = W.reg + D1 + D2;
            W.Dh[k] = D1 * (W.reg + D2) / T;
            fh = e1 - D1 * (W.rds[k] + e1 + e2) / T;
        }
        side_grad(s, fh, W.qt[s->n], W.rt[s->n]);
    }
    {
        static const real zero[NX];
        const real *x0 = RTM_ROLE == RTM_ROLE_CONTROL ? zero : 0;
        if (!(factor ? lq_solve(W.dx, W.du, W.dnu, x0, 1) : lq_vector(W.dx, W.du, W.dnu, x0)))
            return 0;
    }
    for (int k = 0; k < W.ns; ++k) {
        const side_t *s = &W.sd[k];
        const real D1 = W.l1[k] / W.s1[k];
        const real gz = side_val(s, W.dx[s->n], W.du[s->n]);
        W.dsig[k] = 0;
        if (s->rate >= 0) {
            const real e1 = (W.rc1[k] + W.l1[k] * W.rp1[k]) / W.s1[k];
            const real D2 = W.l2[k] / W.s2[k];
            const real e2 = (W.rc2[k] + W.l2[k] * W.rp2[k]) / W.s2[k];
            W.dsig[k] = -(W.rds[k] + e1 + e2 + D1 * gz) / (W.reg + D1 + D2);
        }
        W.ds1[k] = gz + W.dsig[k] + W.rp1[k];
        W.dl1[k] = -(W.rc1[k] + W.l1[k] * W.ds1[k]) / W.s1[k];
        W.ds2[k] = s->rate >= 0 ? W.dsig[k] + W.rp2[k] : 0;
        W.dl2[k] = s->rate >= 0 ? -(W.rc2[k] + W.l2[k] * W.ds2[k]) / W.s2[k] : 0;
    }
    return 1;
}

/* largest step in (0, 1] keeping s1, l1 (and the soft sides' s2, l2) nonnegative */
static real max_step(void)
{
    real a = 1;
    for (int k = 0; k < W.ns; ++k) {
        if (W.ds1[k] < 0 && -W.s1[k] / W.ds1[k] < a) a = -W.s1[k] / W.ds1[k];
        if (W.dl1[k] < 0 && -W.l1[k] / W.dl1[k] < a) a = -W.l1[k] / W.dl1[k];
        if (W.sd[k].rate < 0) continue;
        if (W.ds2[k] < 0 && -W.s2[k] / W.ds2[k] < a) a = -W.s2[k] / W.ds2[k];
        if (W.dl2[k] < 0 && -W.l2[k] / W.dl2[k] < a) a = -W.l2[k] / W.dl2[k];
    }
    return a;
}

static int verdict(real rd, real rp, real mu)
{
    const real rt = RTM_SQRT((real)RTM_RC_TOL);
    if (rd <= rt && rp <= rt && mu <= RTM_SQRT((real)RTM_RC_MU_TOL)) return RTM_QP_SOLVED_INACCURATE;
    if (rp > rt) return RTM_QP_INFEASIBLE;
    return RTM_QP_MAX_ITER;
}

/* residuals of the current iterate: returns mu, writes the relative dual / primal residuals */
static real residuals(real gscale, real pscale, real *res_d, real *res_p)
{
    real rd = 0, rp = 0, comp = 0;
    int mt = 0;
    dual_residual();
    for (int n = 0; n <= W.N; ++n) {
        for (int i = 0; i < W.nx[n]; ++i) rd = absmax(rd, W.gx[n][i]);
        for (int i = 0; i < W.nq[n]; ++i) rd = absmax(rd, W.gu[n][i]);
        if (n < W.N) {                     /* the dynamics residual, kept for newton() */
            real *bt = W.bt[n];
            for (int i = 0; i < W.nx[n + 1]; ++i) bt[i] = W.b[n][i] - W.x[n + 1][i];
            ab_mul(n, W.u[n], W.x[n], bt);
            for (int i = 0; i < W.nx[n + 1]; ++i) rp = absmax(rp, bt[i]);
        }
    }
    for (int k = 0; k < W.ns; ++k) {
        const side_t *s = &W.sd[k];
        const int soft = s->rate >= 0;
        W.rds[k] = soft ? W.reg * W.sig[k] + s->rate - W.l1[k] - W.l2[k] : 0;
        W.rp1[k] = side_val(s, W.x[s->n], W.u[s->n]) - s->h + W.sig[k] - W.s1[k];
        W.rp2[k] = soft ? W.sig[k] - W.s2[k] : 0;
        rd = absmax(rd, W.rds[k]);
        rp = absmax(absmax(rp, W.rp1[k]), W.rp2[k]);
        comp += W.s1[k] * W.l1[k] + (soft ? W.s2[k] * W.l2[k] : 0);
        mt += 1 + soft;
    }
    *res_d = rd / gscale;
    *res_p = rp / pscale;
    return comp / (mt ? mt : 1) / gscale;
}

static void scales(real *gscale, real *pscale)
{
    real g = 1, p = 1;
    for (int n = 0; n <= W.N; ++n) {
        for (int i = 0; i < W.nx[n]; ++i) {
            g = absmax(g, W.q[n][i]);
            for (int j = 0; j <= i; ++j) g = absmax(g, W.Q[n][QL(i, j)]);
        }
        for (int i = 0; i < W.nq[n]; ++i) {
            g = absmax(g, W.r[n][i]);
            for (int j = 0; j < W.nq[n]; ++j) g = absmax(g, W.R[n][i * NQM + j]);
        }
        if (n < W.N)
            for (int i = 0; i < W.nx[n + 1]; ++i) p = absmax(p, W.b[n][i]);
    }
    for (int k = 0; k < W.ns; ++k) {
        p = absmax(p, W.sd[k].h);
        g = W.sd[k].rate > g ? W.sd[k].rate : g;
    }
    *gscale = g;
    *pscale = p;
}

/* riccati.solve: the unconstrained pass, then the interior point; an RTM_QP_* status */
static int solve(int iter_limit, int unconstrained_first, int *iterations)
{
    real gscale, pscale, res_d, res_p, mu, res_p0 = 0;
    int feasible = 1, it = 0, status = RTM_QP_MAX_ITER;
    *iterations = 0;
    copy_stage_data();
    if (!lq_solve(W.x, W.u, W.nu, RTM_ROLE == RTM_ROLE_CONTROL ? W.x0 : 0, 0)) return RTM_QP_FAILED;
    for (int k = 0; k < W.ns; ++k) {
        const side_t *s = &W.sd[k];
        W.ds1[k] = side_val(s, W.x[s->n], W.u[s->n]) - s->h;   /* the sides' values */
        feasible &= W.ds1[k] >= 0;
    }
    if (W.ns == 0 || (unconstrained_first && feasible)) {
        for (int k = 0; k < W.ns; ++k) W.sig[k] = 0;
        return RTM_QP_SOLVED;
    }
    for (int k = 0; k < W.ns; ++k) {       /* the interior point's start */
        const int soft = W.sd[k].rate >= 0;
        const real c = W.ds1[k];
        W.sig[k] = soft ? (c < 0 ? -c : 0) + 1 : 0;
        W.s1[k] = c + W.sig[k] > 1 ? c + W.sig[k] : 1;
        W.l1[k] = soft ? W.sd[k].rate / 2 : 1;
        W.s2[k] = soft ? W.sig[k] : 1;
        W.l2[k] = soft ? W.sd[k].rate / 2 : 0;
    }
    scales(&gscale, &pscale);
    for (;;) {
        int v;
        real a, mu_aff = 0, cen;
        int mt = 0;
        mu = residuals(gscale, pscale, &res_d, &res_p);
        if (res_d <= (real)RTM_RC_TOL && res_p <= (real)RTM_RC_TOL && mu <= (real)RTM_RC_MU_TOL) {
            status = RTM_QP_SOLVED;
            break;
        }
        v = verdict(res_d, res_p, mu);
        if (it == 0) res_p0 = res_p;
        if (it >= iter_limit) {
            status = v == RTM_QP_INFEASIBLE && res_p < res_p0 / 10 ? RTM_QP_MAX_ITER : v;
            break;
        }
        for (int k = 0; k < W.ns; ++k) {   /* predictor */
            W.rc1[k] = W.s1[k] * W.l1[k];
            W.rc2[k] = W.sd[k].rate >= 0 ? W.s2[k] * W.l2[k] : 0;
        }
        if (!newton(1)) { status = v == RTM_QP_MAX_ITER ? RTM_QP_FAILED : v; break; }
        a = max_step();
        for (int k = 0; k < W.ns; ++k) {
            mu_aff += (W.s1[k] + a * W.ds1[k]) * (W.l1[k] + a * W.dl1[k]);
            if (W.sd[k].rate >= 0) mu_aff += (W.s2[k] + a * W.ds2[k]) * (W.l2[k] + a * W.dl2[k]);
            mt += 1 + (W.sd[k].rate >= 0);
        }
        mu_aff /= mt;
        cen = mu_aff / (mu * gscale);
        cen = cen * cen * cen;
        for (int k = 0; k < W.ns; ++k) {   /* corrector */
            W.rc1[k] = W.s1[k] * W.l1[k] + W.ds1[k] * W.dl1[k] - cen * mu * gscale;
            W.rc2[k] = W.sd[k].rate >= 0 ? W.s2[k] * W.l2[k] + W.ds2[k] * W.dl2[k] - cen * mu * gscale : 0;
        }
        if (!newton(0)) { status = v == RTM_QP_MAX_ITER ? RTM_QP_FAILED : v; break; }
        a = (real)0.995 * max_step();
        for (int n = 0; n <= W.N; ++n) {
            axpy(W.x[n], W.dx[n], a, W.nx[n]);
            axpy(W.u[n], W.du[n], a, W.nq[n]);
            if (n < W.N) axpy(W.nu[n], W.dnu[n], a, W.nx[n + 1]);
        }
        for (int k = 0; k < W.ns; ++k) {
            W.sig[k] += a * W.dsig[k];
            W.s1[k] += a * W.ds1[k];
            W.l1[k] += a * W.dl1[k];
            if (W.sd[k].rate >= 0) { W.s2[k] += a * W.ds2[k]; W.l2[k] += a * W.dl2[k]; }
        }
        ++it;
    }
    *iterations = it;
    if (status == RTM_QP_SOLVED || status == RTM_QP_SOLVED_INACCURATE)
        for (int n = 0; n <= W.N; ++n) {
            for (int i = 0; i < W.nx[n]; ++i) if (!isfinite(W.x[n][i])) return RTM_QP_FAILED;
            for (int i = 0; i < W.nq[n]; ++i) if (!isfinite(W.u[n][i])) return RTM_QP_FAILED;
        }
    return status;
}

static int stage_data_finite(void)
{
    for (int n = 0; n <= W.N; ++n) {       /* the entries in use (the rest stay zero) */
        const int nx = W.nx[n], nq = W.nq[n];
        real acc = 0;                      /* a sum of the entries: NaN or inf if one is */
        for (int i = 0; i < nx; ++i) {
            for (int j = 0; j <= i; ++j) acc += 0 * W.Q[n][QL(i, j)];
            acc += 0 * W.q[n][i];
        }
        for (int i = 0; i < nq; ++i) {
            for (int j = 0; j < nx; ++j) acc += 0 * W.S[n][i * NXM + j];
            for (int j = 0; j < nq; ++j) acc += 0 * W.R[n][i * NQM + j];
            acc += 0 * W.r[n][i];
        }
        if (n < W.N) {
            for (int p = 0; p < W.cp[n][W.nq0[n] + nx]; ++p) acc += 0 * W.cv[n][p];
            for (int i = 0; i < W.nx[n + 1]; ++i) acc += 0 * W.b[n][i];
        }
        if (!isfinite(acc)) return 0;
    }
    for (int k = 0; k < W.ns; ++k) if (isnan(W.sd[k].h)) return 0;
    for (int i = 0; i < (NE + 1) * NY * NX; ++i) if (!isfinite(W.C[i])) return 0;
    return 1;
}

/* z of the stage solution (StageQP.to_z) */
static void to_z(real *z)
{
    for (int i = 0; i < NZ; ++i) z[i] = 0;
    for (int i = 0; i < NX; ++i) z[i] = W.x[0][i];
#if RTM_NE > 0
    for (int n = 0; n < W.ne; ++n)
        for (int i = 0; i < NWS; ++i) z[IW0 + n * NWS + i] = W.u[n][i];
#endif
    for (int b = 0; b < NB; ++b)           /* a block's input: its first stage's */
        for (int i = 0; i < NU; ++i) z[IU0 + b * NU + i] = W.u[W.ne + RTM_USTART(b)][i];
}

void RTM(riccati_build)(RTM(qp_t) *qp, int ne, const real *x0bar, const real *wbar,
                        const real *ubar, const real *Y, const unsigned char *mask, const real *U,
                        const real *Uo, const real *prior, const real *u_prev)
{
    real x0c[NX];
    W.ne = ne;
    W.N = ne + NC;
    rtm_nominal_start(qp, ne, x0bar, wbar, ubar, u_prev, x0c);
    for (int i = 0; i < NX; ++i) W.prior[i] = W.x0[i] = prior[i];   /* control: prior = x_pin */
    for (int i = 0; i < NU; ++i) W.u_prev[i] = u_prev[i];
    stage_sizes();
    linearise(ne, x0c, wbar, ubar, U, qp->X);
    grams();
#if RTM_ROLE != RTM_ROLE_CONTROL
    outputs(ne, qp->X, Y, mask, Uo);
#else
    (void)Y;
    (void)mask;
    (void)Uo;
    for (int i = 0; i < (NE + 1) * NY; ++i) { W.mask[i] = 0; W.rv[i] = 0; }
    for (int i = 0; i < (NE + 1) * NY * NX; ++i) W.C[i] = 0;
#endif
    assemble(0);
}

int RTM(riccati_finite)(void)
{
    return stage_data_finite();
}

int RTM(riccati_solve)(int soft, real *z, int *iterations, real *violation)
{
    int st;
    *violation = 0;
    if (soft) assemble(1);
    else if (W.infeasible) { *iterations = 0; return RTM_QP_INFEASIBLE; }
    st = solve(soft ? RTM_RC_SOFT_ITER : RTM_RC_ITER, soft ? 0 : RTM_UNCONSTRAINED_FIRST,
               iterations);
    if (soft) assemble(0);                 /* the hard stages for states() and costs() */
    if (st != RTM_QP_SOLVED && st != RTM_QP_SOLVED_INACCURATE) return st;
    to_z(z);
    for (int k = 0; k < W.ns; ++k) *violation += W.sig[k] > 0 ? W.sig[k] : 0;
    return st;
}

/* in_reach() of rtm_step.c on the last solve's iterate: its plant states finite at every
 * node, within reach of the box at the estimated nodes 0..nest */
int RTM(riccati_iterate_in_reach)(int nest)
{
    for (int n = 0; n <= W.N; ++n)
        for (int i = 0; i < NX; ++i) {
            if (!isfinite(W.x[n][i])) return 0;
            if (n <= nest && !rtm_reachable(W.x[n][i], RTM(d_box_lo)[i], RTM(d_box_hi)[i]))
                return 0;
        }
    return 1;
}

/* states of all nodes at z by the hard stage dynamics (StageQP.states) */
void RTM(riccati_states)(const real *z, real *X)
{
    real x[NXM], xn[NXM], q[NQM];
    for (int i = 0; i < NX; ++i) x[i] = z[i];
    for (int n = 0; n <= W.N; ++n) {
        for (int i = 0; i < NX; ++i) X[n * NX + i] = x[i];
        if (n == W.N) break;
        for (int i = 0; i < W.nq[n]; ++i)
            q[i] = n < W.ne ? z[IW0 + n * NWS + i] : z[IU0 + RTM_UBLK(n - W.ne) * NU + i];
        for (int i = 0; i < W.nx[n + 1]; ++i) xn[i] = W.b[n][i];
        ab_mul(n, q, x, xn);
        for (int i = 0; i < W.nx[n + 1]; ++i) x[i] = xn[i];
    }
}

/* (Psi_E, Psi_C) at z (StageQP.costs), X the states at z */
void RTM(riccati_costs)(const real *z, const real *X, real *psi)
{
    real e[NX > NY ? (NX > NU ? NX : NU) : (NY > NU ? NY : NU)], le[NX > NY ? (NX > NU ? NX : NU) : (NY > NU ? NY : NU)];
    real pe = 0, pc = 0;
    const int ne = W.ne;
#define SQN(L, n, acc) do { matvec(L, n, e, le, n, n); acc += dotv(le, le, n); } while (0)
    if (RTM_ROLE != RTM_ROLE_CONTROL) {
        for (int i = 0; i < NX; ++i) e[i] = z[i] - W.prior[i];
        SQN(RTM_LP, NX, pe);
        for (int j = 0; j < ne; ++j) {
            for (int i = 0; i < NWS; ++i) e[i] = z[IW0 + j * NWS + i];
            SQN(RTM(d_LQe), NWS, pe);
        }
        for (int j = 0; j <= ne; ++j) {
            for (int i = 0; i < NY; ++i)
                e[i] = W.mask[j * NY + i] ? dotv(&W.C[(j * NY + i) * NX], &X[j * NX], NX) - W.rv[j * NY + i] : 0;
            SQN(RTM(d_LRe), NY, pe);
        }
    }
    for (int i = 0; i <= NC && NC > 0; ++i) {
        for (int c = 0; c < NX; ++c) e[c] = X[(ne + i) * NX + c] - RTM(ref_x)[i * NX + c];
        SQN(i < NC ? RTM(d_LQc) : RTM(d_LS), NX, pc);
    }
    for (int i = 0; i < NC; ++i) {         /* Rc on every stage (its block's input) */
        const int b = RTM_UBLK(i);
        for (int c = 0; c < NU; ++c) e[c] = z[IU0 + b * NU + c] - RTM(ref_u)[i * NU + c];
        SQN(RTM(d_LRc), NU, pc);
#if RTM_HAS_RD                              /* Rd between blocks */
        if (!block_start(i)) continue;
        for (int c = 0; c < NU; ++c)
            e[c] = z[IU0 + b * NU + c] - (b ? z[IU0 + (b - 1) * NU + c] : W.u_prev[c]);
        SQN(RTM(d_LRd), NU, pc);
#endif
    }
#undef SQN
    psi[0] = pe;
    psi[1] = pc;
}

#endif /* RTM_QP_RICCATI */
