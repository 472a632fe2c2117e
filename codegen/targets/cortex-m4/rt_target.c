#include "rt_target.h"

extern uint32_t _sstack, _estack;

void rt_stack_repaint(void)
{
    uint32_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    for (volatile uint32_t *p = &_sstack; (uint32_t)p < sp - 16u; ++p) *p = RT_STACK_PATTERN;
}

uint32_t rt_stack_used_bytes(void)
{
    const volatile uint32_t *p = &_sstack;
    while (p < &_estack && *p == RT_STACK_PATTERN) ++p;
    return (uint32_t)((uintptr_t)&_estack - (uintptr_t)p);
}

uint32_t rt_stack_size_bytes(void)
{
    return (uint32_t)((uintptr_t)&_estack - (uintptr_t)&_sstack);
}

/* CMSDK APB timer registers */
#define T0_CTRL   (*(volatile uint32_t *)(RT_TIMER0_BASE + 0x00u))
#define T0_RELOAD (*(volatile uint32_t *)(RT_TIMER0_BASE + 0x08u))

void rt_insn_counter_init(void)
{
    if (T0_CTRL & 1u) return;
    T0_CTRL = 0u;
    T0_RELOAD = 0xFFFFFFFFu;
    RT_TIMER0_VALUE = 0xFFFFFFFFu;
    T0_CTRL = 1u; /* enable, internal PCLK, no interrupt */
}

uint32_t rt_timer_ticks(void)
{
    return 0xFFFFFFFFu - RT_TIMER0_VALUE;
}
