/*
 * PIL port for the ATmega328P under simavr (or real hardware): USART0 at 2 Mbit/s
 * (U2X, UBRR = 0 at 16 MHz), the vector in program memory, marks as writes of the id to GPIOR0
 * (one `out` instruction; the simavr runner records avr->cycle at each write).  exit() ends
 * in .fini0 with `cli; sleep`, which stops simavr with the status still in r24.  Test support.
 */
#include "pil.h"
#include "avr_usart0.h"

#include <avr/io.h>
#include <avr/pgmspace.h>

void pil_port_init(void)
{
    avr_usart0_init();
}

void pil_port_write(const char *s, uint16_t n)
{
    uint16_t k;
    for (k = 0U; k < n; ++k) {
        while ((UCSR0A & (1U << UDRE0)) == 0U) {
        }
        UDR0 = (uint8_t)s[k];
    }
}

uint8_t pil_port_vector_byte(uint32_t i)
{
    return pgm_read_byte(&pil_vector[(uint16_t)i]);
}

void pil_port_mark(uint8_t id)
{
    PIL_MARK(id);
}

/* exit(status) runs the .fini sections down to .fini0 with the status in r24: stop there
 * (file-scope asm, so that no compiler-generated code can touch r24 first). */
__asm__(".section .fini0,\"ax\",@progbits\n\tcli\n\tsleep\n\t.text\n");
