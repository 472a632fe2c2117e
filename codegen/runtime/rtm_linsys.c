/*
 * rtm_linsys.c -- dense reduced-KKT solver for the hard QP's OSQP workspace
 * (see rtm_linsys.h). Compiled to nothing unless RTM_LINSYS_DENSE.
 *
 * OSQP hands over its scaled P (upper triangle) and A through the owner
 * workspace; rho per row follows OSQP's rho_vec (or the scalar rho), loaded by
 * update_rho_vec: RTM(init) calls osqp_update_rho before any step, so the first
 * factorisation always has it (without it factor() and solve() fail, never guess).
 * A is kept by rows in profile form (each row's column range stored densely,
 * no index loads in the inner loops). Per factorisation:
 * sum_r len(r)^2 / 2 + nz^3 / 6 multiply-adds; per solve: 2 sum_r len(r) + nz^2.
 */
#include <math.h>
#include "rtm_internal.h"

#if RTM_LINSYS_DENSE
#include "rtm_linsys.h"

static void load_rho(rtm_dense_linsys *s, const OSQPFloat *rho_vec, OSQPFloat rho_sc)
{
    for (OSQPInt r = 0; r < s->m; ++r) s->rho[r] = rho_vec ? rho_vec[r] : rho_sc;
    s->have_rho = 1;
}

/* L L' = P + sigma I + A' diag(rho) A; 0 on success, 1 if not positive definite */
static OSQPInt factor(rtm_dense_linsys *s)
{
    const OSQPWorkspace *work = s->owner->work;
    const OSQPCscMatrix *P = work->data->P->csc, *A = work->data->A->csc;
    const OSQPInt n = s->n, m = s->m;
    /* local copies: the stores into L would otherwise reload every struct field */
    const OSQPInt *restrict Pp = P->p, *restrict Pi = P->i;
    const OSQPFloat *restrict Px = P->x, *restrict Ax = A->x, *restrict rho = s->rho;
    const int32_t *restrict c0 = s->c0, *restrict c1 = s->c1, *restrict off = s->off;
    const int32_t *restrict pos = s->pos;
    OSQPFloat *restrict L = s->L, *restrict dinv = s->dinv, *restrict prof = s->prof;
    const OSQPFloat sigma = s->owner->settings->sigma;

    if (!s->have_rho) return 1;              /* never reached through RTM(init): see the header */
    for (OSQPInt p = 0; p < A->p[n]; ++p) prof[pos[p]] = Ax[p];
    for (OSQPInt i = 0; i < n * n; ++i) L[i] = 0;
    for (OSQPInt j = 0; j < n; ++j)                      /* triu(P) into the lower triangle */
        for (OSQPInt p = Pp[j]; p < Pp[j + 1]; ++p)
            if (Pi[p] <= j) L[j * n + Pi[p]] += Px[p];
    for (OSQPInt j = 0; j < n; ++j) L[j * n + j] += sigma;
    for (OSQPInt r = 0; r < m; ++r) {                    /* + rho_r a_r a_r' on row r's range */
        const OSQPFloat *ar = prof + off[r] - c0[r];
        for (int32_t a = c0[r]; a < c1[r]; ++a)
            rtm_axpy(L + a * n + c0[r], ar + c0[r], rho[r] * ar[a], a - c0[r] + 1);
    }
    for (OSQPInt j = 0; j < n; ++j) {                    /* Cholesky, column by column */
        OSQPFloat *Lj = L + j * n;
        OSQPFloat d = Lj[j] - rtm_dot(Lj, Lj, (int)j);
        if (!(d > 0)) {
            s->factored = -1;
            return 1;
        }
        d = RTM_SQRT(d);
        Lj[j] = d;
        dinv[j] = (OSQPFloat)1 / d;
        for (OSQPInt i = j + 1; i < n; ++i) {
            OSQPFloat *Li = L + i * n;
            Li[j] = (Li[j] - rtm_dot(Li, Lj, (int)j)) * dinv[j];
        }
    }
    s->factored = 1;
    return 0;
}

/* b = [b_x; b_z] -> [x; A x] with (P + sigma I + A' diag(rho) A) x = b_x + A' diag(rho) b_z */
static OSQPInt solve(LinSysSolver *self, OSQPVectorf *b, OSQPInt admm_iter)
{
    rtm_dense_linsys *s = (rtm_dense_linsys *)self;
    const OSQPInt n = s->n, m = s->m;
    (void)admm_iter;
    if (s->factored != 1) return 1;
    {
        const OSQPFloat *restrict L = s->L, *restrict dinv = s->dinv, *restrict rho = s->rho;
        const OSQPFloat *restrict prof = s->prof;
        const int32_t *restrict c0 = s->c0, *restrict c1 = s->c1, *restrict off = s->off;
        OSQPFloat *restrict x = b->values, *restrict z = b->values + n;
        for (OSQPInt r = 0; r < m; ++r)                 /* x = b_x + A' diag(rho) b_z */
            rtm_axpy(x + c0[r], prof + off[r], rho[r] * z[r], c1[r] - c0[r]);
        for (OSQPInt i = 0; i < n; ++i)                  /* L y = x */
            x[i] = (x[i] - rtm_dot(L + i * n, x, (int)i)) * dinv[i];
        for (OSQPInt i = n - 1; i >= 0; --i) {           /* L' x = y */
            const OSQPFloat xi = x[i] * dinv[i];
            x[i] = xi;
            rtm_axpy(x, L + i * n, -xi, (int)i);
        }
        for (OSQPInt r = 0; r < m; ++r)                 /* z = A x */
            z[r] = rtm_dot(prof + off[r], x + c0[r], c1[r] - c0[r]);
    }
    return 0;
}

static const char *name(LinSysSolver *self)
{
    (void)self;
    return "dense reduced-KKT Cholesky (rtmhempc)";
}

static void update_settings(LinSysSolver *self, const OSQPSettings *settings)
{
    (void)self;
    (void)settings;
}

static void warm_start(LinSysSolver *self, const OSQPVectorf *x)
{
    (void)self;
    (void)x;
}

static OSQPInt update_matrices(LinSysSolver *self, const OSQPMatrix *P, const OSQPInt *Px_idx,
                               OSQPInt P_n, const OSQPMatrix *A, const OSQPInt *Ax_idx, OSQPInt A_n)
{
    (void)P; (void)Px_idx; (void)P_n; (void)A; (void)Ax_idx; (void)A_n;
    return factor((rtm_dense_linsys *)self);   /* the owner's data already holds the new values */
}

static OSQPInt update_rho_vec(LinSysSolver *self, const OSQPVectorf *rho_vec, OSQPFloat rho_sc)
{
    rtm_dense_linsys *s = (rtm_dense_linsys *)self;
    load_rho(s, s->owner->settings->rho_is_vec ? rho_vec->values : OSQP_NULL, rho_sc);
    return factor(s);
}

static OSQPFloat qp_L[RTM_NZ * RTM_NZ], qp_dinv[RTM_NZ], qp_rho[RTM_MBUF], qp_prof[RTM_PROF];

rtm_dense_linsys RTM(qp_dense) = {
    {.type = OSQP_DIRECT_SOLVER, .name = &name, .solve = &solve, .update_settings = &update_settings,
     .warm_start = &warm_start, .update_matrices = &update_matrices,
     .update_rho_vec = &update_rho_vec, .nthreads = 1},
    &RTM(qp_solver), RTM_NZ, RTM_M, qp_L, qp_dinv, qp_rho, qp_prof,
    RTM(d_A_c0), RTM(d_A_c1), RTM(d_A_off), RTM(d_A_pos), 0, 0,
};
#endif
