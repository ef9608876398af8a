/*
 * A plain C program on the ATmega328P under simavr (test support, linked by the harness,
 * sim/pil/targets.py, around programs that are not PIL programs): stdout goes to USART0 at
 * 2 Mbit/s (U2X, UBRR = 0 at 16 MHz) from before main(), and exit() ends in .fini0 with
 * `cli; sleep`, which stops simavr with the exit status still in r24 (as pil_port_avr.c).
 */
#include <stdio.h>

#include "avr_usart0.h"

static int avr_stdio_putc(char c, FILE *f)
{
    (void)f;
    avr_usart0_put((uint8_t)c);
    return 0;
}

static FILE avr_stdio_uart = FDEV_SETUP_STREAM(avr_stdio_putc, NULL, _FDEV_SETUP_WRITE);

/* A constructor: run by the C runtime (.init6) before main(). */
void avr_stdio_init(void) __attribute__((constructor));
void avr_stdio_init(void)
{
    avr_usart0_init();
    stdout = &avr_stdio_uart;
}

/* exit(status) runs the .fini sections down to .fini0 with the status in r24: stop there. */
__asm__(".section .fini0,\"ax\",@progbits\n\tcli\n\tsleep\n\t.text\n");
