/*
 * rtm_reference.c -- the control window's references, in RAM, set at run time.
 *
 * Mirrors rtmhempc/reference.py: x_ref over the nodes k..k+Nc ((Nc+1) x nx, row-major),
 * u_ref over the inputs k..k+Nc-1 (Nc x nu); a reference holds until it is replaced.
 * States whose generation-time x_ref was NaN are not weighted (their columns of LQc and
 * LS are zero in the data): their values are ignored and not checked against the box.
 * The arrays themselves (RTM(ref_x), RTM(ref_u)) are defined in <prefix>data.c, initialised
 * to the generated set point; init() keeps them (as Python's reset()).
 */
#include <math.h>
#include "rtm_internal.h"

/* 1 when v is finite and inside [lo, up] */
static int admissible(real v, real lo, real up)
{
    return isfinite(v) && v >= lo && v <= up;
}

RTM(status) RTM(set_reference)(const real *x_ref, const real *u_ref)
{
    /* check everything first: a refused call changes nothing */
    if (x_ref)
        for (int i = 0; i <= NC; ++i)
            for (int c = 0; c < NX; ++c)
                if (!isfinite(x_ref[i * NX + c]) ||
                    (RTM(d_x_w)[c] && !admissible(x_ref[i * NX + c], RTM(d_x_lo)[c], RTM(d_x_up)[c])))
                    return RTM_BAD_ARGUMENT;
    if (u_ref)
        for (int i = 0; i < NC; ++i)
            for (int c = 0; c < NU; ++c)
                if (!admissible(u_ref[i * NU + c], RTM(d_u_lo)[c], RTM(d_u_up)[c]))
                    return RTM_BAD_ARGUMENT;
    if (x_ref)
        for (int i = 0; i < (NC + 1) * NX; ++i) RTM(ref_x)[i] = x_ref[i];
    if (u_ref)
        for (int i = 0; i < NC * NU; ++i) RTM(ref_u)[i] = u_ref[i];
    return RTM_OK;
}

const real *RTM(x_ref)(void) { return RTM(ref_x); }
const real *RTM(u_ref)(void) { return RTM(ref_u); }
