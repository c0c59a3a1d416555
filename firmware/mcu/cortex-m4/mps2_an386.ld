/* Linker script of the ROSFuse demo for QEMU's mps2-an386 (Cortex-M4F). The board has 4 MB of
 * code RAM at 0x0 and 4 MB of data RAM at 0x20000000; the regions below are cut down to the
 * Teensy 3.6 of thesis 4.1.13 (1 MB flash, 256 KB RAM), so a program that links here fits it. */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 1024K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 256K
}

STACK_SIZE = DEFINED(STACK_SIZE) ? STACK_SIZE : 4K;

SECTIONS
{
  .text :
  {
    KEEP(*(.isr_vector))
    *(.text*)
    *(.rodata*)
    . = ALIGN(4);
  } > FLASH

  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

  _sidata = LOADADDR(.data);
  .data : ALIGN(4)
  {
    _sdata = .;
    *(.data*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH

  .bss (NOLOAD) : ALIGN(4)
  {
    _sbss = .;
    *(.bss*)
    *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > RAM

  /* no heap: the stack is reserved here so that a program too big for RAM fails to link */
  .stack (NOLOAD) : ALIGN(8)
  {
    . += STACK_SIZE;
  } > RAM

  _estack = ORIGIN(RAM) + LENGTH(RAM);
}
