/*
 * rtm_internal.h -- internal declarations of the rtmhempc C runtime.
 *
 * The runtime (this directory) is hand-written and identical for every
 * generated controller; everything problem-specific comes from the generated
 * "rtm_config.h" (which includes <prefix>config.h: dimensions, the `real`
 * typedef, RTM_PREFIX) and the constant arrays of <prefix>data.c.
 * Every exported symbol goes through RTM(name) = <prefix>name.
 */
#ifndef RTM_INTERNAL_H
#define RTM_INTERNAL_H

#include <math.h>
#include <stdint.h>
#include "rtm_config.h"
#if RTM_USES_OSQP
#include "osqp.h"
#endif

#define RTM_CAT_(a, b) a##b
#define RTM_CAT(a, b) RTM_CAT_(a, b)
#define RTM(name) RTM_CAT(RTM_PREFIX, name)

/* row kinds of the fixed constraint pattern (RTM_ROW_XE ... RTM_ROW_PIN): generated into
 * <prefix>config.h from rtmhempc.contract.ROW_KINDS */

/* run-time boxes (rtm_bounds.c): the current lower/upper sides of x, u, du (+-RTM_INF: none) */
enum { RTM_BOX_X = 0, RTM_BOX_U = 1, RTM_BOX_DU = 2 };
const real *RTM(box_lower)(int box);
const real *RTM(box_upper)(int box);

/* RTM_ROLE (<prefix>config.h): 0 the simultaneous QP; the independent scheme's 1 MHE (Nc = 0,
 * phi = 1) and 2 MPC (Ne = 0, phi = 0, x_k pinned), condense.Condenser's roles */
#define RTM_ROLE_SIMULTANEOUS 0
#define RTM_ROLE_ESTIMATION 1
#define RTM_ROLE_CONTROL 2

#define RTM_NNODE (RTM_NE + RTM_NC + 1)
/* RTM_NK (<prefix>config.h) components of x_n keep their row of the state map M_n: all of them
 * when a V box (rows C_j M_j) or the worst case (its coupling) reads whole maps, else the boxed
 * ones (the state rows of A); lean: fewer than nx */
#define RTM_M_LEAN (RTM_NK < RTM_NX)
#if RTM_M_LEAN && RTM_WORST_CASE
#error "the worst case reads whole state maps (RTM_NK = RTM_NX)"
#endif
#if !RTM_M_WHOLE && (RTM_HAS_G || RTM_BLOCKED)
#error "the backward condensing takes E_n = I, one input block per stage: RTM_M_WHOLE"
#endif

#if RTM_USE_FLOAT
#define RTM_SQRT sqrtf
#define RTM_FABS fabsf
#else
#define RTM_SQRT sqrt
#define RTM_FABS fabs
#endif

/* Dense kernels of the runtime's inner loops, unrolled by four: the loop overhead of the
 * plain loops (compare, branch, index) was half of their instructions at -O2. */
/* controllers.out_of_reach for one state: finite and within the box [lo, hi] widened by its
 * width on each side (a zero width by max(1, |lo|)) */
static inline int rtm_reachable(real v, real lo, real hi)
{
    real w = hi - lo;
    if (!(w > 0)) w = RTM_FABS(lo) > 1 ? RTM_FABS(lo) : 1;
    return v >= lo - w && v <= hi + w;
}

static inline real rtm_dot(const real *restrict a, const real *restrict b, int n)
{
    real s0 = 0, s1 = 0, s2 = 0, s3 = 0;
    int k = 0;
    for (; k + 4 <= n; k += 4) {
        s0 += a[k] * b[k];
        s1 += a[k + 1] * b[k + 1];
        s2 += a[k + 2] * b[k + 2];
        s3 += a[k + 3] * b[k + 3];
    }
    for (; k < n; ++k) s0 += a[k] * b[k];
    return (s0 + s1) + (s2 + s3);
}

/* Lower Cholesky factor L L' = A - shift I of a symmetric n x n A (row-major, lower triangle
 * read; L's upper triangle zeroed); 0 when A - shift I is not positive definite or not finite.
 * With shift = tau it tests lambda_min(A) > tau (the worst case's concavity). */
static inline int rtm_chol(const real *A, real shift, real *L, int n)
{
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j <= i; ++j) {
            real s = A[i * n + j] - (i == j ? shift : 0);
            for (int k = 0; k < j; ++k) s -= L[i * n + k] * L[j * n + k];
            if (i == j) {
                if (!(s > 0) || !(s < (real)RTM_INF)) return 0;   /* also NaN, Inf */
                L[i * n + i] = RTM_SQRT(s);
            } else {
                L[i * n + j] = s / L[j * n + j];
            }
        }
        for (int j = i + 1; j < n; ++j) L[i * n + j] = 0;
    }
    return 1;
}

/* One stage of the model (CasADi): xn = F(x, u, p) and its column-major Jacobians A, B */
static inline void rtm_stage_eval(const real *x, const real *u, const real *p, real *xn, real *A,
                                  real *B)
{
    static const casadi_real *arg[RTM_STAGE_SZ_ARG];
    static casadi_real *res[RTM_STAGE_SZ_RES];
    static casadi_int iw[RTM_STAGE_SZ_IW > 0 ? RTM_STAGE_SZ_IW : 1];
    static casadi_real w[RTM_STAGE_SZ_W > 0 ? RTM_STAGE_SZ_W : 1];
    arg[0] = x;
    arg[1] = u;
    arg[2] = p;                            /* known parameters (NULL: none) */
    res[0] = xn;
    res[1] = A;
    res[2] = B;
    RTM_STAGE(arg, res, iw, w, 0);
}

/* The output map (CasADi): hx = h(x, u, p) and its column-major Jacobian C = dh/dx */
static inline void rtm_output_eval(const real *x, const real *u, const real *p, real *hx, real *C)
{
    static const casadi_real *arg[RTM_OUTPUT_SZ_ARG];
    static casadi_real *res[RTM_OUTPUT_SZ_RES];
    static casadi_int iw[RTM_OUTPUT_SZ_IW > 0 ? RTM_OUTPUT_SZ_IW : 1];
    static casadi_real w[RTM_OUTPUT_SZ_W > 0 ? RTM_OUTPUT_SZ_W : 1];
    arg[0] = x;
    arg[1] = u;
    arg[2] = p;
    res[0] = hx;
    res[1] = C;
    RTM_OUTPUT(arg, res, iw, w, 0);
}

/* y += alpha x */
static inline void rtm_axpy(real *restrict y, const real *restrict x, real alpha, int n)
{
    int k = 0;
    for (; k + 4 <= n; k += 4) {
        y[k] += alpha * x[k];
        y[k + 1] += alpha * x[k + 1];
        y[k + 2] += alpha * x[k + 2];
        y[k + 3] += alpha * x[k + 3];
    }
    for (; k < n; ++k) y[k] += alpha * x[k];
}

/* y = (((y - a0 x0) - a1 x1) - a2 x2) - a3 x3: four rank-1 updates in one pass over y (the
 * blocked Cholesky's trailing update: one load and store of y per four products; the same
 * roundings as four rtm_axpy calls) */
static inline void rtm_axpy4(real *restrict y, const real *restrict x0, const real *restrict x1,
                             const real *restrict x2, const real *restrict x3, const real *a,
                             int n)
{
    const real a0 = a[0], a1 = a[1], a2 = a[2], a3 = a[3];
    int k = 0;
    for (; k + 4 <= n; k += 4) {         /* unrolled as rtm_axpy */
        y[k] = y[k] - a0 * x0[k] - a1 * x1[k] - a2 * x2[k] - a3 * x3[k];
        y[k + 1] = y[k + 1] - a0 * x0[k + 1] - a1 * x1[k + 1] - a2 * x2[k + 1] - a3 * x3[k + 1];
        y[k + 2] = y[k + 2] - a0 * x0[k + 2] - a1 * x1[k + 2] - a2 * x2[k + 2] - a3 * x3[k + 2];
        y[k + 3] = y[k + 3] - a0 * x0[k + 3] - a1 * x1[k + 3] - a2 * x2[k + 3] - a3 * x3[k + 3];
    }
    for (; k < n; ++k) y[k] = y[k] - a0 * x0[k] - a1 * x1[k] - a2 * x2[k] - a3 * x3[k];
}

/* short names for the runtime's own .c files (not exported: the public header does not include this) */
#define NX RTM_NX
#define NU RTM_NU
#define NUB (RTM_NU > 0 ? RTM_NU : 1)   /* arrays sized by nu: one entry when nu = 0 (C99) */
#define NY RTM_NY
#define NE RTM_NE
#define NC RTM_NC
#define NZ RTM_NZ
#define IW0 RTM_IW0
#define IU0 RTM_IU0
#define NWS RTM_NWS     /* noise components per stage (Problem(G=...); NX without) */
#define NB RTM_NB       /* input blocks (Problem(u_blocks=...); NC without) */

/* ---- constant data (<prefix>data.c) ---- */
extern const real RTM(d_LP)[RTM_NX * RTM_NX];     /* sqrt(P0^-1) */
extern const real RTM(d_LQe)[RTM_NWS * RTM_NWS];
#if RTM_HAS_G
extern const real RTM(d_G)[RTM_NX * RTM_NWS];    /* noise channels: x+ = F(x, u) + G w */
#endif
#if RTM_BLOCKED
extern const int32_t RTM(d_u_block)[RTM_NC];     /* input block of each control stage */
extern const int32_t RTM(d_u_start)[RTM_NB];     /* first control stage of each block */
#define RTM_UBLK(i) ((int)RTM(d_u_block)[i])
#define RTM_USTART(b) ((int)RTM(d_u_start)[b])
#else
#define RTM_UBLK(i) (i)
#define RTM_USTART(b) (b)
#endif
extern const real RTM(d_LRe)[RTM_NY * RTM_NY];
extern const real RTM(d_LQc)[RTM_NX * RTM_NX];
extern const real RTM(d_LRc)[];
extern const real RTM(d_LS)[RTM_NX * RTM_NX];
extern const real RTM(d_Rd)[], RTM(d_LRd)[];   /* input rate (zero: none) */
extern const real RTM(d_x_ref)[RTM_NX];   /* initial set point (unweighted states: 0) */
extern const real RTM(d_u_ref)[];
extern const real RTM(d_x_lo)[RTM_NX], RTM(d_x_up)[RTM_NX];   /* x_bounds, +-RTM_INF when absent */
extern const int32_t RTM(d_x_w)[RTM_NX];         /* 1: state weighted (x_ref not NaN at generation) */
extern const real RTM(d_box_lo)[RTM_NX], RTM(d_box_hi)[RTM_NX];   /* nominal rollout box */
extern const real RTM(d_u_lo)[], RTM(d_u_up)[];     /* +-RTM_INF when absent */
extern const real RTM(d_du_lo)[], RTM(d_du_up)[];
extern const real RTM(d_row_lo)[RTM_MBUF], RTM(d_row_up)[RTM_MBUF];
extern const int32_t RTM(d_row_kind)[RTM_MBUF], RTM(d_row_node)[RTM_MBUF];
extern const int32_t RTM(d_row_comp)[RTM_MBUF], RTM(d_row_col)[RTM_MBUF];
extern const int32_t RTM(d_A_p)[RTM_NZ + 1];
extern const rtm_idx RTM(d_A_i)[RTM_NNZA_BUF];
/* A by rows, each row a contiguous column range [A_c0, A_c1) stored at A_off; A_pos[p] = where
 * CSC entry p goes (rtm_linsys.c) */
extern const int32_t RTM(d_A_c0)[RTM_MBUF], RTM(d_A_c1)[RTM_MBUF], RTM(d_A_off)[RTM_MBUF];
extern const int32_t RTM(d_A_pos)[RTM_NNZA_BUF];
#if !RTM_QP_RICCATI
extern const rtm_idx RTM(d_dual_map)[(RTM_NE + 1) * RTM_MBUF];
#endif
extern const int32_t RTM(d_mslot)[RTM_NX];   /* row of component c in a node's kept rows (-1: none) */

/* ---- arrival cost (rtm_arrival.c): the weight P^-1 = LP' LP read by the condensing ---- */
#if RTM_ARRIVAL
extern const real RTM(d_P0)[RTM_NX * RTM_NX];    /* P0 = (P0^-1)^-1 */
extern const real RTM(d_Qinv)[RTM_NX * RTM_NX];  /* Qe^-1, Re^-1: the EKF's covariances */
extern const real RTM(d_Rinv)[RTM_NY * RTM_NY];
extern real RTM(arrival_L)[RTM_NX * RTM_NX];     /* in RAM, updated when the window moves */
#define RTM_LP RTM(arrival_L)
/* One EKF (or adaptive) step at the smoothed first node; returns fault bits (0 when done).
 * u_held: the input held when y (node 0) was sampled (the output map's u). */
int RTM(arrival_update)(const real *x_first, const real *u_first, const real *u_held,
                        const real *prior, const real *y, const unsigned char *mask);
#else
#define RTM_LP RTM(d_LP)
#endif
void RTM(arrival_init)(void);

#if RTM_QP_DAQP
/* ---- DAQP layout (rtm_daqp.c): DAQP constraint i < NZ is the bound of z_i, from condenser row
 * daqp_brow[i] (-1: none); general row j is condenser row daqp_grow[j], and condenser row r is general row
 * daqp_gidx[r] (-1: a bound row); daqp_status[ef - RTM_DAQP_EF_MIN] =
 * the RTM_QP_* status of DAQP exit flag ef (qp._DAQP_STATUS) ---- */
extern const rtm_idx RTM(d_daqp_brow)[RTM_NZ], RTM(d_daqp_grow)[RTM_DAQP_MGBUF];
extern const rtm_idx RTM(d_daqp_gidx)[RTM_MBUF];
extern const int32_t RTM(d_daqp_bpos)[RTM_NZ];   /* CSC entry of z_i's bound row (-1: none) */
extern const int32_t RTM(d_daqp_status)[RTM_DAQP_EF_MAX - RTM_DAQP_EF_MIN + 1];
#elif RTM_USES_OSQP
/* ---- OSQP workspace (osqp/<prefix>qp_workspace.c) ---- */
extern OSQPSolver RTM(qp_solver);
#endif

#if RTM_SOFTEN && RTM_USES_OSQP
/* ---- softened QP (rtmhempc/soft.py): z_soft = [z; s+; s-], slack pair k on row k < RTM_NS ---- */
extern const real RTM(d_s_rate)[RTM_NSBUF];    /* L1 rate of slack pair k */
extern OSQPSolver RTM(sqp_solver);              /* osqp/<prefix>sqp_workspace.c */
#endif
#if RTM_SOFTEN && RTM_QP_DAQP
/* ---- softened QP through DAQP (soft.DAQPSoftCondenser): L1 rate of each row (0: hard) ---- */
extern const real RTM(d_soft_w)[RTM_MBUF];
#endif

/* ---- references of the control window, in RAM (<prefix>data.c; set by rtm_reference.c) ---- */
extern real RTM(ref_x)[(RTM_NC + 1) * RTM_NX];   /* x_ref of nodes k..k+Nc, row-major */
extern real RTM(ref_u)[RTM_NCUBUF];              /* u_ref of inputs k..k+Nc-1 */
#if RTM_ND
/* offset-free tracking (rtmhempc/augment.py): set_reference writes the user's references here;
 * ref_x/ref_u are the cost's, moved to the steady-state target x_ref + Tx d_hat, u_ref + Tu d_hat
 * of the estimated disturbance d_hat (the last entries of x_hat) at every step */
extern real RTM(ref_xu)[(RTM_NC + 1) * RTM_NX];
extern real RTM(ref_uu)[RTM_NCUBUF];
extern const real RTM(d_Tx)[RTM_NXP * RTM_ND];   /* row-major nxp x nd */
extern const real RTM(d_Tu)[RTM_NU * RTM_ND];    /* row-major nu x nd */
void RTM(apply_target)(const real *x_hat);
#endif

/* ---- known parameters (rtm_parameter.c): NULL pointers when RTM_NP = 0 ---- */
void RTM(parameter_reset)(void);              /* init(): no history, p = 0 */
void RTM(parameter_push)(void);               /* step: p_k joins the window (after the y push) */
void RTM(parameter_step_done)(void);          /* step: the preview is used up */
const real *RTM(p_node)(int j);               /* p of node j of the window (outputs) */
const real *RTM(p_stage)(int n, int ne);      /* p of stage n (past: the node's, control: preview) */

/* ---- condensed QP of one step (rtm_condense.c) ---- */
typedef struct {
    int ne;
    real X[RTM_NNODE * RTM_NX];              /* nominal rollout */
    real M[RTM_MSTORE];                      /* x_n = M_n z + m_n: the rows of M_n that are
                                                read (components with a slot, d_mslot: NK of
                                                nx), NNODE x NK rows of nz (RTM_DAQP_M_SHARED:
                                                also DAQP's M = A R^-1 during a solve) */
#if RTM_M_LEAN
    real Mr[2 * RTM_NX * RTM_NZ];            /* M_n, M_{n+1} of the rollout, all nx rows */
#endif
    real m[RTM_NNODE * RTM_NX];
    real C[(RTM_NE + 1) * RTM_NY * RTM_NX];  /* C_j of the output nodes, row-major ny x nx
                                                (no copy of C_j M_j: RTM(cm), the cost) */
    real rho[(RTM_NE + 1) * RTM_NY];
    unsigned char mask[(RTM_NE + 1) * RTM_NY];
    real u_prev[NUB];                        /* u_{-1} of the input-rate term */
    real zbar[RTM_NZ];
    real H[RTM_HBUF];                        /* NZ x NZ, upper triangle used (and the
                                                softened QP's packed factor) */
    real g[RTM_NZ];
    real Px[RTM_NNZP_BUF];                   /* triu(H), CSC (the pattern is its prefix; OSQP
                                                only, else 1) */
    real Ax[RTM_AXBUF];                      /* A's CSC values (OSQP only: DAQP builds read
                                                 them through rtm_a, no copy) */
    real l[RTM_MBUF], u[RTM_MBUF];
    real SA[RTM_NSTAGE_BUF * RTM_NX * RTM_NX];   /* A_n = dF/dx of stage n (column-major) */
    real SB[(RTM_QP_RICCATI ? 1 : RTM_NCUBUF) * RTM_NX];   /* B_i = dF/du of control stage i
                                                (column-major; not in a structured tree) */
} RTM(qp_t);

/* Entry col of row i of C_j M_j (output node j <= ne): 0 for a masked output and past node j's
 * columns (x_{k-ne}, w_0..w_{j-1}) */
real RTM(cm)(const RTM(qp_t) *qp, int j, int i, int col);

/* The slack of V row (node, c) in Psi_E's residual LRe (y - C x) (column c of LRe at that node,
 * both softened QPs): its coupling with z's column col, sum_i (LRe C M)_{i,col} LRe_{i,c}, and
 * with the residual, sum_i LRe_{i,c} (LRe rho)_i */
real RTM(v_slack_z)(const RTM(qp_t) *qp, int node, int c, int col);
real RTM(v_slack_r)(const RTM(qp_t) *qp, int node, int c);

/* Value of A's CSC entry p (column col) in the fixed pattern: a state row is a row of the state
 * map M (x_est at its node while it is in the window, x_ctl/x_term at node ne + node), a V row a
 * row of C M (while in the window), every other row a static +-1 (Condenser.build) */
/* Kept row of component c of the state map M_n (c has a slot) */
static inline real *rtm_mrow(RTM(qp_t) *qp, int n, int c)
{
    return &qp->M[(n * RTM_NK + RTM(d_mslot)[c]) * NZ];
}

static inline real rtm_a(const RTM(qp_t) *qp, int p, int col)
{
    const int r = RTM(d_A_i)[p];
    const int node = RTM(d_row_node)[r], c = RTM(d_row_comp)[r], ne = qp->ne;
    const real *M = qp->M;
    switch (RTM(d_row_kind)[r]) {
    case RTM_ROW_XE: return node <= ne ? M[(node * RTM_NK + RTM(d_mslot)[c]) * NZ + col] : 0;
    case RTM_ROW_XC:
    case RTM_ROW_XT: return M[((ne + node) * RTM_NK + RTM(d_mslot)[c]) * NZ + col];
    case RTM_ROW_V: return node <= ne ? RTM(cm)(qp, node, c, col) : 0;
    default: return col == RTM(d_row_col)[r] ? 1 : -1;
    }
}

/* The sides (lo, up) of dense-pattern row r: the run-time boxes (rtm_bounds.c) on the state rows
 * of both windows, the input and input-rate rows; the other rows as generated */
static inline void rtm_row_bounds(int r, real *lo, real *up)
{
    const int kind = RTM(d_row_kind)[r], c = RTM(d_row_comp)[r];
    const int box = kind == RTM_ROW_XE || kind == RTM_ROW_XC ? RTM_BOX_X :
                    (kind == RTM_ROW_U ? RTM_BOX_U : (kind == RTM_ROW_DU ? RTM_BOX_DU : -1));
    *lo = box >= 0 ? RTM(box_lower)(box)[c] : RTM(d_row_lo)[r];
    *up = box >= 0 ? RTM(box_upper)(box)[c] : RTM(d_row_up)[r];
}

/* Start of a step's QP (both paths): qp's ne, u_prev and zbar from the nominal, whose first
 * node x0c is x0bar clipped into the state box */
static inline void rtm_nominal_start(RTM(qp_t) *qp, int ne, const real *x0bar, const real *wbar,
                                     const real *ubar, const real *u_prev, real *x0c)
{
    qp->ne = ne;
    for (int i = 0; i < RTM_NU; ++i) qp->u_prev[i] = u_prev[i];   /* the rate term's u_{-1} */
    for (int i = 0; i < RTM_NX; ++i) {
        real v = x0bar[i];
        v = v < RTM(d_box_lo)[i] ? RTM(d_box_lo)[i] : v;
        x0c[i] = v > RTM(d_box_hi)[i] ? RTM(d_box_hi)[i] : v;
    }
    for (int i = 0; i < RTM_NZ; ++i) qp->zbar[i] = 0;
    for (int i = 0; i < RTM_NX; ++i) qp->zbar[i] = x0c[i];
#if RTM_NE > 0
    for (int i = 0; i < ne * NWS; ++i) qp->zbar[RTM_IW0 + i] = wbar[i];
#else
    (void)wbar;
#endif
    for (int b = 0; b < NB; ++b)           /* a block's nominal input: its first stage's */
        for (int i = 0; i < RTM_NU; ++i) qp->zbar[RTM_IU0 + b * RTM_NU + i] = ubar[RTM_USTART(b) * RTM_NU + i];
}

/* Linearise along the nominal (x0bar, wbar, ubar) and condense (Condenser.build). U: the
 * applied inputs of the ne past stages; Uo: the ne+1 inputs held at the output nodes. */
void RTM(condense)(RTM(qp_t) *qp, int ne, const real *x0bar, const real *wbar, const real *ubar,
                   const real *Y, const unsigned char *mask, const real *U, const real *Uo,
                   const real *prior, const real *u_prev);
/* States of all ne+Nc+1 nodes at z. */
void RTM(states)(const RTM(qp_t) *qp, const real *z, real *X);
/* (Psi_E, Psi_C) of the LTV model at z, given the states X at z. */
void RTM(costs)(const RTM(qp_t) *qp, const real *z, const real *X, const real *prior, real *psi);

void RTM(worst_case_init)(void);
#if RTM_WORST_CASE
/* ---- worst-case disturbances (rtm_worstcase.c) ---- */
extern const real RTM(d_Qwc)[RTM_NWS * RTM_NWS];
#if RTM_WC_BOX
extern const real RTM(d_wc_lo)[RTM_NW], RTM(d_wc_up)[RTM_NW];   /* the maximiser's box */
extern const int32_t RTM(d_wc_ip)[], RTM(d_wc_im)[];   /* w with an upper/lower side */
#endif
/* Add the closed-form maximiser to qp's H, g, Px; returns fault bits. */
int RTM(worst_case_build)(RTM(qp_t) *qp);
/* After the solve: w*(z) when solved, Psi_C += its terms; the accessor reports w if report. */
void RTM(worst_case_finish)(const RTM(qp_t) *qp, const real *z, const real *X, int solved,
                            int report, real *psi);
#endif

#if RTM_QP_RICCATI
/* ---- the structured path (rtm_riccati.c): the multistage QP of one window ---- */
/* Linearise along the nominal and keep the stages (stages.StageCondenser.build); sets qp's
 * ne, X (the nominal), zbar, u_prev. */
void RTM(riccati_build)(RTM(qp_t) *qp, int ne, const real *x0bar, const real *wbar,
                        const real *ubar, const real *Y, const unsigned char *mask, const real *U,
                        const real *Uo, const real *prior, const real *u_prev);
/* 1 when the stage data is finite (controllers._finite_qp) */
int RTM(riccati_finite)(void);
/* Solve the hard (soft = 0) or softened (1) stage QP: z, the iterations and the violation (sum
 * of the soft sides' slacks); an RTM_QP_* status. */
int RTM(riccati_solve)(int soft, real *z, int *iterations, real *violation);
/* States of all nodes at z and (Psi_E, Psi_C) of the LTV model there. */
void RTM(riccati_states)(const real *z, real *X);
int RTM(riccati_iterate_in_reach)(int nest);
void RTM(riccati_costs)(const real *z, const real *X, real *psi);
#endif

#if RTM_QP_DAQP
/* Back to the initial (empty) DAQP workspace. */
void RTM(daqp_reset)(void);
/* Solve qp with DAQP given H's upper Cholesky factor U in qp->H (rows of NZ, as factor_H
 * leaves it; qp->H is scratch afterwards) and diag(H); y0 (m) = the shifted duals (zeros: cold). Writes z (nz), y (m, the condenser's
 * rows, OSQP's sign convention) and the iterations; returns an RTM_QP_* status. */
int RTM(daqp_solve)(RTM(qp_t) *qp, const real *hdiag, const real *y0, real *z, real *y,
                    int *iterations);
#if RTM_NTH > 0
/* Solve the Huber QP of qp (rtm_huber.c: the outlier parts), given H itself in qp->H (rows of
 * NZ; scratch afterwards), warm: y0 the hard rows' shifted duals, yt0 the outlier rows', start
 * their DAQP sense bits; z, y, yt (the outlier rows' duals), t (the parts); an RTM_QP_* status. */
int RTM(daqp_solve_huber)(RTM(qp_t) *qp, const real *y0, const real *yt0, const int *start,
                          real *z, real *y, real *yt, real *t, int *iterations);
#endif
#if RTM_SOFTEN
/* Solve the softened QP of qp (soft.DAQPSoftCondenser) cold, given H itself in qp->H (rows of
 * NZ; scratch afterwards): z, y (the hard rows' duals), the iterations and the violation (sum
 * of the slacks); returns an RTM_QP_* status. */
int RTM(daqp_solve_soft)(RTM(qp_t) *qp, real *z, real *y, int *iterations, real *violation);
#endif
#endif

/* ---- the Huber measurement cost (rtm_huber.c; RTM_NTH outlier parts, 0: least squares) ---- */
void RTM(huber_reset)(void);
#if RTM_NTH > 0
extern const real RTM(d_hub_rate)[RTM_NY];   /* phi c_i, c_i = 2 Re_ii delta_i: the QP's rate */
extern const real RTM(d_hub_cost)[RTM_NY];   /* c_i: Psi_E's */
/* the outlier rows' warm duals for this step (before the solve) */
void RTM(huber_shift)(int have_dual, int ne_prev, int ne);
/* every part's Schweppe factor sqrt(1 - h_q) from H's factor U in qp->H (after factor_H) */
void RTM(huber_leverage)(const RTM(qp_t) *qp);
/* the QP's L1 rate of part q this step (d_hub_rate times its factor) */
real RTM(huber_rate)(int q);
/* 1 when every part's pull at z (the least-squares QP's unconstrained minimiser) is within
 * its rate; then, if feasible, the shortcut's solution has t = 0, else its duals start DAQP */
int RTM(huber_inliers)(const RTM(qp_t) *qp, const real *z, int feasible);
/* the Huber QP through DAQP (H itself in qp->H): z, y (the hard rows' duals), iterations */
int RTM(huber_solve)(RTM(qp_t) *qp, const real *y0, real *z, real *y, int *iterations);
/* the outlier parts and their duals of a softened solve (its first RTM_NTH slacks) */
void RTM(huber_softened)(const real *t, const real *yt);
/* Psi_E += the outlier parts' share (psi from RTM(costs) of the same z) */
void RTM(huber_costs)(const RTM(qp_t) *qp, const real *z, real *psi);
#endif

#endif
