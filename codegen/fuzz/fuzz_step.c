/*
 * fuzz_step.c -- libFuzzer harness for a generated controller (issues #7, #12).
 *
 * Generated with prefix "fz_" (fz_controller.h). Input bytes become ny-vectors
 * of measurements: each value is 9 bytes, a selector and 8 payload bytes, so
 * NaN, +-Inf, +-1e308, denormals, zeros, raw bit patterns and plausible
 * values all occur. One persistent instance: every input restarts it with
 * fz_init (its first 9 bytes choose x_prior and u_prev, non-finite or outside
 * U ones included: those must be refused with BAD_ARGUMENT and nothing
 * changed) and runs up to FUZZ_MAX_STEPS steps; after each step u must be
 * finite, inside U and inside the dU box around the previous input, and the
 * status a known one. The selector's high bits also choose the actuator: bit 4
 * tells the controller an applied input 0.8 u + 0.1 (fz_step_applied), bit 5
 * first tries a non-finite u_applied, which must be refused (BAD_ARGUMENT, k
 * unchanged), bit 6 restarts the controller mid-sequence (the reset path).
 * The controller has a V box, so outliers drive the softened QP (SOFTENED,
 * violation >= 0 and finite; 0 on other steps).
 * Every input is run twice, the second time right after the first: after
 * fz_init every output must equal the first run's bit for bit (the first run
 * follows the previous input, the second this one: the outputs after init do not
 * depend on what ran before; the very first run is a fresh instance's).
 *
 * Build (see tests/test_fuzz_c.py):
 *   clang -fsanitize=fuzzer,address,undefined -DULO=.. -DUHI=.. -DDULO=.. -DDUHI=.. \
 *         fuzz_step.c <generated objects> -lm
 * Without -DFUZZ_MAIN_LOOP this is a libFuzzer target; with it, a plain
 * closed-loop program (van der Pol plant, NaN bursts) for valgrind; with
 * -DFUZZ_LONG_RUN a closed loop of argv[1] steps (faults every few hundred
 * samples) that checks the sample counter never wraps (build the runtime with
 * -DRTM_TEST_K_JUMP=... to start it near INT_MAX).
 */
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fz_controller.h"

#ifndef FUZZ_MAX_STEPS
#define FUZZ_MAX_STEPS 40
#endif
#ifndef ULO
#define ULO (-HUGE_VAL)
#endif
#ifndef UHI
#define UHI HUGE_VAL
#endif
#ifndef DULO
#define DULO (-HUGE_VAL)
#endif
#ifndef DUHI
#define DUHI HUGE_VAL
#endif
#define TOL 1e-6

static void check_u(const fz_real *u, const fz_real *u_prev, int status, int k)
{
    const double viol = (double)fz_last_violation();
    if (status != FZ_OK && status != FZ_FALLBACK && status != FZ_SOFTENED) {
        fprintf(stderr, "step %d: unexpected status %d\n", k, status);
        abort();
    }
    if (!isfinite(viol) || viol < 0 || (status != FZ_SOFTENED && viol != 0)
        || (status == FZ_SOFTENED && !(fz_last_faults() & FZ_FAULT_SOFTENED))) {
        fprintf(stderr, "step %d: status %d, violation %.17g, faults %d\n", k, status, viol,
                fz_last_faults());
        abort();
    }
    for (int i = 0; i < FZ_NU; ++i) {
        const double v = (double)u[i], d = (double)u[i] - (double)u_prev[i];
        if (!isfinite(v) || v < ULO - TOL || v > UHI + TOL || d < DULO - TOL || d > DUHI + TOL) {
            fprintf(stderr, "step %d: u[%d] = %.17g (prev %.17g) outside U/dU or non-finite\n",
                    k, i, v, (double)u_prev[i]);
            abort();
        }
    }
}

static double decode(const uint8_t *b)
{
    double raw;
    uint64_t bits;
    memcpy(&bits, b + 1, 8);
    memcpy(&raw, &bits, 8);
    switch (b[0] % 12) {
    case 0: return NAN;
    case 1: return HUGE_VAL;
    case 2: return -HUGE_VAL;
    case 3: return 1e308;
    case 4: return -1e308;
    case 5: return 4.9e-324 * (double)(bits % 1000);      /* denormals */
    case 6: return 0.0;
    case 7: return raw;                                     /* any bit pattern */
    case 8: return ((double)(bits % 2000001) - 1000000.0) * 1e-3;   /* |y| <= 1000 */
    default: return ((double)(bits % 20001) - 10000.0) * 1e-4;      /* |y| <= 1 */
    }
}

#if !defined(FUZZ_MAIN_LOOP) && !defined(FUZZ_LONG_RUN)
#define OUT_PER_STEP (FZ_NU + FZ_NX + 4)
static double out1[FUZZ_MAX_STEPS * OUT_PER_STEP], out2[FUZZ_MAX_STEPS * OUT_PER_STEP];

/* fz_init with arguments chosen by 9 bytes (b[0] selects, the payload gives the values); a
 * refused call must leave the controller as it was */
static void init_from(const uint8_t *b, fz_real *u_prev)
{
    fz_real xp[FZ_NX], up[FZ_NU], xh[FZ_NX];
    const int kind = b[0] % 4;
    const int k = fz_sample();
    for (int i = 0; i < FZ_NX; ++i) xp[i] = (fz_real)(((double)(b[1 + i % 8]) - 128.0) / 64.0);
    for (int i = 0; i < FZ_NU; ++i) up[i] = (fz_real)(((double)(b[5 + i % 4]) - 128.0) / 64.0);
    if (kind == 1) xp[0] = (fz_real)decode(b);                       /* any value, NaN/Inf too */
    if (kind == 2) up[0] = (fz_real)decode(b);
    if (kind == 3) up[0] = (fz_real)(UHI + 1.0 + (double)b[2]);       /* outside U (if bounded) */
    for (int i = 0; i < FZ_NX; ++i) xh[i] = fz_x_hat()[i];
    int ok = 1;                            /* NULL = zeros: always valid */
    if (!(b[0] & 4))
        for (int i = 0; i < FZ_NX; ++i) ok &= isfinite((double)xp[i]) != 0;
    if (!(b[0] & 8))
        for (int i = 0; i < FZ_NU; ++i)
            ok &= isfinite((double)up[i]) && (double)up[i] >= ULO && (double)up[i] <= UHI;
    const int st = (int)fz_init(b[0] & 4 ? NULL : xp, b[0] & 8 ? NULL : up);
    if (st != (ok ? FZ_OK : FZ_BAD_ARGUMENT)) {
        fprintf(stderr, "init: status %d for %s arguments\n", st, ok ? "valid" : "bad");
        abort();
    }
    if (st == FZ_BAD_ARGUMENT) {
        for (int i = 0; i < FZ_NX; ++i)
            if (memcmp(&xh[i], &fz_x_hat()[i], sizeof xh[i]) != 0 || fz_sample() != k) {
                fprintf(stderr, "init: a refused call changed the controller\n");
                abort();
            }
        (void)fz_init(NULL, NULL);
    }
    for (int i = 0; i < FZ_NU; ++i) u_prev[i] = fz_u_last()[i];
}

static void run(const uint8_t *data, size_t size, double *out)
{
    fz_real y[FZ_NY], u[FZ_NU], u_prev[FZ_NU], ua[FZ_NU];
    const size_t per_step = 9 * FZ_NY;
    if (size < 9) return;
    init_from(data, u_prev);
    data += 9;
    size -= 9;
    for (int k = 0, j = 0; k < FUZZ_MAX_STEPS && (size_t)(k + 1) * per_step <= size; ++k, ++j) {
        const uint8_t sel = data[k * per_step];
        if (sel & 64) {                    /* restart mid-sequence: the reset path */
            init_from(data + k * per_step, u_prev);
            j = 0;
        }
        for (int i = 0; i < FZ_NY; ++i) y[i] = (fz_real)decode(data + k * per_step + 9 * i);
        if (sel & 32) {                    /* a non-finite u_applied is refused, nothing done */
            for (int i = 0; i < FZ_NU; ++i) ua[i] = (fz_real)(i == 0 ? NAN : 0.0);
            if (fz_step_applied(y, ua, u) != FZ_BAD_ARGUMENT || fz_sample() != j) {
                fprintf(stderr, "step %d: non-finite u_applied not refused\n", k);
                abort();
            }
        }
        for (int i = 0; i < FZ_NU; ++i) ua[i] = (fz_real)(0.8 * (double)u_prev[i] + 0.1);
        const int st = (sel & 16) ? (int)fz_step_applied(y, ua, u) : (int)fz_step(y, u);
        check_u(u, u_prev, st, k);
#ifdef FUZZ_CHECK_XHAT
        for (int i = 0; i < FZ_NX; ++i)
            if (!isfinite((double)fz_x_hat()[i])) {
                fprintf(stderr, "step %d: x_hat[%d] non-finite\n", k, i);
                abort();
            }
#else
        (void)fz_x_hat();
#endif
        (void)fz_status_message(st);
        (void)fz_qp_status_message(fz_last_qp_status());
        for (int i = 0; i < FZ_NU; ++i) u_prev[i] = u[i];
        double *o = out + k * OUT_PER_STEP;
        for (int i = 0; i < FZ_NU; ++i) o[i] = (double)u[i];
        for (int i = 0; i < FZ_NX; ++i) o[FZ_NU + i] = (double)fz_x_hat()[i];
        o[FZ_NU + FZ_NX] = st;
        o[FZ_NU + FZ_NX + 1] = fz_last_faults();
        o[FZ_NU + FZ_NX + 2] = fz_last_iterations();
        o[FZ_NU + FZ_NX + 3] = (double)fz_last_violation();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    memset(out1, 0, sizeof out1);
    memset(out2, 0, sizeof out2);
    run(data, size, out1);
    run(data, size, out2);
    if (memcmp(out1, out2, sizeof out1) != 0) {   /* bitwise: NaN payloads and -0 included */
        for (size_t i = 0; i < sizeof out1 / sizeof out1[0]; ++i)
            if (memcmp(&out1[i], &out2[i], sizeof out1[i]) != 0)
                fprintf(stderr, "after init: output %zu (step %zu) %.17g, first run %.17g\n", i,
                        i / OUT_PER_STEP, out2[i], out1[i]);
        abort();
    }
    return 0;
}
#else
/* closed loop on the van der Pol plant (eps = 1, Ts = 0.1, RK4), NY = 1, NU = 1 */
static void vdp_f(const double *x, double u, double *dx)
{
    dx[0] = (1 - x[1] * x[1]) * x[0] - 2 * x[1] + u;
    dx[1] = 2 * x[0];
}

static void vdp_step(double *x, double up)
{
    double k1[2], k2[2], k3[2], k4[2], t[2], h = 0.1;
    vdp_f(x, up, k1);
    for (int i = 0; i < 2; ++i) t[i] = x[i] + 0.5 * h * k1[i];
    vdp_f(t, up, k2);
    for (int i = 0; i < 2; ++i) t[i] = x[i] + 0.5 * h * k2[i];
    vdp_f(t, up, k3);
    for (int i = 0; i < 2; ++i) t[i] = x[i] + h * k3[i];
    vdp_f(t, up, k4);
    for (int i = 0; i < 2; ++i) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}

#ifdef FUZZ_LONG_RUN
/* argv[1] steps; every 500 samples a kick of the plant, a NaN and an outlier: u checked every
 * step, the counter must never decrease or go negative (it saturates at INT_MAX) */
int main(int argc, char **argv)
{
    const long n = argc > 1 ? atol(argv[1]) : 1000000L;
    double x[2] = {1.5, -1.0};
    fz_real y[FZ_NY], u[FZ_NU], u_prev[FZ_NU] = {0};
    long saturated = 0, fallbacks = 0;
    int k_prev = -1;
    if (fz_init(NULL, NULL) != FZ_OK) return 3;
    for (long t = 0; t < n; ++t) {
        y[0] = (fz_real)(0.5 * (x[0] + x[1]));
        if (t % 500 == 100) x[0] += 1.0;
        if (t % 500 == 200) y[0] = (fz_real)NAN;
        if (t % 500 == 300) y[0] += (fz_real)100;
        const int k = fz_sample();
        if (k < 0 || k < k_prev) {
            fprintf(stderr, "step %ld: sample counter %d after %d\n", t, k, k_prev);
            return 2;
        }
        saturated += k == INT_MAX;
        k_prev = k;
        const int st = (int)fz_step(y, u);
        check_u(u, u_prev, st, k);
        fallbacks += st == FZ_FALLBACK;
        for (int i = 0; i < FZ_NU; ++i) u_prev[i] = u[i];
        vdp_step(x, (double)u[0]);
    }
    printf("steps %ld, last sample %d, steps at INT_MAX %ld, fallbacks %ld, final |x| %.3g %.3g\n",
           n, fz_sample(), saturated, fallbacks, fabs(x[0]), fabs(x[1]));
    return fabs(x[0]) < 0.05 && fabs(x[1]) < 0.05 ? 0 : 4;
}
#else

int main(void)
{
    double x[2] = {1.5, -1.0};
    fz_real y[FZ_NY], u[FZ_NU], u_prev[FZ_NU] = {0}, ua[FZ_NU] = {0};
    int fallbacks = 0, faults = 0, softened = 0;
    if (fz_init(NULL, NULL) != FZ_OK) return 3;
    for (int k = 0; k < 190; ++k) {
        y[0] = (fz_real)(0.5 * (x[0] + x[1]));
        if (k >= 20 && k < 70) y[0] = (fz_real)NAN;          /* 50-sample dropout burst */
        if (k == 90) y[0] = (fz_real)1e308;                   /* absurd outlier */
        if (k == 100) y[0] = (fz_real)INFINITY;
        if (k == 110) y[0] += (fz_real)100;                   /* outlier outside V: softened */
        /* actuator fault 120..139: the plant gets 0.8 u + 0.1, the controller is told */
        const int st = (int)fz_step_applied(y, k > 120 && k <= 140 ? ua : NULL, u);
        check_u(u, u_prev, st, k);
        fallbacks += st == FZ_FALLBACK;
        softened += st == FZ_SOFTENED;
        faults += (fz_last_faults() & FZ_FAULT_MEASUREMENT_NONFINITE) != 0;
        for (int i = 0; i < FZ_NU; ++i) {
            u_prev[i] = u[i];
            ua[i] = (fz_real)(k >= 120 && k < 140 ? 0.8 * (double)u[i] + 0.1 : (double)u[i]);
        }
        vdp_step(x, (double)ua[0]);
    }
    printf("final |x| = %.3g %.3g, nonfinite faults %d, fallbacks %d, softened %d\n", fabs(x[0]),
           fabs(x[1]), faults, fallbacks, softened);
    return (fabs(x[0]) < 0.05 && fabs(x[1]) < 0.05 && faults == 51 && softened > 0) ? 0 : 2;
}
#endif
#endif
