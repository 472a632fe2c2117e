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
#define DM (DN + DMG)                     /* all DAQP constraints: DN simple bounds first */
#define DMGB RTM_DAQP_MGBUF           /* max(DMG, 1): C99 has no empty arrays */
#define DRP (DN * (DN + 1) / 2)           /* packed upper triangle */

static struct {
    c_float f[DN];
    c_float A[DMGB * DN];                /* A_gen D, row-major */
    c_float bu[DM], bl[DM];
    int sense_in[DM];
    c_float M[DMGB * DN], Mu[DMGB];
    c_float dupper[DM], dlower[DM], scaling[DM], v[DN];
    int sense[DM];
    c_float x[DN], xold[DN];
    c_float lam[DN + 1], lam_star[DN + 1], D[DN + 1], xldl[DN + 1], zldl[DN + 1];
    c_float L[(DN + 1) * (DN + 2) / 2];
    int WS[DN + 1];
    int prox_mask[DN];
    real d[DN];                          /* Jacobi scaling of this step */
    real div[DN];                        /* a d_i of the bound row a z_i of variable i */
} W;

#ifdef RTM_DAQP_PROFILE
/* rtmhempc.budget's Cortex-M4F replay only: instructions retired in daqp_ldp (the iterations),
 * read around it with the target's counter (the replay main zeroes it before each step) */
#include "rt_target.h"
uint32_t RTM(daqp_ldp_instructions);
#endif

static DAQPSettings settings = RTM_DAQP_SETTINGS;
static DAQPProblem prob;
static DAQPWorkspace work;

/* DAQP row i -> condenser row (-1: a variable without a bound) */
static int crow(int i)
{
    return i < DN ? RTM(d_daqp_brow)[i] : RTM(d_daqp_grow)[i - DN];
}

void RTM(daqp_reset)(void)
{
    static const DAQPWorkspace zero_work;
    static const DAQPProblem zero_prob;
    for (int i = 0; i < DMGB * DN; ++i) W.A[i] = 0;
    for (int i = 0; i < DN + 1; ++i) W.lam[i] = W.lam_star[i] = 0;
    for (int i = 0; i < DN; ++i) W.x[i] = W.xold[i] = 0;
    prob = zero_prob;
    prob.n = DN; prob.m = DM; prob.ms = DN;
    prob.f = W.f;
    prob.bupper = W.bu; prob.blower = W.bl; prob.sense = W.sense_in;
    prob.problem_type = 2;               /* H holds its upper Cholesky factor, packed */
    work = zero_work;
    work.qp = &prob;
    work.n = DN; work.m = DM; work.ms = DN;
    work.M = W.M; work.Mu = DMG > 0 ? W.Mu : 0;
    work.dupper = W.dupper; work.dlower = W.dlower;
    work.v = W.v; work.sense = W.sense; work.scaling = W.scaling;
    work.x = work.u = W.x; work.xold = W.xold;
    work.lam = W.lam; work.lam_star = W.lam_star;
    work.L = W.L; work.D = W.D; work.xldl = W.xldl; work.zldl = W.zldl;
    work.WS = W.WS; work.prox_mask = W.prox_mask;
    work.settings = &settings;
    work.outer_iter = 1;
    for (int i = 0; i < DM; ++i) W.sense[i] = W.scaling[i] = 0;
    reset_daqp_workspace(&work);
}

int RTM(daqp_solve)(RTM(qp_t) *qp, const real *hdiag, const real *y0, real *z, real *y,
                    int *iterations)
{
    const real inf = (real)RTM_INF;
    c_float *R = qp->H;                  /* packed U D, then DAQP's Rinv, in H's storage */
    c_float *A = W.A;
    int ef;
    *iterations = 0;
    for (int i = 0; i < DN; ++i) W.d[i] = hdiag[i] > 0 ? 1 / RTM_SQRT(hdiag[i]) : 1;
    /* factor of D H D: row k of U scaled column-wise, packed by rows in place (the packed
     * index never exceeds the row-major one, so no entry is overwritten before it is read) */
    for (int k = 0, p = 0; k < DN; ++k)
        for (int j = k; j < DN; ++j, ++p) R[p] = qp->H[k * DN + j] * W.d[j];
    prob.H = work.Rinv = R;
    for (int i = 0; i < DN; ++i) {
        const int p = RTM(d_daqp_bpos)[i];
        W.f[i] = qp->g[i] * W.d[i];
        W.div[i] = p >= 0 ? qp->Ax[p] * W.d[i] : 1;
    }
    for (int c = 0; c < DN; ++c)         /* entries outside A's pattern stay 0 (daqp_reset) */
        for (int p = RTM(d_A_p)[c]; p < RTM(d_A_p)[c + 1]; ++p) {
            const int gi = RTM(d_daqp_gidx)[RTM(d_A_i)[p]];
            if (gi >= 0) A[gi * DN + c] = qp->Ax[p] * W.d[c];
        }
    prob.A = A;
    for (int i = 0; i < DM; ++i) {
        const int r = crow(i);
        real lo = -inf, up = inf;
        int s = 0;
        if (r >= 0) {
            lo = qp->l[r]; up = qp->u[r];
            if (i < DN) {                /* bound row a z_i, a > 0: bounds / (a d_i) */
                lo = lo > -inf ? lo / W.div[i] : -inf;
                up = up < inf ? up / W.div[i] : inf;
            }
            if (y0 && y0[r] > 0) s = DAQP_ACTIVE;
            if (y0 && y0[r] < 0) s = DAQP_ACTIVE | DAQP_LOWER;
            if (lo == up) s = DAQP_ACTIVE | DAQP_IMMUTABLE;
        }
        W.bl[i] = lo; W.bu[i] = up; W.sense_in[i] = s;
    }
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
    for (int i = 0; i < DN; ++i) {
        z[i] = W.x[i] * W.d[i];
        if (!isfinite(z[i])) return RTM_QP_FAILED;
    }
    /* duals in the condenser's rows (daqp_extract_result: a wrong-signed multiplier is 0) */
    for (int r = 0; r < RTM_M; ++r) y[r] = 0;
    for (int k = 0; k < work.n_active; ++k) {
        const int id = work.WS[k], r = crow(id), sn = work.sense[id];
        real lam = work.lam_star[k];
        if (r < 0) continue;
        if (!(sn & DAQP_IMMUTABLE) && ((sn & DAQP_LOWER) ? lam > 0 : lam < 0)) lam = 0;
        y[r] = id < DN ? lam / W.div[id] : lam;
    }
    return ef;
}
#endif
