/*
 * Stand-in for what a STM32CubeF4 project's main.c sees through "main.h" -> stm32f4xx_hal.h:
 * the CMSIS device header's peripheral and bit names (stm32f411xe.h), core_cm4.h's SysTick,
 * and the HAL's types and functions (stm32f4xx_hal.h, stm32f4xx_hal_tim.h, _gpio.h).  Names and
 * shapes as in STMicroelectronics/STM32CubeF4 (not its code): enough that a clash with
 * climbgen's headers (a macro defined twice, a type or function declared differently) fails
 * to compile under -Werror.
 */
#ifndef STM32F4XX_HAL_STANDIN_H
#define STM32F4XX_HAL_STANDIN_H
#include <stdint.h>

#define __IO volatile
#define UNUSED(X) (void)X
#define HSI_VALUE 16000000U
#define HSE_VALUE 25000000U

typedef struct { __IO uint32_t CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR,
                 RCR, CCR1, CCR2, CCR3, CCR4, BDTR, DCR, DMAR, OR; } TIM_TypeDef;
typedef struct { __IO uint32_t MODER, OTYPER, OSPEEDR, PUPDR, IDR, ODR, BSRR, LCKR, AFR[2]; } GPIO_TypeDef;
typedef struct { __IO uint32_t CR, PLLCFGR, CFGR, CIR; } RCC_TypeDef;
typedef struct { __IO uint32_t CTRL, LOAD, VAL, CALIB; } SysTick_Type;

#define PERIPH_BASE 0x40000000UL
#define TIM1 ((TIM_TypeDef *)0x40010000UL)
#define TIM2 ((TIM_TypeDef *)0x40000000UL)
#define TIM3 ((TIM_TypeDef *)0x40000400UL)
#define TIM4 ((TIM_TypeDef *)0x40000800UL)
#define TIM5 ((TIM_TypeDef *)0x40000C00UL)
#define GPIOA ((GPIO_TypeDef *)0x40020000UL)
#define GPIOB ((GPIO_TypeDef *)0x40020400UL)
#define RCC ((RCC_TypeDef *)0x40023800UL)
#define SysTick ((SysTick_Type *)0xE000E010UL)
#define TIM_CR1_CEN_Pos (0U)
#define TIM_CR1_CEN (0x1UL << TIM_CR1_CEN_Pos)
#define TIM_CR1_ARPE (0x1UL << 7U)
#define TIM_SMCR_SMS (0x10007UL)
#define TIM_EGR_UG (0x1UL << 0U)
#define TIM_CCER_CC1E (0x1UL << 0U)
#define TIM_CCER_CC2E (0x1UL << 4U)
#define TIM_CCMR1_OC1PE (0x1UL << 3U)
#define TIM_BDTR_MOE (0x1UL << 15U)
#define RCC_CR_PLLON (0x1UL << 24U)
#define RCC_APB1ENR_TIM2EN (0x1UL << 0U)
#define FLASH_ACR_LATENCY (0xFUL << 0U)
#define GPIO_PIN_0 ((uint16_t)0x0001)
#define GPIO_AF1_TIM1 ((uint8_t)0x01)
#define GPIO_AF2_TIM3 ((uint8_t)0x02)
#define TIM_CHANNEL_1 0x00000000U
#define TIM_ENCODERMODE_TI12 (TIM_SMCR_SMS_0 | TIM_SMCR_SMS_1)

typedef enum { HAL_OK = 0x00U, HAL_ERROR = 0x01U, HAL_BUSY = 0x02U, HAL_TIMEOUT = 0x03U } HAL_StatusTypeDef;
typedef struct { TIM_TypeDef *Instance; } TIM_HandleTypeDef;

extern uint32_t SystemCoreClock;
extern __IO uint32_t uwTick;
void SystemInit(void);
HAL_StatusTypeDef HAL_Init(void);
HAL_StatusTypeDef HAL_InitTick(uint32_t TickPriority);
void HAL_IncTick(void);
uint32_t HAL_GetTick(void);
void HAL_Delay(uint32_t Delay);
void HAL_SYSTICK_Callback(void);
HAL_StatusTypeDef HAL_TIM_PWM_Start(TIM_HandleTypeDef *htim, uint32_t Channel);
void Error_Handler(void);
void SystemClock_Config(void);
#endif
