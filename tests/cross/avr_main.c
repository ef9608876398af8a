/* ATmega328P (simavr): print the hash on UART0, then stop the simulator (cli; sleep). */
#include <stdint.h>
#include <avr/io.h>

uint32_t cross_run(void);
void cross_print_hex32(uint32_t x);

static void cross_putc(char c)
{
    while ((UCSR0A & (1 << UDRE0)) == 0) {
    }
    UDR0 = (uint8_t)c;
}

void cross_print_hex32(uint32_t x)
{
    static const char digits[] = "0123456789abcdef";
    int8_t i;
    cross_putc('H');
    cross_putc('A');
    cross_putc('S');
    cross_putc('H');
    cross_putc(' ');
    for (i = 28; i >= 0; i -= 4) {
        cross_putc(digits[(x >> i) & 0xFU]);
    }
    cross_putc('\n');
}

int main(void)
{
    UCSR0B = (uint8_t)(1 << TXEN0);
    cross_print_hex32(cross_run());
    __asm__ __volatile__("cli\n\tsleep" ::: "memory");
    for (;;) {
    }
}
