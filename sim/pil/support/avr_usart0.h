/*
 * USART0 of the ATmega328P as the harness's programs use it under simavr (test support):
 * 2 Mbit/s (U2X, UBRR = 0 at 16 MHz), 8N1, transmit only, polled.  Shared by the PIL port
 * (pil_port_avr.c) and the plain-program runtime (avr_stdio.c).
 */
#ifndef AVR_USART0_H
#define AVR_USART0_H

#include <stdint.h>

#include <avr/io.h>

static inline void avr_usart0_init(void)
{
    UCSR0A = (uint8_t)(1U << U2X0);  /* before UBRR: simavr derives the baud rate on that write */
    UBRR0H = 0U;
    UBRR0L = 0U;
    UCSR0B = (uint8_t)(1U << TXEN0);
    UCSR0C = (uint8_t)((1U << UCSZ01) | (1U << UCSZ00));
}

static inline void avr_usart0_put(uint8_t c)
{
    while ((UCSR0A & (1U << UDRE0)) == 0U) {
    }
    UDR0 = c;
}

#endif /* AVR_USART0_H */
