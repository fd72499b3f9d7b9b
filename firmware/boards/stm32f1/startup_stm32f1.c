/*
 * STM32F1 (Cortex-M3) start-up: vector table and reset handler, no vendor SDK.
 * Common to the STM32F100 (QEMU stm32vldiscovery) and the STM32F103 (robot
 * board): only the core vectors, SysTick, USART1 (IRQ 37 on both), and for the
 * patrol robot's board layer ADC1_2 (IRQ 18) and TIM2 (IRQ 28) are used.
 * Every other exception, and any fault, resets the MCU (SYSRESETREQ).
 */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(void);

void Reset_Handler(void);
void Fault_Handler(void);
void SysTick_Handler(void);
void USART1_IRQHandler(void);
void ADC1_2_IRQHandler(void);
void TIM2_IRQHandler(void);

#define SCB_AIRCR (*(volatile uint32_t *)0xE000ED0Cu)

void Fault_Handler(void)
{
    SCB_AIRCR = 0x05FA0004u;                 /* VECTKEY | SYSRESETREQ */
    for (;;) {
    }
}

/* Weak, so that a board file may leave them out. */
void SysTick_Handler(void) __attribute__((weak, alias("Fault_Handler")));
void USART1_IRQHandler(void) __attribute__((weak, alias("Fault_Handler")));
void ADC1_2_IRQHandler(void) __attribute__((weak, alias("Fault_Handler")));
void TIM2_IRQHandler(void) __attribute__((weak, alias("Fault_Handler")));

#define N_IRQ 68                              /* F103 high density has 60; F100 up to 61 */
#define F Fault_Handler
#define F8 F, F, F, F, F, F, F, F

typedef void (*vector_t)(void);
typedef struct {
    void *initial_sp;
    vector_t core[15];                        /* Reset .. SysTick */
    vector_t irq[N_IRQ];
} vector_table_t;

__attribute__((section(".isr_vector"), used))
const vector_table_t it3_vector_table = {
    &_estack,
    {
        Reset_Handler,   /*  1 Reset */
        Fault_Handler,   /*  2 NMI */
        Fault_Handler,   /*  3 HardFault */
        Fault_Handler,   /*  4 MemManage */
        Fault_Handler,   /*  5 BusFault */
        Fault_Handler,   /*  6 UsageFault */
        0, 0, 0, 0,      /*  7..10 reserved */
        Fault_Handler,   /* 11 SVCall */
        Fault_Handler,   /* 12 DebugMon */
        0,               /* 13 reserved */
        Fault_Handler,   /* 14 PendSV */
        SysTick_Handler, /* 15 SysTick */
    },
    {
        F8, F8, F, F,                           /* IRQ 0..17 */
        ADC1_2_IRQHandler,                      /* IRQ 18 */
        F8, F,                                  /* IRQ 19..27 */
        TIM2_IRQHandler,                        /* IRQ 28 */
        F8,                                     /* IRQ 29..36 */
        USART1_IRQHandler,                      /* IRQ 37 */
        F8, F8, F8, F, F, F, F, F, F,           /* IRQ 38..67 */
    },
};

void Reset_Handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss; dst++) *dst = 0u;
    (void)main();
    Fault_Handler();
}
