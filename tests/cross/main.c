/* Every target: print the scenario hash on stdout (host: stdout; Cortex-M: semihosting;
 * ATmega328P: USART0), through the harness's C runtime (sim/pil/targets.py). */
#include <stdio.h>
#include <stdint.h>
uint32_t cross_run(void);
void cross_print_hex32(uint32_t x) { printf("HASH %08lx\n", (unsigned long)x); }
int main(void) { cross_print_hex32(cross_run()); return 0; }
