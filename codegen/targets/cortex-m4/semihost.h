/* Minimal ARM semihosting calls (usable without newlib, e.g. in fault handlers). */
#ifndef RT_SEMIHOST_H
#define RT_SEMIHOST_H

#include <stdint.h>

#define SH_SYS_WRITE0         0x04u
#define SH_SYS_EXIT           0x18u  /* angel_SWIReason_ReportException */
#define SH_SYS_EXIT_EXTENDED  0x20u  /* semihosting v2: {reason, subcode} block */

#define ADP_Stopped_ApplicationExit    0x20026u
#define ADP_Stopped_RunTimeErrorUnknown 0x20023u

/* Raw semihosting call: r0 = op, r1 = arg; returns r0. */
static inline uint32_t sh_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* Write a NUL-terminated string to the host console (SYS_WRITE0). */
void sh_puts(const char *s);
/* Write "0x%08x" (no allocation, no stdio). */
void sh_puthex(uint32_t v);
/* Write an unsigned decimal number (no stdio). */
void sh_putu(uint32_t v);

/* Terminate QEMU with exit status `code` (0..255).  Never returns. */
void sh_exit(int code) __attribute__((noreturn));

#endif
