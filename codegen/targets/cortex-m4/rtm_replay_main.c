/*
 * rtm_replay_main.c -- closed-loop replay of a generated controller on the
 * Cortex-M4F QEMU target: feeds the measurement sequence recorded from the
 * Python closed loop (rtm_replay_data.c) to <prefix>step_applied() (told the
 * recorded inputs for a model with feed-through, else NULL) and prints, per
 * step, the raw IEEE bits of u (exact comparison on the host), the status and
 * the instructions retired (rt_insn_counter, deterministic under -icount).
 * At the end: the whole-program stack high-water mark (stack painting).
 *
 *   "U <k> <status> <hex words of u>"   "I <k> <instructions>"   "STACK <bytes>"
 * No stdio, no heap: semihosting writes only.
 */
#include <stdint.h>
#include <string.h>
#include "rtm_config.h"
#include "rt_target.h"

#define RTM_CAT_(a, b) a##b
#define RTM_CAT(a, b) RTM_CAT_(a, b)
#define RTM(name) RTM_CAT(RTM_PREFIX, name)

extern const real rtm_replay_y[];
extern const real rtm_replay_x_prior[RTM_NX];
extern const int32_t rtm_replay_steps;
extern const int32_t rtm_replay_applied;    /* 1: step k is told u_{k-1} the plant got */
extern const real rtm_replay_u[];

static void put_real(real v)
{
    uint32_t w[2] = {0u, 0u};
    memcpy(w, &v, sizeof v);
    for (unsigned i = 0; i < sizeof v / 4u; ++i) {
        sh_puts(" ");
        sh_puthex(w[sizeof v / 4u - 1u - i]);
    }
}

int main(void)
{
    real u[RTM_NU];
    /* the reset handler painted the whole stack: the final high-water mark covers
     * start-up, init and every step */
    RTM(init)(rtm_replay_x_prior, 0);
    for (int32_t k = 0; k < rtm_replay_steps; ++k) {
        const uint64_t t0 = rt_insn_counter();
        const real *ua = rtm_replay_applied && k > 0 ? &rtm_replay_u[(k - 1) * RTM_NU] : 0;
        const int st = (int)RTM(step_applied)(&rtm_replay_y[k * RTM_NY], ua, u);
        const uint64_t t1 = rt_insn_counter();
        sh_puts("U ");
        sh_putu((uint32_t)k);
        sh_puts(" ");
        sh_putu((uint32_t)st);
        for (int i = 0; i < RTM_NU; ++i) put_real(u[i]);
        sh_puts("\nI ");
        sh_putu((uint32_t)k);
        sh_puts(" ");
        sh_putu((uint32_t)(t1 - t0));
        sh_puts("\n");
    }
    sh_puts("STACK ");
    sh_putu(rt_stack_used_bytes());
    sh_puts("\n");
    return 0;
}
