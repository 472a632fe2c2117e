/*
 * rtm_condense.c -- the condensed LTV QP of one step, in the fixed pattern.
 *
 * Mirrors rtmhempc/condense.py (Condenser.build, role "simultaneous", or RTM_ROLE the
 * independent scheme's MHE or MPC: the pin rows x_k = prior, no outputs for the MPC):
 * roll out and linearise the nominal trajectory stage by stage (one CasADi
 * call per stage), eliminate the states (x_n = M_n z + m_n), accumulate
 * H = 2 sum wt J'J and g = -2 sum wt J'r over the residual blocks, and fill
 * the values of A and the bounds l, u in the fixed CSC pattern.
 * No allocation, no recursion; all sizes come from rtm_config.h.
 */
#include <math.h>
#include "rtm_internal.h"

#if !RTM_QP_RICCATI                        /* the structured path keeps the stages (rtm_riccati.c) */

/* last nonzero column + 1 of M_n (node n of a window with ne estimation stages): x_{k-ne},
 * the ne noises, the blocks of the control stages before n */
static int col_end(int n, int ne)
{
    return n <= ne ? NX + n * NWS : IU0 + (RTM_UBLK(n - ne - 1) + 1) * NU;
}

/* block residual L z[off..off+n) - r: H[off+a][off+b] += wt (L'L)_ab, g[off+a] -= wt (L'r)_a */
static void add_block(real *H, real *g, int off, const real *L, const real *r, int n, real wt)
{
    for (int a = 0; a < n; ++a) {
        real ga = 0;
        for (int i = 0; i < n; ++i) ga += L[i * n + a] * r[i];
        g[off + a] -= wt * ga;
        for (int b = a; b < n; ++b) {
            real s = 0;
            for (int i = 0; i < n; ++i) s += L[i * n + a] * L[i * n + b];
            H[(off + a) * NZ + off + b] += wt * s;
        }
    }
}

/* entry col of row i of C_j M_j (output node j <= ne; RTM(cm)) */
static inline real cm_entry(const RTM(qp_t) *qp, int j, int i, int col)
{
#if RTM_M_LEAN                          /* no V box (it keeps whole maps): nothing reads C M */
    (void)qp; (void)j; (void)i; (void)col;
    return 0;
#else
    const real *c = &qp->C[(j * NY + i) * NX], *m = &qp->M[j * NX * NZ + col];
    real s = 0;
    if (!qp->mask[j * NY + i] || col >= NX + j * NWS) return 0;
    for (int k = 0; k < NX; ++k) s += c[k] * m[k * NZ];
    return s;
#endif
}

real RTM(cm)(const RTM(qp_t) *qp, int j, int i, int col)
{
    return cm_entry(qp, j, i, col);
}

real RTM(v_slack_z)(const RTM(qp_t) *qp, int node, int c, int col)
{
    real e = 0;
    for (int i = 0; i < NY; ++i) {
        real jia = 0;
        for (int t = 0; t < NY; ++t) jia += RTM(d_LRe)[i * NY + t] * cm_entry(qp, node, t, col);
        e += jia * RTM(d_LRe)[i * NY + c];
    }
    return e;
}

real RTM(v_slack_r)(const RTM(qp_t) *qp, int node, int c)
{
    real e = 0;
    for (int i = 0; i < NY; ++i) {
        real ri = 0;
        for (int t = 0; t < NY; ++t) ri += RTM(d_LRe)[i * NY + t] * qp->rho[node * NY + t];
        e += RTM(d_LRe)[i * NY + c] * ri;
    }
    return e;
}

static void mat_vec(real *out, const real *L, const real *v, int n)
{
    for (int i = 0; i < n; ++i) {
        real s = 0;
        for (int k = 0; k < n; ++k) s += L[i * n + k] * v[k];
        out[i] = s;
    }
}

#if RTM_HAS_RD
/* input rate sum_i |LRd (u_i - u_{i-1})|^2 (u_{-1} = u_prev; i over the input blocks) as H, g
 * blocks: Rd on the diagonal blocks (twice but for the last), -Rd on the upper off-diagonal
 * ones, g_0 -= wt Rd u_prev */
static void add_rate(real *H, real *g, const real *u_prev, real wt)
{
    const real *Rd = RTM(d_Rd);
    for (int i = 0; i < NB; ++i) {
        const int c = IU0 + i * NU;
        const real dw = i + 1 < NB ? 2 * wt : wt;
        for (int a = 0; a < NU; ++a) {
            for (int b = a; b < NU; ++b) H[(c + a) * NZ + c + b] += dw * Rd[a * NU + b];
            if (i + 1 < NB)
                for (int b = 0; b < NU; ++b) H[(c + a) * NZ + c + NU + b] -= wt * Rd[a * NU + b];
        }
    }
    for (int a = 0; a < NU; ++a) {
        real s = 0;
        for (int b = 0; b < NU; ++b) s += Rd[a * NU + b] * u_prev[b];
        g[IU0 + a] -= wt * s;
    }
}
#endif

static real clampinf(real v)
{
    if (v > (real)RTM_INF) return (real)RTM_INF;
    if (v < -(real)RTM_INF) return -(real)RTM_INF;
    return v;
}

/* All nx rows of the state map M_n during the rollout: in place when every row is kept, else
 * in one of the two rollout rows' buffers (n and n + 1 alternate) */
static real *full_map(RTM(qp_t) *qp, int n)
{
#if RTM_M_LEAN
    return &qp->Mr[(n & 1) * NX * NZ];
#else
    return &qp->M[n * NX * NZ];
#endif
}

/* the kept rows of M_n (full_map) into the state map's storage */
static void keep_rows(RTM(qp_t) *qp, int n)
{
#if RTM_M_LEAN
    const real *Mn = full_map(qp, n);
    for (int c = 0; c < NX; ++c)
        if (RTM(d_mslot)[c] >= 0) {
            real *row = rtm_mrow(qp, n, c);
            for (int i = 0; i < NZ; ++i) row[i] = Mn[c * NZ + i];
        }
#else
    (void)qp;
    (void)n;
#endif
}

static void rollout(RTM(qp_t) *qp, int ne, const real *x0bar, const real *wbar, const real *ubar,
                    const real *U)
{
    real xn[NX], Aj[NX * NX], Bj[NX * NUB];   /* column-major Jacobians */
    real d[NX], gw[NX];
    /* one node only (the MHE of Ne = 0 in the independent scheme): no stage */
    const int N = RTM_NNODE > 1 ? ne + NC : 0;

    /* nominal rollout held inside the state box: x_{n+1} = clip(F(x_n, u_n) + w_n);
     * x_{n+1} = F_n + A_n (x_n - X_n) [+ w_n | + B_n (u - ubar)]  =>  x_n = M_n z + m_n */
    {
        real *M0 = full_map(qp, 0);
        for (int i = 0; i < NX * NZ; ++i) M0[i] = 0;
        for (int i = 0; i < NX; ++i) {
            qp->X[i] = x0bar[i];
            M0[i * NZ + i] = 1;
            qp->m[i] = 0;
        }
        keep_rows(qp, 0);
    }
    for (int n = 0; n < N; ++n) {
        /* a control stage's nominal input: its block's (the block's first stage of ubar) */
        const real *un = n < ne ? &U[n * NU] : &ubar[RTM_USTART(RTM_UBLK(n - ne)) * NU];
        rtm_stage_eval(&qp->X[n * NX], un, RTM(p_stage)(n, ne), xn, Aj, Bj);
        for (int i = 0; i < NX * NX; ++i) qp->SA[n * NX * NX + i] = Aj[i];   /* the cost's */
        if (n >= ne)
            for (int i = 0; i < NX * NU; ++i) qp->SB[(n - ne) * NX * NU + i] = Bj[i];
        const real *Mn = full_map(qp, n);
        real *Mn1 = full_map(qp, n + 1);
        const int ce = col_end(n, ne);
        for (int i = 0; i < NX; ++i) d[i] = qp->m[n * NX + i] - qp->X[n * NX + i];
        for (int i = 0; i < NX; ++i) {     /* the nominal noise on the states: G w (w without G) */
#if RTM_HAS_G
            real s = 0;
            if (n < ne)
                for (int k = 0; k < NWS; ++k) s += RTM(d_G)[i * NWS + k] * wbar[n * NWS + k];
            gw[i] = s;
#else
            gw[i] = n < ne ? wbar[n * NX + i] : 0;
#endif
        }
        for (int i = 0; i < NX; ++i) {
            real v = xn[i] + gw[i];
            v = v < RTM(d_box_lo)[i] ? RTM(d_box_lo)[i] : v;
            v = v > RTM(d_box_hi)[i] ? RTM(d_box_hi)[i] : v;
            qp->X[(n + 1) * NX + i] = v;
            real mi = xn[i];
            for (int k = 0; k < NX; ++k) mi += Aj[i + k * NX] * d[k];
            {                                /* row i of A_n M_n: rows of M_n, contiguous */
                real *row = &Mn1[i * NZ];
                for (int c = 0; c < NZ; ++c) row[c] = 0;
                for (int k = 0; k < NX; ++k) rtm_axpy(row, &Mn[k * NZ], Aj[i + k * NX], ce);
            }
            if (n < ne) {                  /* E_n = G at w_n's columns (the identity without) */
#if RTM_HAS_G
                for (int k = 0; k < NWS; ++k) Mn1[i * NZ + IW0 + n * NWS + k] += RTM(d_G)[i * NWS + k];
#else
                Mn1[i * NZ + IW0 + n * NX + i] += 1;
#endif
            } else {                       /* E_n = B_n at the columns of u_n's block */
                for (int k = 0; k < NU; ++k) {
                    Mn1[i * NZ + IU0 + RTM_UBLK(n - ne) * NU + k] += Bj[i + k * NX];
                    mi -= Bj[i + k * NX] * un[k];
                }
            }
            qp->m[(n + 1) * NX + i] = mi;
        }
        keep_rows(qp, n + 1);
    }
}

#if RTM_ROLE != RTM_ROLE_CONTROL
/* h and C at (X_j, u_{j-1}): the held input Uo is data (feed-through changes only the constants) */
static void outputs(RTM(qp_t) *qp, int ne, const real *Y, const unsigned char *mask, const real *Uo)
{
    real hx[NY], C[NY * NX];   /* column-major */

    for (int j = 0; j <= ne; ++j) {
        rtm_output_eval(&qp->X[j * NX], &Uo[j * NU], RTM(p_node)(j), hx, C);
        for (int i = 0; i < NY; ++i) {
            const int on = mask[j * NY + i] != 0;
            real cd = 0;
            for (int k = 0; k < NX; ++k) cd += C[i + k * NY] * (qp->m[j * NX + k] - qp->X[j * NX + k]);
            for (int k = 0; k < NX; ++k) qp->C[(j * NY + i) * NX + k] = C[i + k * NY];
            qp->rho[j * NY + i] = on ? Y[j * NY + i] - hx[i] - cd : 0;
            qp->mask[j * NY + i] = (unsigned char)on;
        }
    }
}
#endif

/* The cost's state terms through the stage Jacobians, without the state maps (backward
 * condensing, Frison and Jorgensen 2013): with Q_n, q_n node n's weight (node_weight),
 * W_N = Q_N, W_n = Q_n + A_n' W_{n+1} A_n and s_N = q_N, s_n = q_n + A_n' s_{n+1},
 *   H[v_i][v_n] += E_i' (A_{i+1}' ... A_n') W_{n+1} E_n   (i <= n; x_{k-ne}: A_0' ... as i = -1)
 *   g[v_n] -= E_n' s_{n+1},   H[x][x] += W_0,   g[x] -= s_0
 * (E_n = I for w_n, B_n for u_{n-ne}): the sums of sum_n M_n' Q_n M_n and sum_n M_n' q_n that
 * the state maps give, in O(N^2 nx^2 nv) instead of O(N nx nz^2). */

#define NV (NX > NU ? NX : NU)   /* widest stage block */

#if !RTM_M_WHOLE
static int stage_col(int n, int ne) { return n < ne ? IW0 + n * NX : IU0 + (n - ne) * NU; }
/* B_n of a control stage (NULL: a past stage, E_n = I) */
static const real *stage_B(const RTM(qp_t) *qp, int n, int ne)
{
    return n < ne ? 0 : &qp->SB[(n - ne) * NX * NU];
}

static int stage_nv(int n, int ne) { return n < ne ? NX : NU; }

/* Q (nx x nx) += wt J'J, q += wt J'r for the rows J (nrows x nx, row-major) of residual J x - r */
static void add_gram(real *Q, real *q, const real *J, const real *r, int nrows, real wt)
{
    for (int i = 0; i < nrows; ++i) {
        const real *Ji = J + i * NX;
        rtm_axpy(q, Ji, wt * r[i], NX);
        for (int a = 0; a < NX; ++a)
            if (Ji[a] != 0) rtm_axpy(Q + a * NX, Ji, wt * Ji[a], NX);
    }
}

/* Q_n, q_n: Psi's terms x' Q_n x - 2 q_n' x in the offset state x = M_n z of node n: the output
 * residual LRe (C_j x - rho_j) at a window node n = j <= ne (masked rows off), the state weight
 * L (x - (x_ref - m_n)) at a control node n >= ne */
static void node_weight(const RTM(qp_t) *qp, int n, int ne, real *Q, real *q)
{
    real J[(NX > NY ? NX : NY) * NX], r[NX > NY ? NX : NY], t[NX];
    for (int i = 0; i < NX * NX; ++i) Q[i] = 0;
    for (int i = 0; i < NX; ++i) q[i] = 0;
    if (RTM_PHI > 0 && n <= ne) {
        for (int i = 0; i < NY; ++i)       /* J = LRe C_j (masked rows of C_j zero) */
            for (int k = 0; k < NX; ++k) {
                real v = 0;
                for (int c = 0; c < NY; ++c)
                    if (qp->mask[n * NY + c]) v += RTM(d_LRe)[i * NY + c] * qp->C[(n * NY + c) * NX + k];
                J[i * NX + k] = v;
            }
        mat_vec(r, RTM(d_LRe), &qp->rho[n * NY], NY);
        add_gram(Q, q, J, r, NY, 2 * (real)RTM_PHI);
    }
    if (RTM_PHI < 1 && n >= ne) {
        const int i = n - ne;
        const real *L = i < NC ? RTM(d_LQc) : RTM(d_LS);
        for (int c = 0; c < NX; ++c) t[c] = RTM(ref_x)[i * NX + c] - qp->m[n * NX + c];
        mat_vec(r, L, t, NX);
        add_gram(Q, q, L, r, NX, 2 * (1 - (real)RTM_PHI));
    }
}

/* Y = W E (nx x nv) as nv columns of nx, contiguous (E = I when B is NULL, else B
 * column-major; W symmetric, so column c of W is its row c) */
static void times_E(real *Y, const real *W, const real *B, int nv)
{
    for (int c = 0; c < nv; ++c)
        for (int a = 0; a < NX; ++a)
            Y[c * NX + a] = B ? rtm_dot(W + a * NX, B + c * NX, NX) : W[c * NX + a];
}

/* Y <- A' Y (Y nv columns of nx; A column-major: row a of A' is A's column a) */
static void times_At(real *Y, const real *A, int nv)
{
    real T[NX];
    for (int c = 0; c < nv; ++c) {
        real *y = Y + c * NX;
        for (int a = 0; a < NX; ++a) T[a] = rtm_dot(A + a * NX, y, NX);
        for (int a = 0; a < NX; ++a) y[a] = T[a];
    }
}

/* H's block at (row0, col0) += E' Y (E = I or B of nvr columns; Y nv columns of nx); upper:
 * only the entries on or above the diagonal (a diagonal block) */
static void add_block_EtY(real *H, int row0, int col0, const real *B, int nvr, const real *Y,
                          int nv, int upper)
{
    for (int r = 0; r < nvr; ++r) {
        real *h = H + (row0 + r) * NZ + col0;
        for (int c = upper ? r : 0; c < nv; ++c)
            h[c] += B ? rtm_dot(B + r * NX, Y + c * NX, NX) : Y[c * NX + r];
    }
}

/* W <- Q + A' W A (symmetric: the upper triangle formed, mirrored), s <- q + A' s */
static void backward_step(real *W, real *s, const real *A, const real *Q, const real *q)
{
    real T[NX * NX], s2[NX];
    for (int a = 0; a < NX; ++a)           /* T = W A */
        for (int b = 0; b < NX; ++b) T[a * NX + b] = rtm_dot(W + a * NX, A + b * NX, NX);
    for (int a = 0; a < NX; ++a) {
        for (int b = a; b < NX; ++b) {
            real v = Q[a * NX + b];
            for (int k = 0; k < NX; ++k) v += A[a * NX + k] * T[k * NX + b];
            W[a * NX + b] = v;
        }
        s2[a] = q[a] + rtm_dot(A + a * NX, s, NX);
    }
    for (int a = 0; a < NX; ++a) {
        s[a] = s2[a];
        for (int b = 0; b < a; ++b) W[a * NX + b] = W[b * NX + a];
    }
}

static void cost_states(RTM(qp_t) *qp, int ne)
{
    const int N = RTM_NNODE > 1 ? ne + NC : 0;   /* as rollout */
    real W[NX * NX], s[NX], Q[NX * NX], q[NX], Y[NX * NV];
    real *H = qp->H, *g = qp->g;
    node_weight(qp, N, ne, W, s);
    for (int n = N - 1; n >= 0; --n) {
        const int cn = stage_col(n, ne), nv = stage_nv(n, ne);
        const real *B = stage_B(qp, n, ne);
        times_E(Y, W, B, nv);              /* W_{n+1} E_n */
        add_block_EtY(H, cn, cn, B, nv, Y, nv, 1);
        for (int c = 0; c < nv; ++c) g[cn + c] -= B ? rtm_dot(B + c * NX, s, NX) : s[c];
        for (int i = n - 1; i >= -1; --i) {   /* earlier stages, then x_{k-ne} (i = -1) */
            times_At(Y, &qp->SA[(i + 1) * NX * NX], nv);
            if (i >= 0)
                add_block_EtY(H, stage_col(i, ne), cn, stage_B(qp, i, ne), stage_nv(i, ne), Y, nv, 0);
            else
                add_block_EtY(H, 0, cn, 0, NX, Y, nv, 0);
        }
        node_weight(qp, n, ne, Q, q);
        backward_step(W, s, &qp->SA[n * NX * NX], Q, q);
    }
    for (int a = 0; a < NX; ++a) {
        g[a] -= s[a];
        for (int b = a; b < NX; ++b) H[a * NZ + b] += W[a * NX + b];
    }
}
#endif

#if RTM_M_WHOLE
/* Builds that keep whole state maps (a V box, the worst case, noise channels G, input blocks) form the cost's state terms from
 * them, row by row (J = LRe C_j M_j, L M_n), as before the backward condensing: the float steps
 * of their softened and dualised QPs were found to depend on H's rounding (docs/codegen.md) */
/* H[a][b] += wt * sum_i J[i][a] J[i][b] (a <= b < ncol), g[a] -= wt * sum_i J[i][a] r[i]:
 * one rank-1 update of H's upper triangle per residual row (contiguous, see rtm_axpy) */
static void add_rows(real *H, real *g, const real *J, const real *r, int nrows, int ncol, real wt)
{
    for (int i = 0; i < nrows; ++i) {
        const real *Ji = J + i * NZ;
        rtm_axpy(g, Ji, -wt * r[i], ncol);
        for (int a = 0; a < ncol; ++a)
            if (Ji[a] != 0) rtm_axpy(H + a * NZ + a, Ji + a, wt * Ji[a], ncol - a);
    }
}

/* out (n x NZ, row-major) = L (n x n) * Min (n x NZ), columns < ncol */
static void mat_rows(real *out, const real *L, const real *Min, int n, int ncol)
{
    for (int i = 0; i < n; ++i)
        for (int c = 0; c < NZ; ++c) {
            real s = 0;
            if (c < ncol)
                for (int k = 0; k < n; ++k) s += L[i * n + k] * Min[k * NZ + c];
            out[i * NZ + c] = s;
        }
}

static void cost_state_rows(RTM(qp_t) *qp, int ne)
{
#if RTM_ROLE == RTM_ROLE_SIMULTANEOUS
    real J[NX * NZ + NY * NZ];
#else   /* mat_rows fills the rows it uses; gcc -O3 cannot see it for the MHE (Nc = 0) */
    real J[NX * NZ + NY * NZ] = {0};
#endif
    real r[NX + NY], t[NX];
    real *H = qp->H, *g = qp->g;
    const real phi = (real)RTM_PHI;
    if (RTM_PHI > 0) {
        const real wt = 2 * phi;
        for (int j = 0; j <= ne; ++j) {
            for (int i = 0; i < NY; ++i)   /* J = LRe (C_j M_j), as mat_rows */
                for (int c = 0; c < NZ; ++c) {
                    real s = 0;
                    for (int k = 0; k < NY; ++k)
                        s += RTM(d_LRe)[i * NY + k] * cm_entry(qp, j, k, c);
                    J[i * NZ + c] = s;
                }
            mat_vec(r, RTM(d_LRe), &qp->rho[j * NY], NY);
            add_rows(H, g, J, r, NY, col_end(j, ne), wt);
        }
    }
    if (RTM_PHI < 1) {
        const real wt = 2 * (1 - phi);
        for (int i = 0; i <= NC; ++i) {
            const int n = ne + i;
            const real *L = i < NC ? RTM(d_LQc) : RTM(d_LS);
            for (int c = 0; c < NX; ++c) t[c] = RTM(ref_x)[i * NX + c] - qp->m[n * NX + c];
            mat_rows(J, L, &qp->M[n * NX * NZ], NX, col_end(n, ne));
            mat_vec(r, L, t, NX);
            add_rows(H, g, J, r, NX, col_end(n, ne), wt);
        }
    }
}
#endif

static void cost(RTM(qp_t) *qp, int ne, const real *prior)
{
    real r[NX > NU ? NX : NU];
    real *H = qp->H, *g = qp->g;
    const real phi = (real)RTM_PHI;

    for (int i = 0; i < NZ * NZ; ++i) H[i] = 0;
    for (int i = 0; i < NZ; ++i) g[i] = 0;
    if (RTM_PHI > 0) {
        const real wt = 2 * phi;
        mat_vec(r, RTM_LP, prior, NX);
        add_block(H, g, 0, RTM_LP, r, NX, wt);
        for (int i = 0; i < NX; ++i) r[i] = 0;
        for (int j = 0; j < ne; ++j) add_block(H, g, IW0 + j * NWS, RTM(d_LQe), r, NWS, wt);
    }
#if RTM_M_WHOLE
    cost_state_rows(qp, ne);               /* outputs (phi > 0) and states (phi < 1) */
#else
    cost_states(qp, ne);                   /* outputs (phi > 0) and states (phi < 1) */
#endif
    if (RTM_PHI < 1) {
        const real wt = 2 * (1 - phi);
        for (int i = 0; i < NC; ++i) {     /* u_ref read every step: it changes at run time */
            mat_vec(r, RTM(d_LRc), &RTM(ref_u)[i * NU], NU);
            add_block(H, g, IU0 + RTM_UBLK(i) * NU, RTM(d_LRc), r, NU, wt);   /* stage i's block */
        }
#if RTM_HAS_RD
        add_rate(H, g, qp->u_prev, wt);
#endif
    }
    for (int j = ne; j < NE; ++j)          /* padded w: decoupled, at zero */
        for (int i = 0; i < NWS; ++i) H[(IW0 + j * NWS + i) * (NZ + 1)] += 1;
#if RTM_ROLE == RTM_ROLE_CONTROL           /* a pinned state without cost (condense.py): */
    for (int i = 0; i < NX; ++i)           /* + (z_i - x_pin_i)^2 / 2, zero on the pin */
        if (!(H[i * (NZ + 1)] > 0)) {
            H[i * (NZ + 1)] += 1;
            g[i] -= prior[i];
        }
#endif
#if RTM_USES_OSQP
    for (int c = 0, p = 0; c < NZ; ++c)    /* triu(H) in CSC order, for OSQP */
        for (int a = 0; a <= c; ++a) qp->Px[p++] = H[a * NZ + c];
#endif
}

static void constraints(RTM(qp_t) *qp, int ne, const real *u_prev, const real *x_pin)
{
    const real inf = (real)RTM_INF;
    for (int r = 0; r < RTM_M; ++r) {
        const int node = RTM(d_row_node)[r], c = RTM(d_row_comp)[r], kind = RTM(d_row_kind)[r];
        real lo, up;
        rtm_row_bounds(r, &lo, &up);       /* the run-time boxes on x, u, du (rtm_bounds.c) */
        real l = -inf, u = inf;
        int n;
        switch (kind) {
        case RTM_ROW_XE:
            if (node <= ne) { l = lo - qp->m[node * NX + c]; u = up - qp->m[node * NX + c]; }
            break;
        case RTM_ROW_XC:
        case RTM_ROW_XT:
            n = ne + node;
            l = lo - qp->m[n * NX + c];
            u = up - qp->m[n * NX + c];
            break;
        case RTM_ROW_V:
            if (node <= ne && qp->mask[node * NY + c]) {
                l = qp->rho[node * NY + c] - up;
                u = qp->rho[node * NY + c] - lo;
            }
            break;
        case RTM_ROW_W:
            if (node < ne) { l = lo; u = up; }
            break;
        case RTM_ROW_DU:
            l = lo + (node == 0 ? u_prev[c] : 0);
            u = up + (node == 0 ? u_prev[c] : 0);
            break;
        case RTM_ROW_PIN:                  /* x_k = x_pin (the independent MPC) */
            l = u = x_pin[c];
            break;
        default:
            l = lo;
            u = up;
            break;
        }
        /* a lower bound above +INF (or upper below -INF) cannot be met: keep it infinite so
         * that the step's finite_qp() refuses it ("qp_nonfinite", as Python's _finite_qp),
         * instead of clamping it into an equality row at INF that OSQP then fails on */
        qp->l[r] = l > inf ? (real)INFINITY : clampinf(l);
        qp->u[r] = u < -inf ? -(real)INFINITY : clampinf(u);
    }
#if !RTM_QP_DAQP                           /* A's values for OSQP (DAQP reads them via rtm_a) */
    for (int col = 0; col < NZ; ++col)
        for (int p = RTM(d_A_p)[col]; p < RTM(d_A_p)[col + 1]; ++p) qp->Ax[p] = rtm_a(qp, p, col);
#endif
}

void RTM(condense)(RTM(qp_t) *qp, int ne, const real *x0bar, const real *wbar, const real *ubar,
                   const real *Y, const unsigned char *mask, const real *U, const real *Uo,
                   const real *prior, const real *u_prev)
{
    real x0c[NX];
    rtm_nominal_start(qp, ne, x0bar, wbar, ubar, u_prev, x0c);
    rollout(qp, ne, x0c, wbar, ubar, U);
#if RTM_ROLE != RTM_ROLE_CONTROL           /* the MPC of the independent scheme has no outputs */
    outputs(qp, ne, Y, mask, Uo);
#else
    (void)Y;
    (void)mask;
    (void)Uo;
#endif
    cost(qp, ne, prior);
    constraints(qp, ne, u_prev, prior);   /* role control: prior = x_pin */
}

#if RTM_M_WHOLE
void RTM(states)(const RTM(qp_t) *qp, const real *z, real *X)
{   /* x_n = M_n z + m_n from the whole maps */
    const int N = qp->ne + NC;
    for (int n = 0; n <= N; ++n)
        for (int i = 0; i < NX; ++i) {
            const real *row = &qp->M[(n * NX + i) * NZ];
            real s = qp->m[n * NX + i];
            for (int c = 0; c < NZ; ++c) s += row[c] * z[c];
            X[n * NX + i] = s;
        }
}
#else
void RTM(states)(const RTM(qp_t) *qp, const real *z, real *X)
{   /* M_n z through the stage Jacobians: e_0 = x_{k-ne}, e_{n+1} = A_n e_n + E_n v_n */
    const int ne = qp->ne, N = RTM_NNODE > 1 ? ne + NC : 0;
    real e[NX], t[NX];
    for (int i = 0; i < NX; ++i) {
        e[i] = z[i];
        X[i] = qp->m[i] + e[i];
    }
    for (int n = 0; n < N; ++n) {
        const real *A = &qp->SA[n * NX * NX], *B = stage_B(qp, n, ne), *v = &z[stage_col(n, ne)];
        for (int i = 0; i < NX; ++i) {
            real s = 0;
            for (int k = 0; k < NX; ++k) s += A[i + k * NX] * e[k];
            if (B)
                for (int k = 0; k < NU; ++k) s += B[i + k * NX] * v[k];
            else
                s += v[i];
            t[i] = s;
        }
        for (int i = 0; i < NX; ++i) {
            e[i] = t[i];
            X[(n + 1) * NX + i] = qp->m[(n + 1) * NX + i] + e[i];
        }
    }
}
#endif

static real sqnorm_L(const real *L, const real *e, int n)
{
    real s = 0;
    for (int i = 0; i < n; ++i) {
        real t = 0;
        for (int k = 0; k < n; ++k) t += L[i * n + k] * e[k];
        s += t * t;
    }
    return s;
}

void RTM(costs)(const RTM(qp_t) *qp, const real *z, const real *X, const real *prior, real *psi)
{
    const int ne = qp->ne;
    real e[NX > NY ? (NX > NU ? NX : NU) : (NY > NU ? NY : NU)];   /* NWS <= NX (G full rank) */
    real pe = 0, pc = 0;
    for (int i = 0; i < NX; ++i) e[i] = z[i] - prior[i];
    pe += sqnorm_L(RTM_LP, e, NX);
    for (int j = 0; j < ne; ++j) pe += sqnorm_L(RTM(d_LQe), &z[IW0 + j * NWS], NWS);
    for (int j = 0; j <= ne; ++j) {
        for (int i = 0; i < NY; ++i) {
            real s = 0;                    /* C_j M_j z = C_j (x_j - m_j) */
            if (qp->mask[j * NY + i])
                for (int k = 0; k < NX; ++k)
                    s += qp->C[(j * NY + i) * NX + k] * (X[j * NX + k] - qp->m[j * NX + k]);
            e[i] = s - qp->rho[j * NY + i];
        }
        pe += sqnorm_L(RTM(d_LRe), e, NY);
    }
    for (int i = 0; i <= NC; ++i) {
        for (int c = 0; c < NX; ++c) e[c] = X[(ne + i) * NX + c] - RTM(ref_x)[i * NX + c];
        pc += sqnorm_L(i < NC ? RTM(d_LQc) : RTM(d_LS), e, NX);
    }
    for (int i = 0; i < NC; ++i) {
        for (int c = 0; c < NU; ++c) e[c] = z[IU0 + RTM_UBLK(i) * NU + c] - RTM(ref_u)[i * NU + c];
        pc += sqnorm_L(RTM(d_LRc), e, NU);
    }
#if RTM_HAS_RD
    for (int i = 0; i < NB; ++i) {         /* between blocks */
        for (int c = 0; c < NU; ++c)
            e[c] = z[IU0 + i * NU + c] - (i ? z[IU0 + (i - 1) * NU + c] : qp->u_prev[c]);
        pc += sqnorm_L(RTM(d_LRd), e, NU);
    }
#endif
    psi[0] = pe;
    psi[1] = pc;
}

#endif /* !RTM_QP_RICCATI */
