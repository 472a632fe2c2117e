/*
 * rt_target.h -- tiny target-support API for the mps2-an386 (Cortex-M4F) QEMU target.
 *
 * Stack high-water measurement:
 *   The reset handler paints [_sstack, SP) with RT_STACK_PATTERN before main().
 *   rt_stack_used_bytes() scans upward from _sstack for the first overwritten
 *   word and returns (_estack - that address): worst-case stack depth since the
 *   last paint, including start-up/main frames.  To measure one call only:
 *       rt_stack_repaint(); f(); used = rt_stack_used_bytes() - base;
 *   where base = rt_stack_used_bytes() right after repaint (see selftest.c).
 *
 * Instruction counter (see README.md for the exact QEMU flags):
 *   rt_insn_counter_init() (called by the reset handler) starts CMSDK APB TIMER0
 *   (0x40000000) as a free-running 32-bit down counter clocked by the 25 MHz PCLK
 *   (1 tick = 40 ns of QEMU virtual time).  Under
 *       qemu-system-arm -icount shift=6,align=off,sleep=off ...
 *   every guest instruction advances virtual time by exactly 2^6 = 64 ns, so
 *   rt_insn_counter() = floor(ticks * 40 / 64) is the number of instructions
 *   retired since init, resolution 1 instruction (each reading is truncated, so
 *   a difference is exact to +-1), identical across runs.  Other shifts work if
 *   RT_ICOUNT_SHIFT matches: quantum RT_INSN_PER_TICK = ceil(40/2^shift)
 *   (shift=0: 40 insns, shift=3: 5, shift>=6: 1).
 *   Range: 2^32 ticks = 2.68e9 instructions at shift=6 before the timer wraps;
 *   rt_insn_counter() is then no longer monotonic (use differences of
 *   rt_timer_ticks(), which are valid modulo 2^32).
 * Without -icount the value is host-time based and meaningless.
 */
#ifndef RT_TARGET_H
#define RT_TARGET_H

#include <stdint.h>
#include "semihost.h"

#define RT_STACK_PATTERN 0xC5C5C5C5u

/* QEMU -icount shift value the counter conversion assumes (must match the run flags). */
#ifndef RT_ICOUNT_SHIFT
#define RT_ICOUNT_SHIFT 6
#endif
#define RT_PCLK_HZ 25000000u
#define RT_NS_PER_TICK (1000000000u / RT_PCLK_HZ)                   /* 40 */
/* counter quantum in instructions (ceil(40 / 2^shift)): 40 @0, 5 @3, 1 @6 */
#define RT_INSN_PER_TICK ((RT_NS_PER_TICK + (1u << RT_ICOUNT_SHIFT) - 1u) >> RT_ICOUNT_SHIFT)

#ifdef __cplusplus
extern "C" {
#endif

/* stack */
void rt_stack_repaint(void);           /* repaint [_sstack, current SP - 16) */
uint32_t rt_stack_used_bytes(void);    /* high-water mark in bytes since the last paint */
uint32_t rt_stack_size_bytes(void);    /* _estack - _sstack */

/* instruction counting */
void rt_insn_counter_init(void);       /* called by the reset handler; idempotent */
uint32_t rt_timer_ticks(void);         /* raw 25 MHz ticks since init (monotonic mod 2^32) */
static inline uint64_t rt_insn_counter(void);

/* exit QEMU with the given status (0..255) */
void rt_exit(int code) __attribute__((noreturn));

#define RT_TIMER0_BASE 0x40000000u
#define RT_TIMER0_VALUE (*(volatile uint32_t *)(RT_TIMER0_BASE + 0x04u))

/* Instructions retired since init (quantum RT_INSN_PER_TICK).  Inline: one LDR of
 * the timer register, so call overhead is small and itself constant. */
static inline uint64_t rt_insn_counter(void)
{
    uint32_t ticks = 0xFFFFFFFFu - RT_TIMER0_VALUE;
    return ((uint64_t)ticks * RT_NS_PER_TICK) >> RT_ICOUNT_SHIFT;
}

#ifdef __cplusplus
}
#endif
#endif
