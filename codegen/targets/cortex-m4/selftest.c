/*
 * selftest.c -- verifies the mps2-an386 target support under QEMU:
 *   float/double math + printf("%f") via semihosting, stack high-water
 *   measurement, and deterministic instruction counting.
 * Exit status 0 = all checks passed (qemu's exit status reflects it).
 */
#include <math.h>
#include <stdio.h>
#include <stdint.h>
#include <string.h>
#include "rt_target.h"

static int g_fail;
#define CHECK(c)                                                        \
    do {                                                                \
        if (!(c)) { printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #c); g_fail = 1; } \
    } while (0)

/* Exactly 2*n + 1 instructions once entered: (subs, bne) * n, then bx lr. */
__attribute__((naked, noinline)) static void busy_loop(uint32_t n)
{
    (void)n;
    __asm__ volatile(
        "1: subs r0, r0, #1 \n"
        "   bne 1b          \n"
        "   bx lr           \n");
}

/* Instruction count of busy_loop(n) incl. call/counter overhead. */
__attribute__((noinline)) static uint32_t count_loop(uint32_t n)
{
    uint64_t t0 = rt_insn_counter();
    busy_loop(n);
    uint64_t t1 = rt_insn_counter();
    return (uint32_t)(t1 - t0);
}

/* Touches the top `nbytes` of a 4 KiB frame (volatile so it is not optimised away). */
__attribute__((noinline)) static uint32_t stack_user(uint32_t nbytes)
{
    volatile uint8_t buf[4096];
    if (nbytes > sizeof buf) nbytes = sizeof buf;
    for (uint32_t i = 0; i < nbytes; ++i) buf[sizeof buf - 1u - i] = (uint8_t)i; /* top-down */
    uint32_t s = 0;
    for (uint32_t i = 0; i < nbytes; ++i) s += buf[sizeof buf - 1u - i];
    return s;
}

static volatile float vf = 2.0f;     /* volatile: force run-time FPU math */
static volatile double vd = 2.0;
static int data_init = 12345;         /* checks .data copy */
static int bss_zero[16];              /* checks .bss zeroing */

int main(void)
{
    printf("selftest: mps2-an386 / Cortex-M4F\n");

    /* --- start-up sanity --- */
    CHECK(data_init == 12345);
    for (int i = 0; i < 16; ++i) CHECK(bss_zero[i] == 0);

    /* --- float (single, FPU) and double (soft-float libgcc) math --- */
    float sf = sqrtf(vf);
    double sd = sqrt(vd);
    float ef = expf(vf * 0.5f);
    double sn = sin(vd) * cos(vd);
    printf("sqrtf(2)=%.7f sqrt(2)=%.15f expf(1)=%.6f sin*cos(2)=%.12f\n",
           (double)sf, sd, (double)ef, sn);
    CHECK(fabsf(sf - 1.4142135f) < 1e-6f);
    CHECK(fabs(sd - 1.4142135623730951) < 1e-15);
    CHECK(fabsf(ef - 2.7182817f) < 1e-6f);
    CHECK(fabs(sn - (-0.37840124765396416)) < 1e-14);
    char buf[32];
    snprintf(buf, sizeof buf, "%.3f", (double)(vf * 1.25f));
    CHECK(strcmp(buf, "2.500") == 0);

    /* --- stack high-water measurement --- */
    printf("stack: size=%lu used_so_far=%lu\n", (unsigned long)rt_stack_size_bytes(),
           (unsigned long)rt_stack_used_bytes());
    rt_stack_repaint();
    uint32_t base = rt_stack_used_bytes();
    (void)stack_user(1000);
    uint32_t u1 = rt_stack_used_bytes() - base;
    rt_stack_repaint();
    base = rt_stack_used_bytes();
    (void)stack_user(3000);
    uint32_t u3 = rt_stack_used_bytes() - base;
    printf("stack: stack_user(1000) used %lu B, stack_user(3000) used %lu B\n",
           (unsigned long)u1, (unsigned long)u3);
    CHECK(u1 + 32 >= 1000 && u1 < 1000 + 256); /* +-16 B guard granularity */
    CHECK(u3 + 32 >= 3000 && u3 < 3000 + 256);
    CHECK(u3 - u1 >= 1900); /* grows with actual use (buf top-down) */

    /* --- instruction counting --- */
    uint32_t c0 = count_loop(1);
    uint32_t c1 = count_loop(1000);
    uint32_t c2 = count_loop(2000);
    uint32_t c4 = count_loop(4000);
    uint32_t c1b = count_loop(1000);
    printf("insn: loop(1)=%lu loop(1000)=%lu loop(2000)=%lu loop(4000)=%lu loop(1000)again=%lu"
           " quantum=%u\n",
           (unsigned long)c0, (unsigned long)c1, (unsigned long)c2, (unsigned long)c4,
           (unsigned long)c1b, (unsigned)RT_INSN_PER_TICK);
    printf("insn: per-iteration (2000->4000) = %lu/2000 (expect 2)\n", (unsigned long)(c4 - c2));
    /* linear scaling: each extra iteration = 2 instructions (within one quantum) */
    int32_t d12 = (int32_t)(c2 - c1) - 2000, d24 = (int32_t)(c4 - c2) - 4000;
    CHECK(d12 >= -(int32_t)RT_INSN_PER_TICK && d12 <= (int32_t)RT_INSN_PER_TICK);
    CHECK(d24 >= -(int32_t)RT_INSN_PER_TICK && d24 <= (int32_t)RT_INSN_PER_TICK);
    int32_t dr = (int32_t)c1b - (int32_t)c1;
    CHECK(dr >= -(int32_t)RT_INSN_PER_TICK && dr <= (int32_t)RT_INSN_PER_TICK);
    /* double-precision (soft) vs single (FPU) cost of one operation chain */
    uint64_t t0 = rt_insn_counter();
    volatile float xf = vf;
    for (int i = 0; i < 100; ++i) xf = xf * 1.0001f + 0.5f;
    uint64_t t1 = rt_insn_counter();
    volatile double xd = vd;
    for (int i = 0; i < 100; ++i) xd = xd * 1.0001 + 0.5;
    uint64_t t2 = rt_insn_counter();
    printf("insn: 100x float fma-chain=%lu, 100x double=%lu\n", (unsigned long)(t1 - t0),
           (unsigned long)(t2 - t1));
    printf("insn: total since reset=%lu\n", (unsigned long)rt_insn_counter());

#ifdef SELFTEST_FAULT
    /* deliberate BusFault: unmapped address -> fault handler -> exit 133 */
    printf("selftest: provoking a fault...\n");
    (void)*(volatile uint32_t *)0x30000000u;
#endif
    printf("selftest: %s\n", g_fail ? "FAILED" : "PASSED");
    return g_fail ? 1 : 0;
}
