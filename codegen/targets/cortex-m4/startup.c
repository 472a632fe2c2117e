/*
 * startup.c -- vector table, reset handler and fault handlers for QEMU mps2-an386.
 * Link with: --specs=rdimon.specs -nostartfiles -T mps2_an386.ld
 * (newlib's rdimon crt0 probes a heap address via SYS_HEAPINFO that faults on
 *  this board, so we provide our own start-up code.)
 */
#include <stdint.h>
#include "rt_target.h"
#include "semihost.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _sstack, _estack;
extern int main(void);
extern void initialise_monitor_handles(void);   /* librdimon: opens :tt for stdio */
extern void (*__preinit_array_start[])(void), (*__preinit_array_end[])(void);
extern void (*__init_array_start[])(void), (*__init_array_end[])(void);

void Reset_Handler(void) __attribute__((noreturn, naked));
void Reset_C(void) __attribute__((noreturn, used));
void HardFault_Handler(void) __attribute__((naked));
void Fault_C(uint32_t *frame, uint32_t exc_return) __attribute__((noreturn, used));
void Default_Handler(void) __attribute__((naked));

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)
#define SCB_SHCSR (*(volatile uint32_t *)0xE000ED24u)
#define SCB_CCR   (*(volatile uint32_t *)0xE000ED14u)
#define SCB_ICSR  (*(volatile uint32_t *)0xE000ED04u)
#define SCB_CFSR  (*(volatile uint32_t *)0xE000ED28u)
#define SCB_HFSR  (*(volatile uint32_t *)0xE000ED2Cu)
#define SCB_MMFAR (*(volatile uint32_t *)0xE000ED34u)
#define SCB_BFAR  (*(volatile uint32_t *)0xE000ED38u)

/* Reset: set SP explicitly (also correct when started by a debugger), then C. */
void Reset_Handler(void)
{
    __asm__ volatile(
        "ldr r0, =_estack \n"
        "mov sp, r0       \n"
        "b   Reset_C      \n");
}

static void paint_stack_below_sp(void)
{
    uint32_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    /* leave a 16-byte guard below SP for this function's own use */
    for (volatile uint32_t *p = &_sstack; (uint32_t)p < sp - 16u; ++p) *p = RT_STACK_PATTERN;
}

void Reset_C(void)
{
    /* 1. FPU: full access to CP10/CP11, before any FP instruction can execute. */
    SCB_CPACR |= (0xFu << 20);
    __asm__ volatile("dsb\n isb" ::: "memory");

    /* 2. .data: copy initialisers from flash; 3. .bss: zero. */
    for (uint32_t *s = &_sidata, *d = &_sdata; d < &_edata;) *d++ = *s++;
    for (uint32_t *d = &_sbss; d < &_ebss;) *d++ = 0u;

    /* 4. enable MemManage/BusFault/UsageFault (otherwise all escalate to HardFault
     *    -- same handler anyway) and trap integer divide by zero. */
    SCB_SHCSR |= (1u << 16) | (1u << 17) | (1u << 18);
    SCB_CCR |= (1u << 4); /* DIV_0_TRP */

    /* 5. stack painting for high-water measurement */
    paint_stack_below_sp();

    /* 6. instruction counter, newlib semihosting stdio, C++/constructor arrays */
    rt_insn_counter_init();
    initialise_monitor_handles();
    /* constructors (we do not call __libc_init_array: no crti/_init with -nostartfiles) */
    for (void (**f)(void) = __preinit_array_start; f < __preinit_array_end; ++f) (*f)();
    for (void (**f)(void) = __init_array_start; f < __init_array_end; ++f) (*f)();

    int rc = main();
    rt_exit(rc);
}

void rt_exit(int code)
{
    sh_exit(code);
}

/* All faults: pick the active stack, hand frame pointer + EXC_RETURN to C. */
void HardFault_Handler(void)
{
    __asm__ volatile(
        "tst lr, #4     \n"
        "ite eq         \n"
        "mrseq r0, msp  \n"
        "mrsne r0, psp  \n"
        "mov r1, lr     \n"
        "b Fault_C      \n");
}

void Default_Handler(void)
{
    __asm__ volatile("b HardFault_Handler");
}

void Fault_C(uint32_t *frame, uint32_t exc_return)
{
    uint32_t ipsr;
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    sh_puts("\n*** FAULT: exception #");
    sh_putu(ipsr & 0x1FFu);
    sh_puts(" (3=HardFault 4=MemManage 5=BusFault 6=UsageFault)\n  PC=");
    sh_puthex(frame[6]);
    sh_puts(" LR=");
    sh_puthex(frame[5]);
    sh_puts(" xPSR=");
    sh_puthex(frame[7]);
    sh_puts(" EXC_RETURN=");
    sh_puthex(exc_return);
    sh_puts("\n  CFSR=");
    sh_puthex(SCB_CFSR);
    sh_puts(" HFSR=");
    sh_puthex(SCB_HFSR);
    sh_puts(" MMFAR=");
    sh_puthex(SCB_MMFAR);
    sh_puts(" BFAR=");
    sh_puthex(SCB_BFAR);
    sh_puts("\n");
    sh_exit(128 + (int)(ipsr & 0x7Fu));
}

void NMI_Handler(void) __attribute__((weak, alias("Default_Handler")));
void MemManage_Handler(void) __attribute__((weak, alias("HardFault_Handler")));
void BusFault_Handler(void) __attribute__((weak, alias("HardFault_Handler")));
void UsageFault_Handler(void) __attribute__((weak, alias("HardFault_Handler")));
void SVC_Handler(void) __attribute__((weak, alias("Default_Handler")));
void DebugMon_Handler(void) __attribute__((weak, alias("Default_Handler")));
void PendSV_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));

typedef void (*vector_t)(void);

/* 16 system exceptions + 32 external IRQs (AN386 has 32), all default. */
__attribute__((section(".isr_vector"), used))
const vector_t g_vectors[16 + 32] = {
    (vector_t)(uintptr_t)&_estack,
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0, 0, 0, 0,
    SVC_Handler,
    DebugMon_Handler,
    0,
    PendSV_Handler,
    SysTick_Handler,
    [16 ... 47] = Default_Handler,
};
