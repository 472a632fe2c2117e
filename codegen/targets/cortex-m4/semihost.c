#include "semihost.h"

void sh_puts(const char *s) { (void)sh_call(SH_SYS_WRITE0, s); }

void sh_puthex(uint32_t v)
{
    char b[11];
    static const char hx[] = "0123456789abcdef";
    b[0] = '0';
    b[1] = 'x';
    for (int i = 0; i < 8; ++i) b[2 + i] = hx[(v >> (28 - 4 * i)) & 0xFu];
    b[10] = '\0';
    sh_puts(b);
}

void sh_putu(uint32_t v)
{
    char b[11];
    int i = 10;
    b[i] = '\0';
    do { b[--i] = (char)('0' + v % 10u); v /= 10u; } while (v != 0u);
    sh_puts(&b[i]);
}

void sh_exit(int code)
{
    /* Semihosting v2 SYS_EXIT_EXTENDED: QEMU exits with status `subcode`.
     * (Plain SYS_EXIT 0x18 on AArch32 only distinguishes 0 / 1, because r1
     * holds the reason code itself, not a parameter block.) */
    const uint32_t blk[2] = { ADP_Stopped_ApplicationExit, (uint32_t)code };
    (void)sh_call(SH_SYS_EXIT_EXTENDED, blk);
    /* Fallback for hosts without SYS_EXIT_EXTENDED: 0x18, success vs failure. */
    (void)sh_call(SH_SYS_EXIT, (const void *)(uintptr_t)(code == 0 ? ADP_Stopped_ApplicationExit
                                                                   : ADP_Stopped_RunTimeErrorUnknown));
    for (;;) { __asm__ volatile("wfi"); }
}
