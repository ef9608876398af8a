/* Cortex-M (QEMU mps2-an385, semihosting): vector table, reset handler, print the hash. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern void initialise_monitor_handles(void);
uint32_t cross_run(void);
void cross_print_hex32(uint32_t x);
void reset_handler(void);
void fault_handler(void);
int main(void);
void _init(void);
void _fini(void);

__attribute__((section(".vectors"), used))
static void (*const vectors[16])(void) = {
    (void (*)(void))(uintptr_t)&_estack, reset_handler, fault_handler, fault_handler,
    fault_handler, fault_handler, fault_handler, 0, 0, 0, 0, fault_handler, fault_handler, 0,
    fault_handler, fault_handler,
};

void _init(void) {}
void _fini(void) {}

void cross_print_hex32(uint32_t x) { printf("HASH %08lx\n", (unsigned long)x); }

void fault_handler(void) { exit(99); }

void reset_handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) { *dst++ = *src++; }
    for (dst = &_sbss; dst < &_ebss;) { *dst++ = 0U; }
    initialise_monitor_handles();
    exit(main());
}

int main(void)
{
    cross_print_hex32(cross_run());
    return 0;
}
