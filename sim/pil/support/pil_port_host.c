/* PIL port for the host (gcc): stdout, exit status, no marks.  Test support, see pil.h. */
#include "pil.h"

#include <stdio.h>

void pil_port_init(void)
{
}

void pil_port_write(const char *s, uint16_t n)
{
    (void)fwrite(s, 1U, n, stdout);
}

uint8_t pil_port_vector_byte(uint32_t i)
{
    return pil_vector[i];
}

void pil_port_mark(uint8_t id)
{
    (void)id;
}
