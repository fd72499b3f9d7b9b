/*
 * The patrol robot's board layer (robot_hal.h) on the STM32F103 (Blue Pill), at register
 * level, no vendor library.  The clocks are hal_init's (firmware/boards/stm32f1/hal_stm32f1.c):
 * core 72 MHz = hal_cpu_hz(), APB1 /2 (36 MHz; its timers 72 MHz), APB2 /1; USART1 on PA9/PA10.
 *
 *   steppers   STEP left PB12, right PB13; DIR left PB14, right PB15; EN PB5 (both, active low,
 *              external pull-up).  TIM2 free-running at 1 MHz, CH1 (left) and CH2 (right) output
 *              compare interrupts (no output pins: PA0/PA1 stay the ADC's).
 *   I2C1       SCL PB6, SDA PB7, 400 kHz master, polled.
 *   ADC1       PA0 = IN0 (position rangefinder), PA1 = IN1 (obstacle rangefinder), EOC interrupt.
 *   IWDG       ~32 ms.   Reset cause: RCC_CSR.
 *   UART       USART1 through hal_uart_putc (polled).
 *   SPI1       the NRF24L01: SCK PA5, MISO PA6, MOSI PA7, CSN PA4, CE PB0, IRQ PB1; master, mode 0,
 *              at most 9 MHz, polled.
 *
 * Every register access goes through ROBOT_REG(address); the host tests build this file unchanged
 * with -DROBOT_REG_MODEL, which maps the accesses (and the interrupt masking) onto a register
 * model (tests/c/robot_stm32_regmodel/).  Every wait is bounded (hal_cycles or a loop count).
 */
#include <stdint.h>

#include "it3_hal.h"
#include "robot_hal.h"

#ifdef ROBOT_REG_MODEL
#include "robot_regmodel.h"          /* ROBOT_REG, robot_irq_save and robot_irq_restore of the model */
#else
#define ROBOT_REG(addr) (*(volatile uint32_t *)(addr))

/* Mask the interrupts (PRIMASK), returning the previous mask for robot_irq_restore. */
static inline uint32_t robot_irq_save(void)
{
    uint32_t primask;
    __asm__ volatile("mrs %0, primask\n cpsid i" : "=r"(primask) : : "memory");
    return primask;
}

static inline void robot_irq_restore(uint32_t primask)
{
    __asm__ volatile("msr primask, %0" : : "r"(primask) : "memory");
}
#endif

/* ---- registers ------------------------------------------------------------------------ */

#define RCC_CFGR        ROBOT_REG(0x40021004u)
#define RCC_APB2ENR     ROBOT_REG(0x40021018u)
#define RCC_APB1ENR     ROBOT_REG(0x4002101Cu)
#define RCC_CSR         ROBOT_REG(0x40021024u)

#define GPIOA_CRL       ROBOT_REG(0x40010800u)
#define GPIOA_BSRR      ROBOT_REG(0x40010810u)
#define GPIOB_CRL       ROBOT_REG(0x40010C00u)
#define GPIOB_CRH       ROBOT_REG(0x40010C04u)
#define GPIOB_IDR_ADDR  0x40010C08u
#define GPIOB_IDR       ROBOT_REG(GPIOB_IDR_ADDR)
#define GPIOB_BSRR      ROBOT_REG(0x40010C10u)
#define GPIOB_BRR       ROBOT_REG(0x40010C14u)

#define TIM2_CR1        ROBOT_REG(0x40000000u)
#define TIM2_DIER       ROBOT_REG(0x4000000Cu)
#define TIM2_SR         ROBOT_REG(0x40000010u)
#define TIM2_EGR        ROBOT_REG(0x40000014u)
#define TIM2_CCMR1      ROBOT_REG(0x40000018u)
#define TIM2_CNT        ROBOT_REG(0x40000024u)
#define TIM2_PSC        ROBOT_REG(0x40000028u)
#define TIM2_ARR        ROBOT_REG(0x4000002Cu)
#define TIM2_CCR(ch)    ROBOT_REG(0x40000034u + 4u * (uint32_t)(ch))   /* CCR1 left, CCR2 right */

#define I2C1_CR1_ADDR   0x40005400u
#define I2C1_CR1        ROBOT_REG(I2C1_CR1_ADDR)
#define I2C1_CR2        ROBOT_REG(0x40005404u)
#define I2C1_DR         ROBOT_REG(0x40005410u)
#define I2C1_SR1        ROBOT_REG(0x40005414u)
#define I2C1_SR2_ADDR   0x40005418u
#define I2C1_SR2        ROBOT_REG(I2C1_SR2_ADDR)
#define I2C1_CCR        ROBOT_REG(0x4000541Cu)
#define I2C1_TRISE      ROBOT_REG(0x40005420u)

#define ADC1_SR_ADDR    0x40012400u
#define ADC1_SR         ROBOT_REG(ADC1_SR_ADDR)
#define ADC1_CR1        ROBOT_REG(0x40012404u)
#define ADC1_CR2_ADDR   0x40012408u
#define ADC1_CR2        ROBOT_REG(ADC1_CR2_ADDR)
#define ADC1_SMPR2      ROBOT_REG(0x40012410u)
#define ADC1_SQR1       ROBOT_REG(0x4001242Cu)
#define ADC1_SQR3       ROBOT_REG(0x40012434u)
#define ADC1_DR         ROBOT_REG(0x4001244Cu)

#define SPI1_CR1        ROBOT_REG(0x40013000u)
#define SPI1_CR2        ROBOT_REG(0x40013004u)
#define SPI1_SR_ADDR    0x40013008u
#define SPI1_SR         ROBOT_REG(SPI1_SR_ADDR)
#define SPI1_DR         ROBOT_REG(0x4001300Cu)

#define IWDG_KR         ROBOT_REG(0x40003000u)
#define IWDG_PR         ROBOT_REG(0x40003004u)
#define IWDG_RLR        ROBOT_REG(0x40003008u)
#define IWDG_SR_ADDR    0x4000300Cu

#define NVIC_ISER0      ROBOT_REG(0xE000E100u)
#define NVIC_ICPR0      ROBOT_REG(0xE000E280u)

#define RCC_APB2_IOPA   (1u << 2)
#define RCC_APB2_IOPB   (1u << 3)
#define RCC_APB2_ADC1   (1u << 9)
#define RCC_APB2_SPI1   (1u << 12)
#define RCC_APB1_TIM2   (1u << 0)
#define RCC_APB1_I2C1   (1u << 21)
#define RCC_CFGR_ADCPRE_8 (3u << 14)          /* ADC clock = APB2 / 8: 9 MHz at 72 MHz (max 14) */
#define RCC_CSR_RMVF    (1u << 24)
#define RCC_CSR_PINRSTF (1u << 26)
#define RCC_CSR_PORRSTF (1u << 27)
#define RCC_CSR_SFTRSTF (1u << 28)
#define RCC_CSR_IWDGRSTF (1u << 29)
#define RCC_CSR_WWDGRSTF (1u << 30)
#define RCC_CSR_LPWRRSTF (1u << 31)

/* GPIO CRL/CRH: 4 bits a pin (CNF[1:0] MODE[1:0]); pin 0..15, CRH holds 8..15. */
#define GPIO_FIELD(pin, cfg) ((uint32_t)(cfg) << (4u * ((uint32_t)(pin) & 7u)))
#define GPIO_OUT_PP     0x2u                  /* output push-pull, 2 MHz */
#define GPIO_OUT_OD     0x7u                  /* output open-drain, 50 MHz */
#define GPIO_AF_OD      0xFu                  /* alternate function open-drain, 50 MHz */
#define GPIO_AF_PP      0xBu                  /* alternate function push-pull, 50 MHz */
#define GPIO_OUT_PP_50  0x3u                  /* output push-pull, 50 MHz */
#define GPIO_IN_FLOAT   0x4u                  /* input, floating */
#define GPIO_IN_PULL    0x8u                  /* input with pull-up (ODR 1) or pull-down (ODR 0) */

#define TIM_CR1_CEN     (1u << 0)
#define TIM_SR_CCIF(ch) (1u << (1u + (uint32_t)(ch)))   /* CC1IF, CC2IF */
#define TIM_DIER_CCIE(ch) (1u << (1u + (uint32_t)(ch))) /* CC1IE, CC2IE */
#define TIM_EGR_UG      (1u << 0)
#define TIM2_IRQ_BIT    (1u << 28)            /* NVIC_ISER0: IRQ 28 */

#define I2C_CR1_PE      (1u << 0)
#define I2C_CR1_START   (1u << 8)
#define I2C_CR1_STOP    (1u << 9)
#define I2C_CR1_ACK     (1u << 10)
#define I2C_CR1_POS     (1u << 11)
#define I2C_CR1_SWRST   (1u << 15)
#define I2C_SR1_SB      (1u << 0)
#define I2C_SR1_ADDR    (1u << 1)
#define I2C_SR1_BTF     (1u << 2)
#define I2C_SR1_RXNE    (1u << 6)
#define I2C_SR1_TXE     (1u << 7)
#define I2C_SR1_BERR    (1u << 8)
#define I2C_SR1_ARLO    (1u << 9)
#define I2C_SR1_AF      (1u << 10)
#define I2C_SR2_MSL     (1u << 0)
#define I2C_SR2_BUSY    (1u << 1)
#define I2C_CCR_FS      (1u << 15)            /* fast mode; DUTY 0: SCL low 2/3, high 1/3 */

#define ADC_SR_EOC      (1u << 1)
#define ADC_CR1_EOCIE   (1u << 5)
#define ADC_CR2_ADON    (1u << 0)
#define ADC_CR2_CAL     (1u << 2)
#define ADC_CR2_RSTCAL  (1u << 3)
#define ADC_CR2_EXTSEL_SWSTART (7u << 17)
#define ADC_CR2_EXTTRIG (1u << 20)
#define ADC_CR2_SWSTART (1u << 22)
#define ADC_SMPR2_239_5 0x00FFFFFFu           /* IN0..IN7: 239.5 cycles (the Sharp's output impedance) */
#define ADC_IRQ_BIT     (1u << 18)            /* NVIC_ISER0: IRQ 18, ADC1_2 */

#define IWDG_KEY_START  0xCCCCu
#define IWDG_KEY_UNLOCK 0x5555u
#define IWDG_KEY_RELOAD 0xAAAAu
#define IWDG_SR_PVU_RVU 0x3u
#define IWDG_LSI_HZ     40000u                /* nominal; 30..60 kHz */
#define IWDG_RELOAD     (ROBOT_WATCHDOG_MS * (IWDG_LSI_HZ / 4u) / 1000u - 1u)   /* PR 0: LSI / 4 */

/* ---- common ----------------------------------------------------------------------------- */

void TIM2_IRQHandler(void);
void ADC1_2_IRQHandler(void);

/* Cycles of hal_cycles() in one millisecond: the bound of the waits. */
static uint32_t cycles_per_ms(void)
{
    return hal_cpu_hz() / 1000u;
}

/* Wait until (register & mask) == value; 1 if it came within bound cycles of hal_cycles().  The
 * register is read once more after the bound, so a wait preempted by interrupts does not fail early. */
static int wait_bits(uint32_t addr, uint32_t mask, uint32_t value, uint32_t bound)
{
    uint32_t start = hal_cycles(), elapsed;
    do {
        elapsed = hal_cycles() - start;
        if ((ROBOT_REG(addr) & mask) == value) return 1;
    } while (elapsed < bound);
    return 0;
}

static void delay_us(uint32_t us)
{
    uint32_t start = hal_cycles(), n = us * (hal_cpu_hz() / 1000000u);
    while (hal_cycles() - start < n) {
    }
}

/* The APB1 clock: the core clock divided by RCC_CFGR.PPRE1 (0xx /1, 100 /2, 101 /4, ...). */
static uint32_t apb1_hz(void)
{
    uint32_t ppre1 = (RCC_CFGR >> 8) & 7u;
    return ppre1 < 4u ? hal_cpu_hz() : hal_cpu_hz() >> (ppre1 - 3u);
}

/* ---- steppers (TIM2 CH1 left, CH2 right) --------------------------------------------------- */

#define STEPPER_RIGHT   1u
#define STEP_PIN(ch)    (1u << (12u + (uint32_t)(ch)))   /* PB12 left, PB13 right */
#define DIR_PIN(ch)     (1u << (14u + (uint32_t)(ch)))   /* PB14 left, PB15 right */
#define EN_PIN          (1u << 5)                        /* PB5, low: drivers enabled */
#define PULSE_TICKS     3u         /* STEP held high until TIM2 has advanced 3 ticks: >= 2 us */
#define PULSE_WAIT_MAX  1000u      /* loop bound of that wait (~0.1 ms), should TIM2 stop */
#define ARM_CHUNK       0x8000u    /* a wait beyond 16 bits is armed in steps of 2^15 ticks */

typedef struct {
    volatile int32_t position;     /* microsteps pulsed, + forwards (the ISR writes it) */
    uint32_t next_interval;        /* ticks from the next pulse to the one after (the command) */
    uint32_t interval;             /* ticks from the last pulse (or the start) to the next one */
    uint32_t remaining;            /* ticks still to wait after the armed compare */
    uint8_t next_reverse;          /* the direction from the next pulse on (the command) */
    uint8_t reverse;               /* the direction DIR shows now, robot terms */
    uint8_t running;               /* the channel's compare interrupt is armed */
} stepper_t;

/* Shared with the ISR: the main loop changes these with the interrupts masked only. */
static stepper_t s_step[ROBOT_STEPPERS];

/* DIR of channel ch for a direction in robot terms: high = forward on the left motor; the right
 * one is mounted mirrored, low = forward. */
static void stepper_set_dir(uint8_t ch, uint8_t reverse)
{
    uint8_t high = ch == STEPPER_RIGHT ? reverse : (uint8_t)!reverse;
    GPIOB_BSRR = high ? DIR_PIN(ch) : DIR_PIN(ch) << 16;   /* BSRR: set bits low half, reset bits high */
}

/* Arm channel ch's compare delay ticks after the counter value from: in one go within 16 bits, else
 * in steps of 2^15 (every armed compare then lies far enough ahead of the counter). */
static void stepper_arm(uint8_t ch, uint32_t from, uint32_t delay)
{
    uint32_t step = delay > 0xFFFFu ? ARM_CHUNK : delay;
    TIM2_CCR(ch) = (from + step) & 0xFFFFu;
    s_step[ch].remaining = delay - step;
}

/*
 * A compare of a channel is either one step of a long wait or a pulse.  A pulse raises STEP (the
 * step), counts it, keeps STEP high for PULSE_TICKS, lowers it, then takes the last command: its
 * direction goes to DIR now (a whole interval before the next rise; robot_stepper_command has
 * usually set it already) and its interval times the next pulse from this one's compare, so the
 * pulse train does not drift with the ISR's latency.  Both channels due together share one pulse.
 */
void TIM2_IRQHandler(void)
{
    uint32_t sr = TIM2_SR, pulsing = 0u, t0, i;
    uint8_t ch;
    for (ch = 0u; ch < ROBOT_STEPPERS; ch++) {
        if ((sr & TIM_SR_CCIF(ch)) == 0u) continue;
        TIM2_SR = ~TIM_SR_CCIF(ch);                 /* rc_w0: clears this flag only */
        if (!s_step[ch].running) continue;          /* the compare of a stopped channel */
        if (s_step[ch].remaining != 0u)
            stepper_arm(ch, TIM2_CCR(ch), s_step[ch].remaining);
        else
            pulsing |= STEP_PIN(ch);
    }
    if (pulsing == 0u) return;

    GPIOB_BSRR = pulsing;
    t0 = TIM2_CNT;
    for (ch = 0u; ch < ROBOT_STEPPERS; ch++)
        if (pulsing & STEP_PIN(ch)) s_step[ch].position += s_step[ch].reverse ? -1 : 1;
    for (i = 0u; i < PULSE_WAIT_MAX && ((TIM2_CNT - t0) & 0xFFFFu) < PULSE_TICKS; i++) {
    }
    GPIOB_BRR = pulsing;

    for (ch = 0u; ch < ROBOT_STEPPERS; ch++) {
        stepper_t *s = &s_step[ch];
        if ((pulsing & STEP_PIN(ch)) == 0u) continue;
        if (s->next_reverse != s->reverse) {
            s->reverse = s->next_reverse;
            stepper_set_dir(ch, s->reverse);
        }
        s->interval = s->next_interval;
        stepper_arm(ch, TIM2_CCR(ch), s->next_interval);
    }
}

void robot_stepper_init(void)
{
    uint32_t timer_hz = apb1_hz(), primask;
    uint8_t ch;
    if (timer_hz != hal_cpu_hz()) timer_hz *= 2u;  /* APB1 divided: its timers run at twice APB1 */

    RCC_APB2ENR |= RCC_APB2_IOPB;
    RCC_APB1ENR |= RCC_APB1_TIM2;
    GPIOB_BSRR = EN_PIN;                            /* EN high (drivers off) before the pin drives */
    GPIOB_BRR = STEP_PIN(0) | STEP_PIN(1) | DIR_PIN(0) | DIR_PIN(1);
    GPIOB_CRL = (GPIOB_CRL & ~GPIO_FIELD(5, 0xFu)) | GPIO_FIELD(5, GPIO_OUT_PP);
    GPIOB_CRH = (GPIOB_CRH & ~(GPIO_FIELD(12, 0xFu) | GPIO_FIELD(13, 0xFu) | GPIO_FIELD(14, 0xFu)
                               | GPIO_FIELD(15, 0xFu)))
              | GPIO_FIELD(12, GPIO_OUT_PP) | GPIO_FIELD(13, GPIO_OUT_PP) | GPIO_FIELD(14, GPIO_OUT_PP)
              | GPIO_FIELD(15, GPIO_OUT_PP);

    primask = robot_irq_save();
    for (ch = 0u; ch < ROBOT_STEPPERS; ch++) {
        s_step[ch].position = 0;
        s_step[ch].next_interval = 0u;
        s_step[ch].interval = 0u;
        s_step[ch].remaining = 0u;
        s_step[ch].next_reverse = 0u;
        s_step[ch].reverse = 0u;
        s_step[ch].running = 0u;
    }
    TIM2_CR1 = 0u;
    TIM2_DIER = 0u;
    TIM2_PSC = timer_hz / ROBOT_STEP_TICK_HZ - 1u;
    TIM2_ARR = 0xFFFFu;
    TIM2_CCMR1 = 0u;                                /* CH1, CH2 "frozen": a compare sets its flag only */
    TIM2_EGR = TIM_EGR_UG;                          /* load the prescaler, counter to 0 */
    TIM2_SR = 0u;
    TIM2_CR1 = TIM_CR1_CEN;
    NVIC_ISER0 = TIM2_IRQ_BIT;
    robot_irq_restore(primask);
}

void robot_stepper_enable(uint8_t on)
{
    if (on) GPIOB_BRR = EN_PIN;
    else GPIOB_BSRR = EN_PIN;
}

/*
 * A running channel's armed pulse re-timed to its last pulse + the new interval, at least
 * ROBOT_STEP_MIN_TICKS from now: a new rate counts from the last step, not after the old interval
 * has run out (which, from a standstill's long first interval, would ignore the commands of many
 * periods).  Interrupts masked.  0 when the compare is already due (its flag set: the ISR runs at
 * the unmasking): that one is left to come as armed.  The counter is read before the flag, so a
 * compare not yet due then lies ahead of the value read; one that falls due while the new one is
 * armed (at least ROBOT_STEP_MIN_TICKS ahead) has its flag cleared: the re-timed pulse replaces it.
 */
static int stepper_retime(uint8_t ch, uint32_t interval)
{
    stepper_t *s = &s_step[ch];
    uint32_t cnt = TIM2_CNT, ahead, since, left;
    if (TIM2_SR & TIM_SR_CCIF(ch)) return 0;
    ahead = ((TIM2_CCR(ch) - cnt) & 0xFFFFu) + s->remaining;      /* ticks from now to the armed pulse */
    since = s->interval > ahead ? s->interval - ahead : 0u;        /* ticks since the last pulse */
    left = interval > since && interval - since > ROBOT_STEP_MIN_TICKS ? interval - since : ROBOT_STEP_MIN_TICKS;
    s->interval = since + left;
    stepper_arm(ch, cnt, left);
    TIM2_SR = ~TIM_SR_CCIF(ch);                     /* the old compare, had it come meanwhile */
    return 1;
}

/*
 * Stop (interval 0): at once, the armed pulse dropped.  A running channel: the next pulse re-timed
 * to one new interval after the last (stepper_retime) and DIR set now (STEP is low and that pulse at
 * least ROBOT_STEP_MIN_TICKS away), the pulses after it at the new interval; a compare already due
 * is left to come as armed, in the old direction (DIR then changes after it, in the ISR).  A stopped
 * channel: DIR set now, the first pulse one interval from now.
 */
void robot_stepper_command(uint8_t ch, uint32_t interval_ticks, uint8_t reverse)
{
    stepper_t *s;
    uint32_t primask;
    uint8_t rev = reverse != 0u;
    if (ch >= ROBOT_STEPPERS) return;
    s = &s_step[ch];
    if (interval_ticks != 0u && interval_ticks < ROBOT_STEP_MIN_TICKS) interval_ticks = ROBOT_STEP_MIN_TICKS;

    primask = robot_irq_save();
    if (interval_ticks == 0u) {
        TIM2_DIER &= ~TIM_DIER_CCIE(ch);
        s->running = 0u;
    } else if (s->running) {
        s->next_interval = interval_ticks;
        s->next_reverse = rev;
        if (stepper_retime(ch, interval_ticks) && rev != s->reverse) {
            s->reverse = rev;
            stepper_set_dir(ch, rev);
        }
    } else {
        s->next_interval = interval_ticks;
        s->next_reverse = rev;
        s->reverse = rev;
        stepper_set_dir(ch, rev);
        s->interval = interval_ticks;
        stepper_arm(ch, TIM2_CNT, interval_ticks);
        TIM2_SR = ~TIM_SR_CCIF(ch);                 /* a flag left from before */
        TIM2_DIER |= TIM_DIER_CCIE(ch);
        s->running = 1u;
    }
    robot_irq_restore(primask);
}

/* A 32-bit aligned load is atomic on the Cortex-M3: no masking needed against the ISR. */
int32_t robot_stepper_position(uint8_t ch)
{
    return ch < ROBOT_STEPPERS ? s_step[ch].position : 0;
}

/* ---- I2C1 master, 400 kHz, polled ------------------------------------------------------------
 * The reads follow RM0008's master receiver and AN2824's polled sequences for 1, 2 and N > 2 bytes,
 * the way around errata ES096's "some software events must be managed before the current byte is
 * being transferred": the steps that must finish within the current byte run with the interrupts
 * masked (a few register accesses), the other bytes are taken at BTF (the bus waits for the
 * software).  robot_i2c_start_read runs the whole transfer before it returns (14 bytes: ~0.4 ms at
 * 400 kHz, the M3 has the cycles) and keeps the result for one robot_i2c_poll. */

#define I2C_HZ          400000u
#define I2C_READ_MAX    32u
#define I2C_SCL         (1u << 6)             /* PB6 */
#define I2C_SDA         (1u << 7)             /* PB7 */
#define I2C_PINS_MASK   (GPIO_FIELD(6, 0xFu) | GPIO_FIELD(7, 0xFu))
#define I2C_RECOVER_US  5u                    /* half period of the recovery clock: 100 kHz */

static uint32_t s_i2c_bound;                  /* hal_cycles of ~1 ms: the bound of every wait */
static uint8_t s_i2c_pending;                 /* robot_i2c_start_read ran, its result not polled yet */
static int8_t s_i2c_result;

/* Reset the peripheral (SWRST) and set it up: 400 kHz fast mode from the APB1 clock. */
static void i2c_setup(void)
{
    uint32_t pclk1 = apb1_hz(), mhz = pclk1 / 1000000u;
    uint32_t ccr = (pclk1 + 3u * I2C_HZ - 1u) / (3u * I2C_HZ);   /* f = pclk1 / (3 CCR) <= 400 kHz */
    I2C1_CR1 = I2C_CR1_SWRST;
    I2C1_CR1 = 0u;
    I2C1_CR2 = mhz;                                  /* FREQ: APB1 in MHz */
    I2C1_CCR = I2C_CCR_FS | ccr;
    I2C1_TRISE = mhz * 300u / 1000u + 1u;            /* fast mode: rise time <= 300 ns */
    I2C1_CR1 = I2C_CR1_PE;
    s_i2c_bound = cycles_per_ms();
}

/*
 * Free a stuck bus (a slave holding SDA low, or the F1's BUSY lock-up: errata ES096, "I2C analog
 * filter may provide wrong value, locking BUSY flag"): the pins as open-drain outputs, up to 9 SCL
 * clocks until the slave lets SDA go, a START and a STOP on the pins, then the peripheral reset
 * (SWRST) and set up again.  ~0.12 ms.
 */
static void i2c_recover(void)
{
    uint8_t i;
    I2C1_CR1 = 0u;
    GPIOB_BSRR = I2C_SCL | I2C_SDA;                  /* released before they become outputs */
    GPIOB_CRL = (GPIOB_CRL & ~I2C_PINS_MASK) | GPIO_FIELD(6, GPIO_OUT_OD) | GPIO_FIELD(7, GPIO_OUT_OD);
    delay_us(I2C_RECOVER_US);
    for (i = 0u; i < 9u && (GPIOB_IDR & I2C_SDA) == 0u; i++) {
        GPIOB_BRR = I2C_SCL;
        delay_us(I2C_RECOVER_US);
        GPIOB_BSRR = I2C_SCL;
        (void)wait_bits(GPIOB_IDR_ADDR, I2C_SCL, I2C_SCL, s_i2c_bound);   /* a slave may stretch SCL */
        delay_us(I2C_RECOVER_US);
    }
    GPIOB_BRR = I2C_SDA;                             /* SDA falls, SCL high: START */
    delay_us(I2C_RECOVER_US);
    GPIOB_BRR = I2C_SCL;
    delay_us(I2C_RECOVER_US);
    GPIOB_BSRR = I2C_SCL;
    delay_us(I2C_RECOVER_US);
    GPIOB_BSRR = I2C_SDA;                            /* SDA rises, SCL high: STOP */
    delay_us(I2C_RECOVER_US);
    GPIOB_CRL = (GPIOB_CRL & ~I2C_PINS_MASK) | GPIO_FIELD(6, GPIO_AF_OD) | GPIO_FIELD(7, GPIO_AF_OD);
    i2c_setup();
}

/* Wait (~1 ms) for one of the SR1 flags of mask: ROBOT_I2C_OK, or NACK (AF), BUS (ARLO, BERR) or
 * TIMEOUT.  Its SR1 read is the first half of the SB, ADDR and BTF clearing sequences. */
static int8_t i2c_wait(uint32_t mask)
{
    uint32_t start = hal_cycles(), elapsed, sr1;
    do {
        elapsed = hal_cycles() - start;
        sr1 = I2C1_SR1;
        if (sr1 & I2C_SR1_AF) return ROBOT_I2C_NACK;
        if (sr1 & (I2C_SR1_ARLO | I2C_SR1_BERR)) return ROBOT_I2C_BUS;
        if (sr1 & mask) return ROBOT_I2C_OK;
    } while (elapsed < s_i2c_bound);
    return ROBOT_I2C_TIMEOUT;
}

/* (Repeated) START and the address byte; OK with ADDR set (reading SR2 next clears it). */
static int8_t i2c_address(uint8_t addr_byte)
{
    int8_t rc;
    I2C1_CR1 |= I2C_CR1_START;
    rc = i2c_wait(I2C_SR1_SB);
    if (rc != ROBOT_I2C_OK) return rc;
    I2C1_DR = addr_byte;                             /* after the SR1 read: clears SB */
    return i2c_wait(I2C_SR1_ADDR);
}

/* A new transfer: the bus idle (BUSY clear within ~1 ms, else stuck), then START and address. */
static int8_t i2c_begin(uint8_t addr_byte)
{
    if (!wait_bits(I2C1_SR2_ADDR, I2C_SR2_BUSY, 0u, s_i2c_bound)) return ROBOT_I2C_TIMEOUT;
    return i2c_address(addr_byte);
}

/* The receive phase from ADDR set: len bytes, the last NACKed, the STOP after it. */
static int8_t i2c_receive(uint8_t *data, uint8_t len)
{
    uint32_t primask;
    uint8_t i = 0u;
    int8_t rc;
    if (len == 1u) {
        I2C1_CR1 &= ~I2C_CR1_ACK;                    /* NACK the only byte */
        primask = robot_irq_save();
        (void)I2C1_SR2;                              /* clear ADDR: the byte starts */
        I2C1_CR1 |= I2C_CR1_STOP;                    /* STOP after it */
        robot_irq_restore(primask);
        rc = i2c_wait(I2C_SR1_RXNE);
        if (rc == ROBOT_I2C_OK) data[0] = (uint8_t)I2C1_DR;
        return rc;
    }
    if (len == 2u) {                                 /* POS set: ACK decides the second byte */
        primask = robot_irq_save();
        (void)I2C1_SR2;                              /* clear ADDR */
        I2C1_CR1 &= ~I2C_CR1_ACK;                    /* NACK the second byte */
        robot_irq_restore(primask);
        rc = i2c_wait(I2C_SR1_BTF);                  /* byte 1 in DR, byte 2 in the shift register */
        if (rc != ROBOT_I2C_OK) return rc;
        primask = robot_irq_save();
        I2C1_CR1 |= I2C_CR1_STOP;
        data[0] = (uint8_t)I2C1_DR;
        robot_irq_restore(primask);
        data[1] = (uint8_t)I2C1_DR;
        return ROBOT_I2C_OK;
    }
    (void)I2C1_SR2;                                  /* clear ADDR: ACKed bytes follow */
    for (; i + 3u < len; i++) {                      /* all but the last 3: one at each BTF */
        rc = i2c_wait(I2C_SR1_BTF);
        if (rc != ROBOT_I2C_OK) return rc;
        data[i] = (uint8_t)I2C1_DR;
    }
    rc = i2c_wait(I2C_SR1_BTF);                      /* byte N-2 in DR, N-1 in the shift register */
    if (rc != ROBOT_I2C_OK) return rc;
    I2C1_CR1 &= ~I2C_CR1_ACK;                        /* NACK byte N */
    primask = robot_irq_save();
    data[i++] = (uint8_t)I2C1_DR;                    /* N-2: N-1 moves to DR, byte N starts */
    I2C1_CR1 |= I2C_CR1_STOP;                        /* STOP after byte N */
    data[i++] = (uint8_t)I2C1_DR;                    /* N-1 */
    robot_irq_restore(primask);
    rc = i2c_wait(I2C_SR1_RXNE);
    if (rc == ROBOT_I2C_OK) data[i] = (uint8_t)I2C1_DR;
    return rc;
}

/*
 * End a transfer with its result rc.  OK: the STOP (already requested) goes out.  NACK, BUS: a STOP
 * if still the master, the flags cleared.  TIMEOUT, or a STOP that does not go out: the bus recovery
 * (i2c_recover: the STOP on the pins, the peripheral reset), and the result is TIMEOUT.
 */
static int8_t i2c_finish(int8_t rc)
{
    if (rc == ROBOT_I2C_NACK || rc == ROBOT_I2C_BUS) {
        if (I2C1_SR2 & I2C_SR2_MSL) I2C1_CR1 |= I2C_CR1_STOP;
        I2C1_SR1 = ~(I2C_SR1_AF | I2C_SR1_ARLO | I2C_SR1_BERR) & 0xFFFFu;   /* rc_w0 */
    }
    if (rc == ROBOT_I2C_TIMEOUT || !wait_bits(I2C1_CR1_ADDR, I2C_CR1_STOP, 0u, s_i2c_bound)) {
        i2c_recover();
        return ROBOT_I2C_TIMEOUT;
    }
    I2C1_CR1 &= ~I2C_CR1_POS;                        /* written only once STOP has cleared */
    return rc;
}

static int8_t i2c_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len)
{
    uint8_t addr_byte = (uint8_t)((addr & 0x7Fu) << 1);
    int8_t rc = i2c_begin(addr_byte);
    if (rc == ROBOT_I2C_OK) {
        (void)I2C1_SR2;                              /* clear ADDR */
        rc = i2c_wait(I2C_SR1_TXE);
    }
    if (rc == ROBOT_I2C_OK) {
        I2C1_DR = reg;
        rc = i2c_wait(I2C_SR1_BTF);                  /* the register number sent and ACKed */
    }
    if (rc == ROBOT_I2C_OK) {
        if (len == 2u) I2C1_CR1 |= I2C_CR1_ACK | I2C_CR1_POS;
        else I2C1_CR1 = (I2C1_CR1 | I2C_CR1_ACK) & ~I2C_CR1_POS;
        rc = i2c_address((uint8_t)(addr_byte | 1u));
    }
    if (rc == ROBOT_I2C_OK) rc = i2c_receive(data, len);
    return i2c_finish(rc);
}

void robot_i2c_init(void)
{
    RCC_APB2ENR |= RCC_APB2_IOPB;
    RCC_APB1ENR |= RCC_APB1_I2C1;
    GPIOB_CRL = (GPIOB_CRL & ~I2C_PINS_MASK) | GPIO_FIELD(6, GPIO_AF_OD) | GPIO_FIELD(7, GPIO_AF_OD);
    s_i2c_pending = 0u;
    i2c_setup();
    if (I2C1_SR2 & I2C_SR2_BUSY) i2c_recover();      /* a slave left mid-byte by a reset */
}

/* A transfer of robot_i2c_start_read not polled yet counts as running: ROBOT_I2C_BUS. */
int8_t robot_i2c_write(uint8_t addr, const uint8_t *data, uint8_t len)
{
    uint8_t i;
    int8_t rc;
    if (s_i2c_pending) return ROBOT_I2C_BUS;
    rc = i2c_begin((uint8_t)((addr & 0x7Fu) << 1));
    if (rc == ROBOT_I2C_OK) (void)I2C1_SR2;          /* clear ADDR */
    for (i = 0u; rc == ROBOT_I2C_OK && i < len; i++) {
        rc = i2c_wait(I2C_SR1_TXE);
        if (rc == ROBOT_I2C_OK) I2C1_DR = data[i];
    }
    if (rc == ROBOT_I2C_OK && len > 0u) rc = i2c_wait(I2C_SR1_BTF);   /* the last byte ACKed */
    if (rc == ROBOT_I2C_OK) I2C1_CR1 |= I2C_CR1_STOP;
    return i2c_finish(rc);
}

int8_t robot_i2c_read_reg(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len)
{
    if (s_i2c_pending || len == 0u || len > I2C_READ_MAX) return ROBOT_I2C_BUS;
    return i2c_read(addr, reg, data, len);
}

/* Synchronous here: the transfer is over when this returns; its result waits for robot_i2c_poll. */
int8_t robot_i2c_start_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len)
{
    if (s_i2c_pending || len == 0u || len > I2C_READ_MAX) return ROBOT_I2C_BUS;
    s_i2c_result = i2c_read(addr, reg, data, len);
    s_i2c_pending = 1u;
    return ROBOT_I2C_OK;
}

/* The result of robot_i2c_start_read once (never ROBOT_I2C_BUSY here); idle: ROBOT_I2C_BUS. */
int8_t robot_i2c_poll(void)
{
    if (!s_i2c_pending) return ROBOT_I2C_BUS;
    s_i2c_pending = 0u;
    return s_i2c_result;
}

/* Nothing runs on the bus between calls (each transfer ended with its STOP): the result dropped. */
void robot_i2c_abort(void)
{
    s_i2c_pending = 0u;
}

/* ---- ADC1: the channels of the mask in turn, one conversion per EOC interrupt ------------------ */

#define ADC_CHANNELS    8u                    /* IN0..IN7 = PA0..PA7: the bits of channel_mask */

static volatile uint16_t s_adc_latest[ADC_CHANNELS];
static volatile uint8_t s_adc_count[ADC_CHANNELS];   /* conversions since robot_adc_latest, <= 255 */
static volatile uint8_t s_adc_mask;
static volatile uint8_t s_adc_ch;                    /* the channel being converted */
static uint8_t s_adc_on;                             /* powered up (first robot_adc_start) */
static uint8_t s_adc_broken;                         /* its calibration did not finish */

/* The channel after ch in the mask (ch itself if it is the only one). */
static uint8_t adc_next(uint8_t ch)
{
    uint8_t i;
    for (i = 0u; i < ADC_CHANNELS; i++) {
        ch = (uint8_t)((ch + 1u) & (ADC_CHANNELS - 1u));
        if (((uint32_t)s_adc_mask >> ch) & 1u) break;
    }
    return ch;
}

/* EOC: the result to its channel, the next channel of the mask started. */
void ADC1_2_IRQHandler(void)
{
    uint8_t ch = s_adc_ch;
    if ((ADC1_SR & ADC_SR_EOC) == 0u) return;
    s_adc_latest[ch] = (uint16_t)(ADC1_DR & 0xFFFu); /* the DR read clears EOC */
    if (s_adc_count[ch] != 0xFFu) s_adc_count[ch]++;
    ch = adc_next(ch);
    s_adc_ch = ch;
    ADC1_SQR3 = ch;
    ADC1_CR2 |= ADC_CR2_SWSTART;
}

/* Clock, power-up (t_STAB) and calibration, each step bounded by ~1 ms; 1 if the calibration
 * finished.  One that does not leaves the ADC unused: no conversions, robot_adc_latest counts 0. */
static int adc_power_up(void)
{
    RCC_CFGR = (RCC_CFGR & ~(3u << 14)) | RCC_CFGR_ADCPRE_8;
    RCC_APB2ENR |= RCC_APB2_IOPA | RCC_APB2_ADC1;
    ADC1_CR2 = ADC_CR2_ADON;                        /* wake from power-down */
    delay_us(2u);                                   /* t_STAB 1 us, and >= 2 ADC clocks before CAL */
    ADC1_CR2 |= ADC_CR2_RSTCAL;
    if (!wait_bits(ADC1_CR2_ADDR, ADC_CR2_RSTCAL, 0u, cycles_per_ms())) return 0;
    ADC1_CR2 |= ADC_CR2_CAL;
    if (!wait_bits(ADC1_CR2_ADDR, ADC_CR2_CAL, 0u, cycles_per_ms())) return 0;
    ADC1_SMPR2 = ADC_SMPR2_239_5;
    ADC1_SQR1 = 0u;                                 /* one conversion a start */
    ADC1_CR2 = ADC_CR2_ADON | ADC_CR2_EXTTRIG | ADC_CR2_EXTSEL_SWSTART;   /* started by SWSTART */
    return 1;
}

/* A conversion takes 252 ADC clocks = 28 us: ~36,000 a second shared by the mask's channels.
 * A new mask: the conversion under way ends first, the counts restart from 0. */
void robot_adc_start(uint8_t channel_mask)
{
    uint32_t primask, analog = 0u;
    uint8_t ch;
    if (!s_adc_on) {
        s_adc_on = 1u;
        s_adc_broken = (uint8_t)!adc_power_up();
    }
    primask = robot_irq_save();
    ADC1_CR1 = 0u;                                  /* no EOC interrupt from here on */
    NVIC_ICPR0 = ADC_IRQ_BIT;                       /* nor one already pending */
    robot_irq_restore(primask);
    if (s_adc_mask != 0u)                           /* the conversion under way (~28 us) */
        (void)wait_bits(ADC1_SR_ADDR, ADC_SR_EOC, ADC_SR_EOC, cycles_per_ms());
    (void)ADC1_DR;                                  /* clears EOC */

    for (ch = 0u; ch < ADC_CHANNELS; ch++) {
        s_adc_count[ch] = 0u;
        if (((uint32_t)channel_mask >> ch) & 1u) analog |= GPIO_FIELD(ch, 0xFu);
    }
    GPIOA_CRL &= ~analog;                           /* 0000: analog input */
    s_adc_mask = s_adc_broken ? 0u : channel_mask;
    if (s_adc_mask == 0u) return;
    ch = adc_next(ADC_CHANNELS - 1u);               /* the lowest channel of the mask */
    s_adc_ch = ch;
    ADC1_SQR3 = ch;
    ADC1_CR1 = ADC_CR1_EOCIE;
    NVIC_ISER0 = ADC_IRQ_BIT;
    ADC1_CR2 |= ADC_CR2_SWSTART;
}

/* The conversions run round robin all the time here (the M3 has the cycles): a sweep is already under way. */
void robot_adc_sweep(void)
{
}

uint8_t robot_adc_latest(uint8_t ch, uint16_t *counts)
{
    uint32_t primask;
    uint8_t n;
    if (ch >= ADC_CHANNELS) {
        *counts = 0u;
        return 0u;
    }
    primask = robot_irq_save();
    *counts = s_adc_latest[ch];
    n = s_adc_count[ch];
    s_adc_count[ch] = 0u;
    robot_irq_restore(primask);
    return n;
}

/* ---- reset cause, IWDG --------------------------------------------------------------------------- */

static uint8_t s_reset_cause;
static uint8_t s_reset_read;

/*
 * RCC_CSR, read at the first call and then cleared (RMVF).  Every internal reset also pulses NRST,
 * so PINRSTF comes with the others: EXTERNAL only when it is alone.  POWER: PORRSTF (power-on and
 * power-down reset; the F1 has no brown-out flag).  WATCHDOG: IWDGRSTF or WWDGRSTF.  A software
 * reset (SFTRSTF: SYSRESETREQ, e.g. the start-up's fault handler or a debugger) and a low-power
 * reset have no ROBOT_RESET_* bit: 0.
 */
uint8_t robot_reset_cause(void)
{
    uint32_t csr;
    if (s_reset_read) return s_reset_cause;
    csr = RCC_CSR;
    s_reset_cause = 0u;
    if (csr & RCC_CSR_PORRSTF) s_reset_cause |= ROBOT_RESET_POWER;
    if (csr & (RCC_CSR_IWDGRSTF | RCC_CSR_WWDGRSTF)) s_reset_cause |= ROBOT_RESET_WATCHDOG;
    if ((csr & (RCC_CSR_PINRSTF | RCC_CSR_PORRSTF | RCC_CSR_SFTRSTF | RCC_CSR_IWDGRSTF | RCC_CSR_WWDGRSTF
                | RCC_CSR_LPWRRSTF)) == RCC_CSR_PINRSTF)
        s_reset_cause |= ROBOT_RESET_EXTERNAL;
    RCC_CSR |= RCC_CSR_RMVF;
    s_reset_read = 1u;
    return s_reset_cause;
}

/* ROBOT_WATCHDOG_MS at the nominal LSI: prescaler /4 (10 kHz), reload 319 for 32 ms. */
void robot_watchdog_start(void)
{
    IWDG_KR = IWDG_KEY_START;                       /* starts the LSI too */
    IWDG_KR = IWDG_KEY_UNLOCK;
    IWDG_PR = 0u;
    IWDG_RLR = IWDG_RELOAD;
    (void)wait_bits(IWDG_SR_ADDR, IWDG_SR_PVU_RVU, 0u, cycles_per_ms());   /* ~5 LSI clocks */
    IWDG_KR = IWDG_KEY_RELOAD;                      /* counter from the new reload; relocks PR, RLR */
}

void robot_watchdog_kick(void)
{
    IWDG_KR = IWDG_KEY_RELOAD;
}

/* ---- UART: USART1 of hal_init, polled -------------------------------------------------------------
 * robot_uart_put waits for the transmitter (hal_uart_putc: one byte time, 10 us at 1 Mbaud, bounded),
 * so any number of bytes can be taken; robot_uart_free says a fixed 64: a telemetry frame at once,
 * <= 0.64 ms of the period. */

#define UART_TX_BUDGET  64u

uint16_t robot_uart_free(void)
{
    return UART_TX_BUDGET;
}

void robot_uart_put(uint8_t byte)
{
    hal_uart_putc(byte);
}

/* ---- SPI1 master: the NRF24L01 ------------------------------------------------------------------ */

#define RADIO_CSN       (1u << 4)             /* PA4 */
#define RADIO_CE        (1u << 0)             /* PB0 */
#define RADIO_IRQ       (1u << 1)             /* PB1, active low */
#define SPI_PINS_MASK   (GPIO_FIELD(4, 0xFu) | GPIO_FIELD(5, 0xFu) | GPIO_FIELD(6, 0xFu) | GPIO_FIELD(7, 0xFu))
#define RADIO_PINS_MASK (GPIO_FIELD(0, 0xFu) | GPIO_FIELD(1, 0xFu))
#define SPI_MAX_HZ      9000000u              /* what the robot's wiring is specified for (the NRF: 10 MHz) */
#define SPI_CR1_CPHA    (1u << 0)
#define SPI_CR1_CPOL    (1u << 1)
#define SPI_CR1_MSTR    (1u << 2)
#define SPI_CR1_BR(n)   ((uint32_t)(n) << 3)  /* f_PCLK2 / 2^(n + 1) */
#define SPI_CR1_SPE     (1u << 6)
#define SPI_CR1_SSI     (1u << 8)
#define SPI_CR1_SSM     (1u << 9)             /* software NSS, held high by SSI: no mode fault */
#define SPI_SR_RXNE     (1u << 0)
#define SPI_SR_TXE      (1u << 1)

/* The APB2 clock (SPI1's): the core clock divided by RCC_CFGR.PPRE2. */
static uint32_t apb2_hz(void)
{
    uint32_t ppre2 = (RCC_CFGR >> 11) & 7u;
    return ppre2 < 4u ? hal_cpu_hz() : hal_cpu_hz() >> (ppre2 - 3u);
}

/* Cycles of hal_cycles() a byte's TXE or RXNE may take: 20 us (a byte is ~1 us at 9 MHz). */
static uint32_t spi_byte_bound(void)
{
    return cycles_per_ms() / 50u;
}

void robot_spi_init(void)
{
    uint32_t br = 0u;
    while (br < 7u && (apb2_hz() >> (br + 1u)) > SPI_MAX_HZ) br++;   /* 72 MHz: /8 = 9 MHz */
    RCC_APB2ENR |= RCC_APB2_IOPA | RCC_APB2_IOPB | RCC_APB2_SPI1;
    GPIOA_BSRR = RADIO_CSN;                         /* CSN high before the pin drives */
    GPIOB_BSRR = RADIO_IRQ;                         /* the IRQ input's pull-up (ODR 1) */
    GPIOB_BRR = RADIO_CE;
    GPIOA_CRL = (GPIOA_CRL & ~SPI_PINS_MASK) | GPIO_FIELD(4, GPIO_OUT_PP_50) | GPIO_FIELD(5, GPIO_AF_PP)
              | GPIO_FIELD(6, GPIO_IN_FLOAT) | GPIO_FIELD(7, GPIO_AF_PP);
    GPIOB_CRL = (GPIOB_CRL & ~RADIO_PINS_MASK) | GPIO_FIELD(0, GPIO_OUT_PP) | GPIO_FIELD(1, GPIO_IN_PULL);
    SPI1_CR1 = 0u;
    SPI1_CR2 = 0u;
    SPI1_CR1 = SPI_CR1_MSTR | SPI_CR1_BR(br) | SPI_CR1_SSM | SPI_CR1_SSI;   /* mode 0, MSB first, 8 bits */
    SPI1_CR1 = SPI_CR1_MSTR | SPI_CR1_BR(br) | SPI_CR1_SSM | SPI_CR1_SSI | SPI_CR1_SPE;
}

int8_t robot_spi_transfer(const uint8_t *tx, uint8_t *rx, uint8_t len)
{
    uint32_t bound = spi_byte_bound();
    int8_t result = ROBOT_SPI_OK;
    uint8_t i;
    if (SPI1_SR & SPI_SR_RXNE) (void)SPI1_DR;      /* a byte left by a timed-out transfer */
    GPIOA_BSRR = RADIO_CSN << 16;                   /* CSN low */
    for (i = 0u; i < len; i++) {
        uint8_t byte;
        if (!wait_bits(SPI1_SR_ADDR, SPI_SR_TXE, SPI_SR_TXE, bound)) {
            result = ROBOT_SPI_TIMEOUT;
            break;
        }
        SPI1_DR = tx != 0 ? tx[i] : 0xFFu;
        if (!wait_bits(SPI1_SR_ADDR, SPI_SR_RXNE, SPI_SR_RXNE, bound)) {
            result = ROBOT_SPI_TIMEOUT;
            break;
        }
        byte = (uint8_t)SPI1_DR;
        if (rx != 0) rx[i] = byte;
    }
    GPIOA_BSRR = RADIO_CSN;                         /* CSN high: RXNE of the last byte ends its clocks */
    return result;
}

void robot_radio_ce(uint8_t on)
{
    if (on) GPIOB_BSRR = RADIO_CE;
    else GPIOB_BRR = RADIO_CE;
}

uint8_t robot_radio_irq(void)
{
    return (uint8_t)((GPIOB_IDR & RADIO_IRQ) == 0u);        /* low: asserted */
}
