/*
 * The Cortex-M port's register setup, observed: hal_stm32.c built against a stand-in stm32.h
 * whose registers live in RAM (stm32_mock_reg, same addresses as the real parts), run on QEMU
 * (mps2, semihosting) through main.c's cross_run().  Prints every register the port wrote
 * ("REG <phase> <address> <value>") after stm32_port_init() and after each axis' hal_ calls;
 * tests/test_cortex_map.py checks them against the robot.toml mapping.
 */
#include <stdint.h>
#include <stdio.h>
#include "stm32.h"
#include "stm32_port.h"

uint32_t cross_run(void);

#define MOCK_APB_BASE 0x40000000UL   /* TIMx, USART2, RCC, FLASH, F1/F4 GPIO: 0x40000000..+192K */
#define MOCK_APB_WORDS (0x30000UL / 4UL)
#define MOCK_IOP_BASE 0x50000000UL   /* G0 GPIO (IOPORT) */
#define MOCK_IOP_WORDS (0x2000UL / 4UL)
static volatile uint32_t mock_apb[MOCK_APB_WORDS];
static volatile uint32_t mock_iop[MOCK_IOP_WORDS];
static volatile uint32_t mock_other;

volatile uint32_t *stm32_mock_reg(uint32_t addr)
{
    if (addr >= MOCK_APB_BASE && addr < MOCK_APB_BASE + 4UL * MOCK_APB_WORDS) {
        return &mock_apb[(addr - MOCK_APB_BASE) / 4UL];
    }
    if (addr >= MOCK_IOP_BASE && addr < MOCK_IOP_BASE + 4UL * MOCK_IOP_WORDS) {
        return &mock_iop[(addr - MOCK_IOP_BASE) / 4UL];
    }
    printf("UNMAPPED %08lx\n", (unsigned long)addr);
    return &mock_other;
}

static void dump(const char *phase)
{
    uint32_t i;

    for (i = 0U; i < MOCK_APB_WORDS; i++) {
        if (mock_apb[i] != 0UL) {
            printf("REG %s %08lx %08lx\n", phase, (unsigned long)(MOCK_APB_BASE + 4UL * i),
                   (unsigned long)mock_apb[i]);
        }
    }
    for (i = 0U; i < MOCK_IOP_WORDS; i++) {
        if (mock_iop[i] != 0UL) {
            printf("REG %s %08lx %08lx\n", phase, (unsigned long)(MOCK_IOP_BASE + 4UL * i),
                   (unsigned long)mock_iop[i]);
        }
    }
}

/* Counter of timer n (TIM1 .. TIM5 where the family has it) preset to 1000 + n. */
static void preset_counters(void)
{
    STM32_TIM1->CNT = 1001UL;
    STM32_TIM2->CNT = 1002UL;
    STM32_TIM3->CNT = 1003UL;
#if defined(STM32_TIM4)
    STM32_TIM4->CNT = 1004UL;
#endif
#if defined(STM32_TIM5)
    STM32_TIM5->CNT = 1005UL;
#endif
}

uint32_t cross_run(void)
{
    uint8_t axis;
    char phase[16];

    stm32_port_init();
    dump("init");
    for (axis = 0U; axis < (uint8_t)CLIMBGEN_NUM_AXES; axis++) {
        preset_counters();
        GPIO_BSRR(STM32_GPIOA) = 0UL;                  /* write-only on the part: keep the last */
        GPIO_BSRR(STM32_GPIOB) = 0UL;
        printf("COUNT %u %u\n", (unsigned)axis, (unsigned)hal_encoder_counter(axis));
        hal_enable(axis, 1U);
        hal_pwm_write(axis, (uint16_t)(100U + axis));
        hal_dir_write(axis, 1U, 0U);
        (void)snprintf(phase, sizeof phase, "axis%u", (unsigned)axis);
        dump(phase);
    }
    return 0UL;
}
