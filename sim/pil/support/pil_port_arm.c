/*
 * PIL port for Cortex-M under QEMU: output through semihosting (newlib rdimon), exit status via
 * semihosting exit.  Marks: pil_port_mark is a separate, never-inlined function; the host finds
 * its entry address in the ELF and counts the executed instructions between consecutive entries
 * in QEMU's one-instruction-per-block execution trace.  Test support, see pil.h.
 */
#include "pil.h"

#include <unistd.h>

void pil_port_init(void)
{
}

void pil_port_write(const char *s, uint16_t n)
{
    (void)write(1, s, n);
}

uint8_t pil_port_vector_byte(uint32_t i)
{
    return pil_vector[i];
}

__attribute__((noinline, noipa)) void pil_port_mark(uint8_t id)
{
    __asm__ volatile("" : : "r"(id) : "memory");
}
