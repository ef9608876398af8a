/* QEMU mps2-an385 (Cortex-M3): 4 MB flash at 0, 4 MB RAM at 0x20000000. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
INCLUDE arm_sections.ld
