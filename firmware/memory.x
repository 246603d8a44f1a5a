/* One memory map for both QEMU boards: the lm3s6965evb's 256 KiB flash and 64 KiB SRAM.
 * mps2-an386 maps 4 MiB of SSRAM at each of these origins, so the same image fits both. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 64K
}
