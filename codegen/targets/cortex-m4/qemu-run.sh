#!/bin/sh
# usage: qemu-run.sh FW.elf [TIMEOUT_S] [ICOUNT_SHIFT]
# Runs FW.elf on QEMU mps2-an386 with semihosting and deterministic icount.
# Exit status = the firmware's main() return value (via SYS_EXIT_EXTENDED),
# 128+exception number after a fault, 124 on timeout.
ELF=${1:?usage: qemu-run.sh FW.elf [timeout_s] [icount_shift]}
TMO=${2:-60}
SHIFT=${3:-6}
exec timeout "$TMO" qemu-system-arm -M mps2-an386 -nographic -monitor none -serial none \
    -semihosting -icount shift="$SHIFT",align=off,sleep=off -kernel "$ELF"
