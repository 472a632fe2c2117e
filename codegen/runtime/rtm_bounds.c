/*
 * rtm_bounds.c -- run-time boxes: step(..., x_bounds=, u_bounds=, du_bounds=) of the Python
 * controllers (rtmhempc/online.py). The state, input and input-rate boxes start as generated
 * and hold until set_bounds() changes them (init() keeps them, as the references). The
 * constraint pattern is fixed at generation: a component without a bound then (both sides
 * infinite) has no rows, so it cannot get a finite bound (BAD_ARGUMENT). The condensing reads
 * the current boxes (rtm_condense.c), the input clip too (rtm_step.c); the softened QP follows.
 * Static storage only.
 */
#include <math.h>
#include "rtm_internal.h"

static struct {
    int set;                               /* 0: still the generated boxes */
    real lo[3][NX > NUB ? NX : NUB];
    real up[3][NX > NUB ? NX : NUB];
} B;

static const real *generated(int box, int upper)
{
    switch (box) {
    case RTM_BOX_X: return upper ? RTM(d_x_up) : RTM(d_x_lo);
    case RTM_BOX_U: return upper ? RTM(d_u_up) : RTM(d_u_lo);
    default: return upper ? RTM(d_du_up) : RTM(d_du_lo);
    }
}

static int size_of(int box) { return box == RTM_BOX_X ? NX : NU; }

const real *RTM(box_lower)(int box) { return B.set ? B.lo[box] : generated(box, 0); }
const real *RTM(box_upper)(int box) { return B.set ? B.up[box] : generated(box, 1); }

/* the value stored for a side: +-RTM_INF beyond it (what "no bound" is in the QP) */
static real clamp(real v)
{
    const real inf = (real)RTM_INF;
    return v > inf ? inf : (v < -inf ? -inf : v);
}

/* 1 when (lo, up) may replace the box: no NaN, lo <= up, finite only where the generated box
 * has rows, a rate box containing 0 */
static int admissible_box(int box, const real *lo, const real *up)
{
    const real inf = (real)RTM_INF, *glo = generated(box, 0), *gup = generated(box, 1);
    for (int c = 0; c < size_of(box); ++c) {
        const real l = lo ? clamp(lo[c]) : RTM(box_lower)(box)[c];
        const real u = up ? clamp(up[c]) : RTM(box_upper)(box)[c];
        const int rows = glo[c] > -inf || gup[c] < inf;
        if (isnan(l) || isnan(u) || l > u) return 0;
        if (!rows && (l > -inf || u < inf)) return 0;
        if (box == RTM_BOX_DU && (l > 0 || u < 0)) return 0;
    }
    return 1;
}

RTM(status) RTM(set_bounds)(const real *x_lo, const real *x_up, const real *u_lo,
                            const real *u_up, const real *du_lo, const real *du_up)
{
    const real *lo[3] = {x_lo, u_lo, du_lo}, *up[3] = {x_up, u_up, du_up};
    for (int b = 0; b < 3; ++b)            /* check everything first: a refusal changes nothing */
        if (!admissible_box(b, lo[b], up[b])) return RTM_BAD_ARGUMENT;
    if (!B.set) {
        for (int b = 0; b < 3; ++b)
            for (int c = 0; c < size_of(b); ++c) {
                B.lo[b][c] = generated(b, 0)[c];
                B.up[b][c] = generated(b, 1)[c];
            }
        B.set = 1;
    }
    for (int b = 0; b < 3; ++b)
        for (int c = 0; c < size_of(b); ++c) {
            if (lo[b]) B.lo[b][c] = clamp(lo[b][c]);
            if (up[b]) B.up[b][c] = clamp(up[b][c]);
        }
    return RTM_OK;
}
