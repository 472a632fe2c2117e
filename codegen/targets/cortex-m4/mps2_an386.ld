/*
 * Linker script for QEMU "mps2-an386" (ARM MPS2 + AN386, Cortex-M4F).
 *
 *   FLASH : ZBT SSRAM1, 4 MiB at 0x00000000 (vector table, code, rodata, .data LMA)
 *   RAM   : ZBT SSRAM2/3, 4 MiB at 0x20000000 (.data, .bss, heap, stack)
 *
 * Stack: the top RT_STACK_SIZE bytes of RAM, [_sstack, _estack).  The reset
 * handler paints it with 0xDEADBEEF-style pattern so that rt_stack_used_bytes()
 * can report the high-water mark.  Override the size at link time with
 *   -Wl,--defsym=RT_STACK_SIZE=0x8000
 * Heap (only used by newlib stdio/printf, never by generated solver code):
 *   [end, _sstack)
 */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

RT_STACK_SIZE = DEFINED(RT_STACK_SIZE) ? RT_STACK_SIZE : 0x10000;  /* 64 KiB */
_estack = ORIGIN(RAM) + LENGTH(RAM);
_sstack = _estack - RT_STACK_SIZE;

SECTIONS
{
  .isr_vector : ALIGN(4)
  {
    KEEP(*(.isr_vector))
  } > FLASH

  .text : ALIGN(4)
  {
    *(.text .text.* .gnu.linkonce.t.*)
    *(.glue_7) *(.glue_7t) *(.vfp11_veneer) *(.v4_bx)
    KEEP(*(.init))
    KEEP(*(.fini))
    . = ALIGN(4);
  } > FLASH

  .rodata : ALIGN(4)
  {
    *(.rodata .rodata.* .gnu.linkonce.r.*)
    . = ALIGN(4);
  } > FLASH

  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx :
  {
    __exidx_start = .;
    *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    __exidx_end = .;
  } > FLASH

  .preinit_array : { PROVIDE_HIDDEN(__preinit_array_start = .); KEEP(*(.preinit_array*)); PROVIDE_HIDDEN(__preinit_array_end = .); } > FLASH
  .init_array    : { PROVIDE_HIDDEN(__init_array_start = .); KEEP(*(SORT(.init_array.*))); KEEP(*(.init_array*)); PROVIDE_HIDDEN(__init_array_end = .); } > FLASH
  .fini_array    : { PROVIDE_HIDDEN(__fini_array_start = .); KEEP(*(SORT(.fini_array.*))); KEEP(*(.fini_array*)); PROVIDE_HIDDEN(__fini_array_end = .); } > FLASH

  _sidata = LOADADDR(.data);

  .data : ALIGN(4)
  {
    _sdata = .;
    *(.data .data.* .gnu.linkonce.d.*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH

  .bss (NOLOAD) : ALIGN(4)
  {
    _sbss = .;
    __bss_start__ = _sbss;
    *(.bss .bss.* .gnu.linkonce.b.*)
    *(COMMON)
    . = ALIGN(8);
    _ebss = .;
    __bss_end__ = _ebss;
  } > RAM

  /* newlib's _sbrk (librdimon) grows the heap upward from 'end'. */
  PROVIDE(end = _ebss);
  PROVIDE(_end = _ebss);
  PROVIDE(__end__ = _ebss);
  PROVIDE(__heap_limit = _sstack);

  ASSERT(_ebss <= _sstack, "RAM overflow: .data+.bss collide with the stack region")

  /DISCARD/ : { *(.ARM.attributes.discard) }
}
