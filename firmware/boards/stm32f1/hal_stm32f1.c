/*
 * it3gen HAL for STM32F1 (Cortex-M3): STM32F103 robot board and STM32F100
 * (QEMU -M stm32vldiscovery).  No vendor SDK; registers by address.
 * Only what both parts (and QEMU 7.2) have: RCC, USART1 on PA9/PA10 with
 * polled TX and RXNE interrupt into a ring buffer, SysTick, DWT.
 *
 * Clock: HSE (IT3_STM32_HSE_HZ) x PLL to IT3_STM32_SYSCLK_HZ (72 MHz, APB1 /2,
 * 2 flash wait states), capped at 24 MHz if DBGMCU says STM32F100.  Every
 * wait has a bound: no crystal -> stays on HSI 8 MHz.
 * Emulator: QEMU models no RCC (RCC_CR reads 0 where real parts read HSIRDY=1);
 * then the core runs at QEMU's fixed IT3_QEMU_SYSCLK_HZ (24 MHz for
 * stm32vldiscovery) and hal_cycles() counts virtual nanoseconds (SysTick
 * scaled by 1000 / 24), which with -icount shift=0 are executed instructions.
 * Hardware: hal_cycles() is DWT CYCCNT (core cycles), or SysTick extended to 32
 * bits by its interrupt if CYCCNT does not count.
 */
#include <stdint.h>
#include "it3_hal.h"

#ifndef IT3_BAUD
#define IT3_BAUD 1000000u
#endif
#ifndef IT3_STM32_HSE_HZ
#define IT3_STM32_HSE_HZ 8000000u
#endif
#ifndef IT3_STM32_SYSCLK_HZ
#define IT3_STM32_SYSCLK_HZ 72000000u
#endif
#ifndef IT3_QEMU_SYSCLK_HZ
#define IT3_QEMU_SYSCLK_HZ 24000000u
#endif
#ifndef IT3_RX_RING
#define IT3_RX_RING 128u                     /* power of two, <= 256 */
#endif

#define REG(a) (*(volatile uint32_t *)(a))

#define RCC_CR        REG(0x40021000u)
#define RCC_CFGR      REG(0x40021004u)
#define RCC_APB2ENR   REG(0x40021018u)
#define FLASH_ACR     REG(0x40022000u)
#define GPIOA_CRH     REG(0x40010804u)
#define USART1_SR     REG(0x40013800u)
#define USART1_DR     REG(0x40013804u)
#define USART1_BRR    REG(0x40013808u)
#define USART1_CR1    REG(0x4001380Cu)
#define SYST_CSR      REG(0xE000E010u)
#define SYST_RVR      REG(0xE000E014u)
#define SYST_CVR      REG(0xE000E018u)
#define NVIC_ISER1    REG(0xE000E104u)
#define NVIC_ICER1    REG(0xE000E184u)
#define SCB_ICSR      REG(0xE000ED04u)
#define SCB_DEMCR     REG(0xE000EDFCu)
#define DWT_CTRL      REG(0xE0001000u)
#define DWT_CYCCNT    REG(0xE0001004u)
#define DBGMCU_IDCODE REG(0xE0042000u)

#define RCC_CR_HSION   (1u << 0)
#define RCC_CR_HSIRDY  (1u << 1)
#define RCC_CR_HSEON   (1u << 16)
#define RCC_CR_HSERDY  (1u << 17)
#define RCC_CR_PLLON   (1u << 24)
#define RCC_CR_PLLRDY  (1u << 25)
#define USART_SR_RXNE  (1u << 5)
#define USART_SR_TXE   (1u << 7)
#define USART_SR_TC    (1u << 6)
#define USART_SR_ORE   (1u << 3)
#define USART1_IRQ_BIT (1u << (37u - 32u))
#define SYSTICK_MAX    0x00FFFFFFu
#define ICSR_PENDSTSET (1u << 26)

#define WAIT_LOOPS 200000u                   /* bound of every clock wait (~25 ms at 8 MHz) */

static uint32_t s_hclk = 8000000u;           /* core clock */
static uint8_t s_emulated;                   /* QEMU: no RCC */
static uint8_t s_dwt;                        /* hal_cycles = DWT CYCCNT */
static volatile uint32_t s_systick_wraps;

static volatile uint8_t s_rx[IT3_RX_RING];
static volatile uint8_t s_rx_head, s_rx_tail;  /* head: ISR writes, tail: main loop reads */
static volatile uint8_t s_rx_paused;

/* ---- clock ---------------------------------------------------------------- */

static int wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t value)
{
    uint32_t i;
    for (i = 0; i < WAIT_LOOPS; i++)
        if ((*reg & mask) == value) return 1;
    return 0;
}

static void clock_init(void)
{
    uint32_t sysclk = IT3_STM32_SYSCLK_HZ, dev, mul, cfgr;
    if ((RCC_CR & RCC_CR_HSIRDY) == 0u) {    /* no RCC model: QEMU */
        s_emulated = 1u;
        s_hclk = IT3_QEMU_SYSCLK_HZ;
        return;
    }
    dev = DBGMCU_IDCODE & 0xFFFu;            /* reads 0 on some F103 revisions without a debugger */
    if ((dev == 0x420u || dev == 0x428u) && sysclk > 24000000u) sysclk = 24000000u;   /* F100: 24 MHz max */
    mul = sysclk / IT3_STM32_HSE_HZ;
    if (mul < 2u || mul > 16u || sysclk == 8000000u) return;   /* stay on HSI */

    RCC_CR |= RCC_CR_HSEON;
    if (!wait_set(&RCC_CR, RCC_CR_HSERDY, RCC_CR_HSERDY)) {
        RCC_CR &= ~RCC_CR_HSEON;
        return;                              /* no crystal: HSI 8 MHz */
    }
    /* flash wait states before speeding up (bits reserved on F100, written only above 24 MHz) */
    if (sysclk > 48000000u) FLASH_ACR = (1u << 4) | 2u;
    else if (sysclk > 24000000u) FLASH_ACR = (1u << 4) | 1u;
    cfgr = (1u << 16)                        /* PLLSRC = HSE */
         | ((mul - 2u) << 18)                /* PLLMUL */
         | ((sysclk > 36000000u ? 4u : 0u) << 8);   /* PPRE1 = /2 above 36 MHz; AHB, APB2 /1 */
    RCC_CFGR = cfgr;
    RCC_CR |= RCC_CR_PLLON;
    if (!wait_set(&RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY)) {
        RCC_CR &= ~(RCC_CR_PLLON | RCC_CR_HSEON);
        RCC_CFGR = 0u;
        return;
    }
    RCC_CFGR = cfgr | 2u;                    /* SW = PLL */
    if (!wait_set(&RCC_CFGR, 0xCu, 0x8u)) {
        RCC_CFGR = 0u;
        return;
    }
    s_hclk = sysclk;
}

/* ---- cycle counter ---------------------------------------------------------- */

void SysTick_Handler(void);
void SysTick_Handler(void)
{
    s_systick_wraps++;
}

static void counter_init(void)
{
    SYST_RVR = SYSTICK_MAX;
    SYST_CVR = 0u;
    SYST_CSR = 7u;                           /* ENABLE | TICKINT | CLKSOURCE = core clock */
    if (s_emulated) return;                  /* QEMU has no DWT */
    SCB_DEMCR |= 1u << 24;                   /* TRCENA */
    DWT_CYCCNT = 0u;
    DWT_CTRL |= 1u;                          /* CYCCNTENA */
    __asm__ volatile("nop\n nop\n nop\n nop");
    s_dwt = DWT_CYCCNT != 0u;
    if (s_dwt) SYST_CSR = 0u;                /* not needed then: no periodic ISR jitter */
}

/* SysTick ticks since start, 56 bits: wraps (ISR) * 2^24 + elapsed in the current wrap. */
static uint64_t systick_ticks(void)
{
    uint32_t primask, wraps, val;
    __asm__ volatile("mrs %0, primask\n cpsid i" : "=r"(primask) : : "memory");
    wraps = s_systick_wraps;
    val = SYST_CVR;
    if (SCB_ICSR & ICSR_PENDSTSET) {         /* wrapped, ISR not run yet */
        val = SYST_CVR;
        wraps++;
    }
    __asm__ volatile("msr primask, %0" : : "r"(primask) : "memory");
    return ((uint64_t)wraps << 24) + (uint64_t)(SYSTICK_MAX - (val & SYSTICK_MAX));
}

uint32_t hal_cycles(void)
{
    if (s_dwt) return DWT_CYCCNT;
    if (s_emulated) return (uint32_t)((systick_ticks() * 1000u) / (IT3_QEMU_SYSCLK_HZ / 1000000u));
    return (uint32_t)systick_ticks();
}

uint32_t hal_cpu_hz(void)
{
    return s_emulated ? 1000000000u : s_hclk;
}

/* ---- UART -------------------------------------------------------------------- */

void USART1_IRQHandler(void);
/*
 * Ring full: leave the byte in DR and mask the IRQ in the NVIC until the main
 * loop has taken a byte.  On hardware further bytes then overrun (the frame
 * fails its CRC); an emulator with flow control (QEMU) simply waits.  (Masking
 * RXNEIE instead would not do: QEMU 7.2 does not lower the IRQ line for it.)
 */
void USART1_IRQHandler(void)
{
    uint32_t i;
    for (i = 0; i < 4u && (USART1_SR & (USART_SR_RXNE | USART_SR_ORE)); i++) {
        uint8_t next = (uint8_t)((s_rx_head + 1u) & (IT3_RX_RING - 1u));
        if (next == s_rx_tail) {
            NVIC_ICER1 = USART1_IRQ_BIT;
            s_rx_paused = 1u;
            return;
        }
        s_rx[s_rx_head] = (uint8_t)(USART1_DR & 0xFFu);   /* SR then DR read clears RXNE and ORE */
        s_rx_head = next;
    }
}

static void uart_init(void)
{
    uint32_t pclk2 = s_hclk;                 /* APB2 = AHB = core clock */
    RCC_APB2ENR |= (1u << 14) | (1u << 2) | (1u << 0);   /* USART1, GPIOA, AFIO */
    GPIOA_CRH = (GPIOA_CRH & ~0xFF0u) | 0x4B0u;        /* PA9 AF push-pull 50 MHz, PA10 input floating */
    USART1_BRR = (pclk2 + IT3_BAUD / 2u) / IT3_BAUD;
    USART1_CR1 = (1u << 13) | (1u << 5) | (1u << 3) | (1u << 2);   /* UE, RXNEIE, TE, RE */
    NVIC_ISER1 = USART1_IRQ_BIT;
}

int hal_uart_getc(uint8_t *c)
{
    uint8_t tail = s_rx_tail;
    if (tail == s_rx_head) return 0;
    *c = s_rx[tail];
    s_rx_tail = (uint8_t)((tail + 1u) & (IT3_RX_RING - 1u));
    if (s_rx_paused) {                       /* room again: take the byte waiting in DR */
        s_rx_paused = 0;
        NVIC_ISER1 = USART1_IRQ_BIT;
    }
    return 1;
}

void hal_uart_putc(uint8_t c)
{
    (void)wait_set(&USART1_SR, USART_SR_TXE, USART_SR_TXE);
    USART1_DR = c;
}

/* ---- HAL ----------------------------------------------------------------------- */

void hal_init(void)
{
    clock_init();
    counter_init();
    uart_init();
    __asm__ volatile("cpsie i" : : : "memory");
}

void hal_halt(void)
{
    (void)wait_set(&USART1_SR, USART_SR_TC, USART_SR_TC);
    __asm__ volatile("cpsid i" : : : "memory");
    for (;;) __asm__ volatile("wfi");
}
