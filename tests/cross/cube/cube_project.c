/*
 * Stand-in for the files a STM32CubeMX/CubeIDE project brings (startup_stm32f411xe.s,
 * system_stm32f4xx.c, stm32f4xx_hal.c, stm32f4xx_it.c, main.c), with the global names they
 * define (STMicroelectronics/STM32CubeF4): the vector table g_pfnVectors in .isr_vector,
 * Reset_Handler, every core exception handler, the timer and USART IRQ handlers, SystemInit,
 * SystemCoreClock, the HAL tick (uwTick, HAL_IncTick, HAL_GetTick, HAL_InitTick), HAL_Init,
 * SystemClock_Config, Error_Handler.  All strong definitions: linked with climbgen's in-Cube
 * sources, any of these that climbgen also defined would be a duplicate symbol.  main() is the
 * documented integration: SysTick_Handler() ticks HAL and calls stm32_port_tick_isr().
 */
#include "stm32f4xx_hal.h"
#include "climbgen.h"
#include "stm32_port.h"

extern uint32_t _estack, _sidata, _sdata, _edata, _sbss, _ebss;
void Reset_Handler(void);
void Default_Handler(void);
void NMI_Handler(void);
void HardFault_Handler(void);
void MemManage_Handler(void);
void BusFault_Handler(void);
void UsageFault_Handler(void);
void SVC_Handler(void);
void DebugMon_Handler(void);
void PendSV_Handler(void);
void SysTick_Handler(void);
void TIM1_BRK_TIM9_IRQHandler(void);
void TIM1_UP_TIM10_IRQHandler(void);
void TIM1_TRG_COM_TIM11_IRQHandler(void);
void TIM1_CC_IRQHandler(void);
void TIM2_IRQHandler(void);
void TIM3_IRQHandler(void);
void TIM4_IRQHandler(void);
void TIM5_IRQHandler(void);
void USART2_IRQHandler(void);
int main(void);

uint32_t SystemCoreClock = 16000000U;
const uint8_t AHBPrescTable[16] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3, 4, 6, 7, 8, 9};
const uint8_t APBPrescTable[8] = {0, 0, 0, 0, 1, 2, 3, 4};
__IO uint32_t uwTick;
uint32_t uwTickPrio = 16U;
static climbgen_t cg;

__attribute__((section(".isr_vector"), used))
void (*const g_pfnVectors[])(void) = {
    (void (*)(void))(uintptr_t)&_estack, Reset_Handler, NMI_Handler, HardFault_Handler,
    MemManage_Handler, BusFault_Handler, UsageFault_Handler, 0, 0, 0, 0, SVC_Handler,
    DebugMon_Handler, 0, PendSV_Handler, SysTick_Handler,
    TIM1_BRK_TIM9_IRQHandler, TIM1_UP_TIM10_IRQHandler, TIM1_TRG_COM_TIM11_IRQHandler,
    TIM1_CC_IRQHandler, TIM2_IRQHandler, TIM3_IRQHandler, TIM4_IRQHandler, TIM5_IRQHandler,
    USART2_IRQHandler,
};

void Reset_Handler(void)
{
    uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;

    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; dst++) {
        *dst = 0U;
    }
    SystemInit();
    (void)main();
    for (;;) {
    }
}

void Default_Handler(void) { for (;;) { } }
void NMI_Handler(void) { Default_Handler(); }
void HardFault_Handler(void) { Default_Handler(); }
void MemManage_Handler(void) { Default_Handler(); }
void BusFault_Handler(void) { Default_Handler(); }
void UsageFault_Handler(void) { Default_Handler(); }
void SVC_Handler(void) { }
void DebugMon_Handler(void) { }
void PendSV_Handler(void) { }
void TIM1_BRK_TIM9_IRQHandler(void) { }
void TIM1_UP_TIM10_IRQHandler(void) { }
void TIM1_TRG_COM_TIM11_IRQHandler(void) { }
void TIM1_CC_IRQHandler(void) { }
void TIM2_IRQHandler(void) { }
void TIM3_IRQHandler(void) { }
void TIM4_IRQHandler(void) { }
void TIM5_IRQHandler(void) { }
void USART2_IRQHandler(void) { }

void SystemInit(void) { }
HAL_StatusTypeDef HAL_InitTick(uint32_t TickPriority) { uwTickPrio = TickPriority; return HAL_OK; }
HAL_StatusTypeDef HAL_Init(void) { return HAL_InitTick(15U); }
void HAL_IncTick(void) { uwTick += 1U; }
uint32_t HAL_GetTick(void) { return uwTick; }
void HAL_Delay(uint32_t Delay) { uint32_t t0 = HAL_GetTick(); while ((HAL_GetTick() - t0) < Delay) { } }
void HAL_SYSTICK_Callback(void) { }
HAL_StatusTypeDef HAL_TIM_PWM_Start(TIM_HandleTypeDef *htim, uint32_t Channel) { UNUSED(htim); UNUSED(Channel); return HAL_OK; }
void Error_Handler(void) { for (;;) { } }
void SystemClock_Config(void) { SystemCoreClock = 96000000U; }

/* stm32f4xx_it.c: Cube's SysTick at 1 kHz ticks HAL, then climbgen (Ts = 1 ms) */
void SysTick_Handler(void)
{
    HAL_IncTick();
    stm32_port_tick_isr();
}

int main(void)
{
    (void)HAL_Init();
    SystemClock_Config();
    stm32_port_init();
    climbgen_init(&cg);
    for (;;) {
        if (stm32_port_tick_due() != 0U) {
            climbgen_tick(&cg);
        }
    }
}
