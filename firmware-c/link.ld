/* The C images' memory map, the same as firmware/memory.x: the lm3s6965evb's 256 KiB flash
 * and 64 KiB SRAM; mps2-an386 maps 4 MiB of SSRAM at each origin, so one image fits both. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 64K
}

ENTRY(wdrq_reset)

/* The stack grows down from the top of RAM to the end of .bss. */
_stack_start = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
  .vector_table ORIGIN(FLASH) :
  {
    KEEP(*(.vector_table))
  } > FLASH

  .text :
  {
    *(.text .text.*)
  } > FLASH

  .rodata : ALIGN(8)
  {
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > FLASH

  .ARM.exidx :
  {
    *(.ARM.exidx .ARM.exidx.* .gnu.linkonce.armexidx.*)
  } > FLASH

  .data : ALIGN(4)
  {
    _data_start = .;
    *(.data .data.*)
    . = ALIGN(4);
    _data_end = .;
  } > RAM AT > FLASH
  _data_load = LOADADDR(.data);

  .bss (NOLOAD) : ALIGN(8)
  {
    _bss_start = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(8);
    _bss_end = .;
  } > RAM
  _stack_end = _bss_end;
}
