/*
 * rtm_arrival.c -- the arrival-cost update of rtmhempc/arrival.py in C
 * (arrival="ekf" | "adaptive"; RTM_ARRIVAL 1 | 2).
 *
 * The covariance P of x_{k-Ne} lives in RAM; the condensing reads the arrival weight
 * P^-1 through its factor LP (LP' LP = P^-1, RTM_LP in rtm_internal.h). When the window
 * start moves, one EKF step at the smoothed first node x_s = x_{k-Ne|k}:
 *
 *     C = dh/dx(x_s),  A = dF/dx(x_s, u_{k-Ne})
 *     S = C P C' + Re^-1,   K = P C' S^-1                (masked rows of y only)
 *     P+ = (I - K C) P (I - K C)' + K Re^-1 K'           (Joseph form: stays PSD in float)
 *     P- = A P+ A' / lambda + Qe^-1
 *     P  = V clip(eig(P-), p_min, p_max) V'
 *
 * with lambda = 1 ("ekf") or, "adaptive", the variable forgetting factor
 * lambda = max(lambda_min, dead_zone / rho) outside the dead zone rho <= dead_zone,
 * rho = eps' S^-1 eps / m, eps = y_{k-Ne} - h(prior). Every product is symmetrised.
 * The clip is skipped when Cholesky shows p_min I < P < p_max I already; otherwise a
 * cyclic Jacobi eigenvalue sweep with at most RTM_JACOBI_SWEEPS sweeps. LP = L^-1 from
 * the Cholesky factor P = L L' (no explicit inverse of P). A step whose result is not
 * finite or not positive definite keeps the previous P and reports
 * RTM_FAULT_ARRIVAL_NONFINITE.
 * Static storage only; no allocation, no recursion.
 */
#include <math.h>
#include "rtm_internal.h"

#if RTM_ARRIVAL

#define RTM_JACOBI_SWEEPS 30
#if RTM_USE_FLOAT
#define JACOBI_TOL 1e-14f          /* off-diagonal / diagonal sums of squares at convergence */
#else
#define JACOBI_TOL 1e-30
#endif

real RTM(arrival_L)[NX * NX];      /* LP: lower triangular, LP' LP = P^-1 */
static real P[NX * NX];            /* covariance of x_{k-Ne} */

/* X = L^-1 (lower triangular), by forward substitution column by column */
static void lower_inverse(const real *L, real *X, int n)
{
    for (int c = 0; c < n; ++c)
        for (int i = 0; i < n; ++i) {
            real s = i == c ? 1 : 0;
            if (i < c) { X[i * n + c] = 0; continue; }
            for (int k = c; k < i; ++k) s -= L[i * n + k] * X[k * n + c];
            X[i * n + c] = s / L[i * n + i];
        }
}

/* b := (L L')^-1 b */
static void chol_solve(const real *L, real *b, int n)
{
    for (int i = 0; i < n; ++i) {
        real s = b[i];
        for (int k = 0; k < i; ++k) s -= L[i * n + k] * b[k];
        b[i] = s / L[i * n + i];
    }
    for (int i = n - 1; i >= 0; --i) {
        real s = b[i];
        for (int k = i + 1; k < n; ++k) s -= L[k * n + i] * b[k];
        b[i] = s / L[i * n + i];
    }
}

static void symmetrise(real *A, int n)
{
    for (int i = 0; i < n; ++i)
        for (int j = i + 1; j < n; ++j) {
            const real v = (real)0.5 * (A[i * n + j] + A[j * n + i]);
            A[i * n + j] = A[j * n + i] = v;
        }
}

/* out = X A X' (X: r x n, A: n x n symmetric), r <= NX */
static void congruence(const real *X, const real *A, real *out, int r, int n)
{
    real T[NX * NX];
    for (int i = 0; i < r; ++i)
        for (int j = 0; j < n; ++j) {
            real s = 0;
            for (int k = 0; k < n; ++k) s += X[i * n + k] * A[k * n + j];
            T[i * n + j] = s;
        }
    for (int i = 0; i < r; ++i)
        for (int j = 0; j < r; ++j) {
            real s = 0;
            for (int k = 0; k < n; ++k) s += T[i * n + k] * X[j * n + k];
            out[i * r + j] = s;
        }
}

/* 1 when A - shift I is positive definite (scratch L) */
static int above(const real *A, real shift, real sign)
{
    real B[NX * NX], L[NX * NX];
    for (int i = 0; i < NX * NX; ++i) B[i] = sign * A[i];
    for (int i = 0; i < NX; ++i) B[i * NX + i] -= shift;
    return rtm_chol(B, 0, L, NX);
}

/* P := V clip(eig(P), lo, hi) V' (P symmetric): cyclic Jacobi rotations, bounded sweeps */
static void clip_eig(real *A, real lo, real hi)
{
    real V[NX * NX];
    if (above(A, lo, 1) && above(A, -hi, -1)) return;   /* lo I < P < hi I: nothing to clip */
    for (int i = 0; i < NX * NX; ++i) V[i] = 0;
    for (int i = 0; i < NX; ++i) V[i * NX + i] = 1;
    for (int sweep = 0; sweep < RTM_JACOBI_SWEEPS; ++sweep) {
        real off = 0, diag = 0;
        for (int p = 0; p < NX; ++p) {
            diag += A[p * NX + p] * A[p * NX + p];
            for (int q = p + 1; q < NX; ++q) off += A[p * NX + q] * A[p * NX + q];
        }
        if (!(off > 0) || off <= JACOBI_TOL * diag) break;
        for (int p = 0; p < NX - 1; ++p)
            for (int q = p + 1; q < NX; ++q) {
                const real apq = A[p * NX + q];
                real t, c, s, theta;
                if (apq == 0) continue;
                theta = (A[q * NX + q] - A[p * NX + p]) / (2 * apq);
                t = (theta >= 0 ? 1 : -1) / (RTM_FABS(theta) + RTM_SQRT(theta * theta + 1));
                c = 1 / RTM_SQRT(t * t + 1);
                s = t * c;
                for (int k = 0; k < NX; ++k) {      /* A := J' A J, columns p, q */
                    const real akp = A[k * NX + p], akq = A[k * NX + q];
                    A[k * NX + p] = c * akp - s * akq;
                    A[k * NX + q] = s * akp + c * akq;
                }
                for (int k = 0; k < NX; ++k) {      /* rows p, q */
                    const real apk = A[p * NX + k], aqk = A[q * NX + k];
                    A[p * NX + k] = c * apk - s * aqk;
                    A[q * NX + k] = s * apk + c * aqk;
                }
                A[p * NX + q] = A[q * NX + p] = 0;
                for (int k = 0; k < NX; ++k) {      /* V := V J */
                    const real vkp = V[k * NX + p], vkq = V[k * NX + q];
                    V[k * NX + p] = c * vkp - s * vkq;
                    V[k * NX + q] = s * vkp + c * vkq;
                }
            }
    }
    {
        real d[NX];
        for (int i = 0; i < NX; ++i) {
            real v = A[i * NX + i];
            d[i] = v < lo ? lo : (v > hi ? hi : v);
        }
        for (int i = 0; i < NX; ++i)
            for (int j = 0; j <= i; ++j) {
                real s = 0;
                for (int k = 0; k < NX; ++k) s += V[i * NX + k] * d[k] * V[j * NX + k];
                A[i * NX + j] = A[j * NX + i] = s;
            }
    }
}

/* P (nx x nx) -> LP = chol(P)^-1; 0 when P is not positive definite */
static int set_weight(const real *Pn)
{
    real L[NX * NX], X[NX * NX];
    if (!rtm_chol(Pn, 0, L, NX)) return 0;
    lower_inverse(L, X, NX);
    for (int i = 0; i < NX * NX; ++i) if (!isfinite(X[i])) return 0;
    for (int i = 0; i < NX * NX; ++i) {
        P[i] = Pn[i];
        RTM(arrival_L)[i] = X[i];
    }
    return 1;
}

void RTM(arrival_init)(void)
{
    for (int i = 0; i < NX * NX; ++i) RTM(arrival_L)[i] = RTM(d_LP)[i];
    for (int i = 0; i < NX * NX; ++i) P[i] = RTM(d_P0)[i];
}

int RTM(arrival_update)(const real *x_first, const real *u_first, const real *u_held,
                        const real *prior, const real *y, const unsigned char *mask)
{
    static const casadi_real *arg[RTM_STAGE_SZ_ARG > RTM_OUTPUT_SZ_ARG ? RTM_STAGE_SZ_ARG
                                                                       : RTM_OUTPUT_SZ_ARG];
    static casadi_real *res[RTM_STAGE_SZ_RES > RTM_OUTPUT_SZ_RES ? RTM_STAGE_SZ_RES
                                                                 : RTM_OUTPUT_SZ_RES];
    static casadi_int iw[RTM_STAGE_SZ_IW + RTM_OUTPUT_SZ_IW + 1];
    static casadi_real w[RTM_STAGE_SZ_W + RTM_OUTPUT_SZ_W + 1];
    real xn[NX], Ac[NX * NX], Bc[NX * NUB], hx[NY], Cc[NY * NX];   /* CasADi: column-major */
    real Pn[NX * NX], Cm[NY * NX], PCt[NX * NY], Sm[NY * NY], Ls[NY * NY], K[NX * NY];
    real lam = 1;
    int idx[NY], m = 0;

    for (int i = 0; i < NY; ++i) if (mask[i]) idx[m++] = i;
    if (m > NY) m = NY;             /* never: tells gcc's -Warray-bounds that m <= NY */
    for (int i = 0; i < NX * NX; ++i) Pn[i] = P[i];
    if (m > 0) {
        arg[0] = x_first; arg[1] = u_held; arg[2] = RTM(p_node)(0); res[0] = hx; res[1] = Cc;
        RTM_OUTPUT(arg, res, iw, w, 0);
        for (int r = 0; r < m; ++r)
            for (int c = 0; c < NX; ++c) Cm[r * NX + c] = Cc[idx[r] + c * NY];
        for (int i = 0; i < NX; ++i)                    /* P C' */
            for (int r = 0; r < m; ++r) {
                real s = 0;
                for (int k = 0; k < NX; ++k) s += Pn[i * NX + k] * Cm[r * NX + k];
                PCt[i * m + r] = s;
            }
        for (int r = 0; r < m; ++r)                     /* S = C P C' + Re^-1 */
            for (int q = 0; q < m; ++q) {
                real s = RTM(d_Rinv)[idx[r] * NY + idx[q]];
                for (int k = 0; k < NX; ++k) s += Cm[r * NX + k] * PCt[k * m + q];
                Sm[r * m + q] = s;
            }
        symmetrise(Sm, m);
        if (!rtm_chol(Sm, 0, Ls, m)) return RTM_FAULT_ARRIVAL_NONFINITE;
#if RTM_ARRIVAL == 2
        {                                               /* rho of the prior's innovation */
            real eps[NY], se[NY], rho = 0;
            arg[0] = prior; arg[1] = u_held; arg[2] = RTM(p_node)(0); res[0] = hx; res[1] = Cc;
            RTM_OUTPUT(arg, res, iw, w, 0);
            for (int r = 0; r < m; ++r) eps[r] = se[r] = y[idx[r]] - hx[idx[r]];
            chol_solve(Ls, se, m);
            for (int r = 0; r < m; ++r) rho += eps[r] * se[r];
            rho /= (real)m;
            if (rho > (real)RTM_ARR_DEAD_ZONE) {
                lam = (real)RTM_ARR_DEAD_ZONE / rho;
                lam = lam < (real)RTM_ARR_LAMBDA_MIN ? (real)RTM_ARR_LAMBDA_MIN : lam;
            }
        }
#else
        (void)prior;
        (void)y;
#endif
        for (int i = 0; i < NX; ++i) {                  /* K = P C' S^-1 (rows of K) */
            real kr[NY];
            for (int r = 0; r < m; ++r) kr[r] = PCt[i * m + r];
            chol_solve(Ls, kr, m);
            for (int r = 0; r < m; ++r) K[i * m + r] = kr[r];
        }
        {                                               /* Joseph form */
            real IKC[NX * NX], T[NX * NX], KR[NX * NX], Rm[NY * NY];
            for (int i = 0; i < NX; ++i)
                for (int j = 0; j < NX; ++j) {
                    real s = i == j ? 1 : 0;
                    for (int r = 0; r < m; ++r) s -= K[i * m + r] * Cm[r * NX + j];
                    IKC[i * NX + j] = s;
                }
            congruence(IKC, Pn, T, NX, NX);
            for (int r = 0; r < m; ++r)
                for (int q = 0; q < m; ++q) Rm[r * m + q] = RTM(d_Rinv)[idx[r] * NY + idx[q]];
            congruence(K, Rm, KR, NX, m);
            for (int i = 0; i < NX * NX; ++i) Pn[i] = T[i] + KR[i];
            symmetrise(Pn, NX);
        }
    } else {
        (void)prior;
        (void)y;
    }
    arg[0] = x_first; arg[1] = u_first; arg[2] = RTM(p_stage)(0, NE);   /* stage k-Ne */
    res[0] = xn; res[1] = Ac; res[2] = Bc;
    RTM_STAGE(arg, res, iw, w, 0);
    {
        real A[NX * NX], T[NX * NX];
        for (int i = 0; i < NX; ++i)
            for (int j = 0; j < NX; ++j) A[i * NX + j] = Ac[i + j * NX];
        congruence(A, Pn, T, NX, NX);
        for (int i = 0; i < NX * NX; ++i) Pn[i] = T[i] / lam + RTM(d_Qinv)[i];
    }
    symmetrise(Pn, NX);
    for (int i = 0; i < NX * NX; ++i) if (!isfinite(Pn[i])) return RTM_FAULT_ARRIVAL_NONFINITE;
    clip_eig(Pn, (real)RTM_ARR_P_MIN, (real)RTM_ARR_P_MAX);
    if (!set_weight(Pn)) return RTM_FAULT_ARRIVAL_NONFINITE;
    return 0;
}

#else   /* arrival="fixed": the weight is the constant sqrt(P0^-1) */

void RTM(arrival_init)(void) {}

#endif

void RTM(arrival_weight)(real *P_inv)
{
    const real *L = RTM_LP;
    for (int i = 0; i < NX; ++i)
        for (int j = 0; j < NX; ++j) {
            real s = 0;
            for (int k = 0; k < NX; ++k) s += L[k * NX + i] * L[k * NX + j];
            P_inv[i * NX + j] = s;
        }
}
