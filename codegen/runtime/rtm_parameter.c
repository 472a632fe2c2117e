/*
 * rtm_parameter.c -- known model parameters p (Model(..., n_p=K)), in RAM.
 *
 * Mirrors the Python controllers' window of parameters: p_k is given with set_parameter()
 * and holds until given again (zero after init()); the window keeps p of the nodes
 * k-ne..k like the measurements; the control stages k..k+Nc-1 use the preview of
 * set_parameter_preview() for the next step only, else p_k held.
 * With RTM_NP = 0 nothing is stored and the model functions get no parameter.
 */
#include <math.h>
#include "rtm_internal.h"

#define NP RTM_NP
#define NPB (NP > 0 ? NP : 1)

static struct {
    real hist[(NE + 1) * NPB];   /* p of the window's nodes, oldest first */
    int n;                       /* nodes held */
    real now[NPB];               /* p_k, held */
    real preview[NC > 0 ? NC * NPB : 1];
    int have_preview;            /* 1: preview set for the next step */
} P;

void RTM(parameter_reset)(void)
{
    P.n = 0;
    P.have_preview = 0;
    for (int i = 0; i < NPB; ++i) P.now[i] = 0;
}

RTM(status) RTM(set_parameter)(const real *p)
{
    if (!p) return RTM_BAD_ARGUMENT;
    for (int i = 0; i < NP; ++i)
        if (!isfinite(p[i])) return RTM_BAD_ARGUMENT;
    for (int i = 0; i < NP; ++i) P.now[i] = p[i];
    return RTM_OK;
}

RTM(status) RTM(set_parameter_preview)(const real *p_preview)
{
    if (!p_preview) {
        P.have_preview = 0;
        return RTM_OK;
    }
    for (int i = 0; i < NC * NP; ++i)
        if (!isfinite(p_preview[i])) return RTM_BAD_ARGUMENT;
    for (int i = 0; i < NC * NP; ++i) P.preview[i] = p_preview[i];
    P.have_preview = 1;
    return RTM_OK;
}

void RTM(parameter_push)(void)
{
    if (P.n == NE + 1) {              /* keep the last Ne+1 nodes, as the measurements */
        for (int i = 0; i < NE * NP; ++i) P.hist[i] = P.hist[i + NP];
        --P.n;
    }
    for (int i = 0; i < NP; ++i) P.hist[P.n * NP + i] = P.now[i];
    ++P.n;
}

void RTM(parameter_step_done)(void)
{
    P.have_preview = 0;               /* a preview serves one step */
}

const real *RTM(p_node)(int j)
{
    return NP ? &P.hist[j * NP] : 0;
}

const real *RTM(p_stage)(int n, int ne)
{
    if (!NP) return 0;
    if (n < ne) return &P.hist[n * NP];
    return P.have_preview ? &P.preview[(n - ne) * NP] : &P.hist[ne * NP];
}

const real *RTM(parameter)(void) { return P.now; }
