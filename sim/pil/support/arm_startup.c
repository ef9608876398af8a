/*
 * Minimal Cortex-M startup for every program the harness (sim/pil/targets.py) runs under QEMU,
 * PIL programs and test programs alike (test support, not product code): vector table in
 * .vectors (placed at address 0 by the linker script), reset handler that copies .data, zeroes
 * .bss, opens the semihosting handles and calls exit(main()); every fault or unexpected interrupt exits with PIL_EXIT_FAULT, so a crash is a distinct failure, not a hang.
 */
#include <stdint.h>
#include <stdlib.h>

#include "pil_exit.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern void initialise_monitor_handles(void);
extern int main(void);

void pil_reset_handler(void);
void pil_fault_handler(void);

void pil_reset_handler(void)
{
    uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; ++dst) {
        *dst = 0U;
    }
    initialise_monitor_handles();
    exit(main());
}

void pil_fault_handler(void)
{
    _Exit(PIL_EXIT_FAULT);
}

/* -nostartfiles drops crti/crtn: newlib's __libc_init_array / __libc_fini_array want these. */
void _init(void);
void _fini(void);
void _init(void)
{
}
void _fini(void)
{
}

typedef void (*pil_vector_fn)(void);

__attribute__((section(".vectors"), used)) static const pil_vector_fn pil_vectors[16] = {
    (pil_vector_fn)(uintptr_t)&_estack,
    pil_reset_handler,
    pil_fault_handler, /* NMI */
    pil_fault_handler, /* HardFault */
    pil_fault_handler, /* MemManage (M3) */
    pil_fault_handler, /* BusFault (M3) */
    pil_fault_handler, /* UsageFault (M3) */
    0, 0, 0, 0,
    pil_fault_handler, /* SVCall */
    pil_fault_handler, /* DebugMon */
    0,
    pil_fault_handler, /* PendSV */
    pil_fault_handler, /* SysTick */
};
