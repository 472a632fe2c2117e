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

#if RTM_ND                      /* offset-free: the user's references, the cost's are moved */
#define USER_X RTM(ref_xu)
#define USER_U RTM(ref_uu)
#else
#define USER_X RTM(ref_x)
#define USER_U RTM(ref_u)
#endif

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
        for (int i = 0; i < (NC + 1) * NX; ++i) USER_X[i] = x_ref[i];
    if (u_ref)
        for (int i = 0; i < NC * NU; ++i) USER_U[i] = u_ref[i];
    return RTM_OK;
}

const real *RTM(x_ref)(void) { return USER_X; }
const real *RTM(u_ref)(void) { return USER_U; }

#if RTM_ND
/* the cost's references at the target of d_hat = x_hat[NXP + NTHETA ..] (Augmentation.target) */
void RTM(apply_target)(const real *x_hat)
{
    const real *d = &x_hat[RTM_NXP + RTM_NTHETA];
    real tx[RTM_NXP], tu[NUB];
    for (int i = 0; i < RTM_NXP; ++i) {
        real s = 0;
        for (int j = 0; j < RTM_ND; ++j) s += RTM(d_Tx)[i * RTM_ND + j] * d[j];
        tx[i] = s;
    }
    for (int i = 0; i < NU; ++i) {
        real s = 0;
        for (int j = 0; j < RTM_ND; ++j) s += RTM(d_Tu)[i * RTM_ND + j] * d[j];
        tu[i] = s;
    }
    for (int n = 0; n <= NC; ++n)
        for (int c = 0; c < NX; ++c)
            RTM(ref_x)[n * NX + c] = USER_X[n * NX + c] + (c < RTM_NXP ? tx[c] : 0);
    for (int n = 0; n < NC; ++n)
        for (int c = 0; c < NU; ++c) RTM(ref_u)[n * NU + c] = USER_U[n * NU + c] + tu[c];
}
#endif
