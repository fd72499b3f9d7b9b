/*
 * The patrol robot's board layer on the ATmega328P (robot_hal.h), at register level
 * with avr-libc's headers only (no Arduino core).  Pins and constants: robot_board.h.
 *
 *   steppers  Timer1's compare A (left) and B (right) interrupts on hal_init's free-running
 *             clk/1 counter; each pulses its STEP pin and schedules the next compare
 *   I2C       TWI master at 400 kHz, every transfer run by the TWI interrupt; the blocking
 *             calls wait for it (each step bounded), robot_i2c_poll picks up the result
 *   ADC       AVcc reference, clk/128; the ADC interrupt converts the channels of a mask in turn
 *   watchdog  the reset flags saved from .init3, then WDT system-reset mode at 30 ms
 *   UART      a 128-byte transmit ring drained by the UDRE interrupt (hal_init set up USART0)
 *
 * The same file is compiled on the host against a register model (tests/c/robot_avr_regmodel/,
 * run by tests/test_robot_avr_board.py).
 */
#include <stddef.h>
#include <stdint.h>
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/wdt.h>
#include <util/twi.h>

#include "it3_hal.h"
#include "robot_hal.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#if F_CPU != ROBOT_STEP_TICK_HZ
#error "ROBOT_STEP_TICK_HZ is Timer1 at clk/1: it must equal F_CPU"
#endif
#if ROBOT_WATCHDOG_MS != 30
#error "ROBOT_WATCHDOG_MS must match the WDTO_30MS of robot_watchdog_start"
#endif

/* avr-libc's start-up code runs .init3 before it sets up .data and .bss (.init4): the saved
 * flags live in .noinit.  The host register model calls the saving function directly. */
#if defined(__AVR__)
#define BOARD_NOINIT __attribute__((section(".noinit")))
#else
#define BOARD_NOINIT
#endif

/* Inlined into the interrupts that call it with constant arguments (no call, fewer registers saved). */
#define BOARD_ISR_INLINE static inline __attribute__((always_inline))

#define BIT(n) ((uint8_t)(1u << (n)))

/* Interrupts off, and back to how they were.  The empty asm statements keep the compiler from
 * moving accesses to the state shared with an interrupt out of the section. */
#define BOARD_BARRIER() __asm__ __volatile__("" ::: "memory")

static inline uint8_t board_lock(void)
{
    uint8_t sreg = SREG;
    cli();
    BOARD_BARRIER();
    return sreg;
}

static inline void board_unlock(uint8_t sreg)
{
    BOARD_BARRIER();
    SREG = sreg;
}

/* ==== steppers ======================================================================= */

#define STEP_LEFT   PD2
#define DIR_LEFT    PD5
#define STEP_RIGHT  PD3
#define DIR_RIGHT   PD6
#define STEPPER_EN  PB0               /* active low */

#define STEP_PULSE_TICKS 32u          /* 2 us high: DRV8825 needs 1.9 us, A4988 1 us */
#define STEP_HALF_WRAP 32768u         /* the compare step of a long interval's waits */

/*
 * One channel.  An interval below 65536 ticks is one compare step.  A longer one is a first
 * step of 32768..65535 ticks and then `waits` steps of half a wrap (32768): no step is ever
 * shorter than the interrupt's latency, so no compare match is missed.  The main loop puts a
 * new command into next_* and sets pending; the interrupt takes it at a pulse, so a direction
 * change is written right after a pulse and stands for a whole interval before the next one.
 * The main loop touches a channel only between board_lock and board_unlock.
 */
typedef struct {
    int32_t position;         /* microsteps pulsed since init, + forwards */
    uint32_t waits_left;      /* half-wrap compare steps still to wait before the next pulse */
    uint32_t waits;           /* the running interval: its half-wrap steps ... */
    uint16_t first;           /* ... after a first step of this many ticks */
    uint8_t reverse;          /* the DIR pin's setting: 1 backwards (a pulse counts -1) */
    uint8_t pending;          /* 1: next_* hold a command for the next pulse */
    uint32_t next_waits;
    uint16_t next_first;
    uint8_t next_reverse;
} stepper_channel_t;

static stepper_channel_t s_stepper[ROBOT_STEPPERS];

/* The DIR pin of channel ch (forwards: left high, right low, the right motor is mirrored). */
BOARD_ISR_INLINE void stepper_write_dir(uint8_t ch, uint8_t reverse)
{
    if (ch == 0u) {
        if (reverse) PORTD &= (uint8_t)~BIT(DIR_LEFT); else PORTD |= BIT(DIR_LEFT);
    } else {
        if (reverse) PORTD |= BIT(DIR_RIGHT); else PORTD &= (uint8_t)~BIT(DIR_RIGHT);
    }
}

/* Move channel ch's compare register on by ticks (OCR1A left, OCR1B right). */
BOARD_ISR_INLINE void stepper_advance_compare(uint8_t ch, uint16_t ticks)
{
    if (ch == 0u) OCR1A = (uint16_t)(OCR1A + ticks); else OCR1B = (uint16_t)(OCR1B + ticks);
}

/*
 * The compare interrupt of channel ch (a constant once inlined).  Timer1's 16-bit registers
 * share one TEMP byte, which a compare write and a TCNT1L read change: a main loop reading
 * TCNT1 byte by byte with interrupts enabled (hal_cycles) would get a wrong high byte, so
 * TEMP (what reading TCNT1H returns, and writing TCNT1H sets) is put back on exit.
 */
BOARD_ISR_INLINE void stepper_on_compare(uint8_t ch)
{
    stepper_channel_t *s = &s_stepper[ch];
    uint8_t step_bit = ch == 0u ? BIT(STEP_LEFT) : BIT(STEP_RIGHT);
    uint8_t temp = TCNT1H;
    uint8_t rise, n;
    uint32_t waits;
    uint16_t first;

    if (s->waits_left != 0u) {                      /* a long interval: half a wrap more */
        s->waits_left--;
        stepper_advance_compare(ch, STEP_HALF_WRAP);
        TCNT1H = temp;
        return;
    }
    PORTD |= step_bit;
    rise = TCNT1L;
    if (s->reverse) s->position--; else s->position++;
    if (s->pending) {
        s->first = first = s->next_first;
        s->waits = waits = s->next_waits;
    } else {
        first = s->first;
        waits = s->waits;
    }
    stepper_advance_compare(ch, first);
    s->waits_left = waits;
    /* the rest of the 2 us; n bounds it should TCNT1 stand still (a turn takes more than a cycle) */
    for (n = STEP_PULSE_TICKS; n != 0u && (uint8_t)(TCNT1L - rise) < STEP_PULSE_TICKS; n--) {
    }
    PORTD &= (uint8_t)~step_bit;
    if (s->pending) {
        s->reverse = s->next_reverse;
        stepper_write_dir(ch, s->reverse);
        s->pending = 0u;
    }
    TCNT1H = temp;
}

ISR(TIMER1_COMPA_vect)
{
    stepper_on_compare(0u);
}

ISR(TIMER1_COMPB_vect)
{
    stepper_on_compare(1u);
}

static uint8_t stepper_compare_bit(uint8_t ch)
{
    return ch == 0u ? BIT(OCIE1A) : BIT(OCIE1B);
}

void robot_stepper_init(void)
{
    uint8_t sreg = board_lock();
    uint8_t ch;
    TIMSK1 &= (uint8_t)~(BIT(OCIE1A) | BIT(OCIE1B));
    PORTB |= BIT(STEPPER_EN);                       /* high before output: never a low glitch */
    DDRB |= BIT(STEPPER_EN);
    PORTD &= (uint8_t)~(BIT(STEP_LEFT) | BIT(DIR_LEFT) | BIT(STEP_RIGHT) | BIT(DIR_RIGHT));
    DDRD |= (uint8_t)(BIT(STEP_LEFT) | BIT(DIR_LEFT) | BIT(STEP_RIGHT) | BIT(DIR_RIGHT));
    for (ch = 0u; ch < ROBOT_STEPPERS; ch++) {
        s_stepper[ch].position = 0;
        s_stepper[ch].waits_left = 0u;
        s_stepper[ch].reverse = 0u;
        s_stepper[ch].pending = 0u;
        stepper_write_dir(ch, 0u);
    }
    board_unlock(sreg);
}

void robot_stepper_enable(uint8_t on)
{
    if (on) PORTB &= (uint8_t)~BIT(STEPPER_EN); else PORTB |= BIT(STEPPER_EN);
}

/* An interval as compare steps: one below 65536 ticks, else a first step of 32768..65535 ticks and
 * half wraps after it (no step shorter than the interrupt's latency). */
static void stepper_split(uint32_t interval_ticks, uint16_t *first, uint32_t *waits)
{
    if (interval_ticks > 0xFFFFu) {
        *waits = (interval_ticks >> 15) - 1u;
        *first = (uint16_t)((interval_ticks & (STEP_HALF_WRAP - 1u)) + STEP_HALF_WRAP);
    } else {
        *waits = 0u;
        *first = (uint16_t)interval_ticks;
    }
}

/*
 * A running channel's next pulse re-timed to its last pulse + the new interval, at least
 * ROBOT_STEP_MIN_TICKS from now: a new rate counts from the last step, not after the old
 * interval has run out (which, from a standstill's long first interval, would ignore the
 * commands of many periods).  Interrupts locked; a compare already due is left to come.
 */
static void stepper_retime(uint8_t ch, stepper_channel_t *s, uint32_t interval_ticks)
{
    const uint8_t due = ch == 0u ? BIT(OCF1A) : BIT(OCF1B);
    uint16_t now, compare, first, timed_first;
    uint32_t remaining, current, since, left, waits, timed_waits;
    now = TCNT1;                                    /* before the flag: a match after it is seen */
    if (TIFR1 & due) return;
    compare = ch == 0u ? OCR1A : OCR1B;
    remaining = (uint32_t)(uint16_t)(compare - now) + s->waits_left * STEP_HALF_WRAP;
    current = (uint32_t)s->first + s->waits * STEP_HALF_WRAP;
    since = current > remaining ? current - remaining : 0u;
    left = interval_ticks > since + ROBOT_STEP_MIN_TICKS ? interval_ticks - since : ROBOT_STEP_MIN_TICKS;
    stepper_split(left, &first, &waits);
    stepper_split(since + left, &timed_first, &timed_waits);
    /* The old compare may have matched while this was worked out (a few hundred cycles): then its
     * pulse is due and stays as it is.  now + first is still at least ROBOT_STEP_MIN_TICKS less that
     * time ahead, so the new compare cannot be missed. */
    if (ch == 0u) OCR1A = (uint16_t)(now + first); else OCR1B = (uint16_t)(now + first);
    if (TIFR1 & due) {                              /* matched before the write: the due path after all */
        if (ch == 0u) OCR1A = compare; else OCR1B = compare;
        return;
    }
    s->first = timed_first;                         /* the interval now being timed */
    s->waits = timed_waits;
    s->waits_left = waits;
}

void robot_stepper_command(uint8_t ch, uint32_t interval_ticks, uint8_t reverse)
{
    stepper_channel_t *s;
    uint8_t compare_bit, sreg;
    uint32_t waits;
    uint16_t first;

    if (ch >= ROBOT_STEPPERS) return;
    s = &s_stepper[ch];
    compare_bit = stepper_compare_bit(ch);
    reverse = reverse != 0u;
    if (interval_ticks != 0u && interval_ticks < ROBOT_STEP_MIN_TICKS) interval_ticks = ROBOT_STEP_MIN_TICKS;
    stepper_split(interval_ticks, &first, &waits);

    sreg = board_lock();
    if (interval_ticks == 0u) {                     /* stop now */
        TIMSK1 &= (uint8_t)~compare_bit;
        s->pending = 0u;
    } else if (TIMSK1 & compare_bit) {              /* running: the next pulse re-timed, then this interval */
        s->next_first = first;
        s->next_waits = waits;
        s->next_reverse = reverse;
        s->pending = 1u;
        if (reverse != s->reverse) {                /* STEP is low here: a due pulse still gets the ISR's entry, ~3 us */
            s->reverse = reverse;
            stepper_write_dir(ch, reverse);
        }
        stepper_retime(ch, s, interval_ticks);
    } else {                                        /* stopped: DIR now, the first pulse an interval away */
        s->reverse = reverse;
        stepper_write_dir(ch, reverse);
        s->first = first;
        s->waits = waits;
        s->waits_left = waits;
        s->pending = 0u;
        if (ch == 0u) {
            OCR1A = (uint16_t)(TCNT1 + first);
            TIFR1 = BIT(OCF1A);                     /* the match flag set while stopped (write 1 clears) */
        } else {
            OCR1B = (uint16_t)(TCNT1 + first);
            TIFR1 = BIT(OCF1B);
        }
        TIMSK1 |= compare_bit;
    }
    board_unlock(sreg);
}

int32_t robot_stepper_position(uint8_t ch)
{
    int32_t position;
    uint8_t sreg;
    if (ch >= ROBOT_STEPPERS) return 0;
    sreg = board_lock();
    position = s_stepper[ch].position;
    board_unlock(sreg);
    return position;
}

/* ==== I2C (TWI) ======================================================================= */

/*
 * Every transfer is run by the TWI interrupt, step by step (a step: TWINT, the status in TWSR);
 * robot_i2c_write and robot_i2c_read_reg start one and wait for its end, each step bounded.
 * (Polling TWINT instead would not run in simavr 1.6, the virtual robot's emulator, where a 1
 * written to TWINT does not clear it; the interrupt comes at each step there as on hardware.)
 * A blocking transfer replaces a result of robot_i2c_start_read not yet polled.
 */
#define TWI_HZ 400000UL
#define TWI_TWBR ((F_CPU / TWI_HZ - 16UL) / 2UL)    /* prescaler 1: SCL = F_CPU / (16 + 2 TWBR) */
#if TWI_TWBR < 10 || TWI_TWBR > 255 || F_CPU % TWI_HZ != 0
#error "TWI: F_CPU gives no exact 400 kHz TWBR"
#endif
#define TWI_STEP_CYCLES (F_CPU / 1000UL)    /* a blocking transfer gives up when a step takes 1 ms */
#define TWI_ASYNC_CYCLES (F_CPU / 500UL)    /* robot_i2c_poll gives up 2 ms after the start */
#define TWI_STOP_LOOPS 50u                  /* bound of a STOP's wait: 50 turns of 8 cycles, 25 us */
#define TWI_READ_MAX 32u

/* The running transfer: START, SLA+W, tx bytes, then (rx_left != 0) repeated START, SLA+R and
 * rx bytes, the last one NACKed, then STOP. */
typedef struct {
    uint8_t sla_w;            /* the address shifted left, write bit 0 */
    const volatile uint8_t *tx;   /* bytes still to write and their count */
    uint8_t tx_left;
    volatile uint8_t *rx;     /* where the next read byte goes, and how many are still to read */
    uint8_t rx_left;
    uint8_t reg;              /* the register byte of a read: tx points at it */
    uint16_t steps_left;      /* steps the transfer may still take (one more: a broken bus, ROBOT_I2C_BUS) */
    int8_t result;            /* ROBOT_I2C_BUSY while running; idle (done and reported) is ROBOT_I2C_OK */
    uint32_t started;         /* hal_cycles() at robot_i2c_start_read */
} twi_transfer_t;

static volatile twi_transfer_t s_twi;

/* Hand the bus back to the TWI for the next step (TWINT written 1 clears it). */
BOARD_ISR_INLINE void twi_go(uint8_t bits)
{
    TWCR = (uint8_t)(BIT(TWINT) | BIT(TWEN) | BIT(TWIE) | bits);
}

/* The transfer ends: a STOP (with a bus error it only resets the TWI), the interrupt off. */
BOARD_ISR_INLINE void twi_finish(int8_t result)
{
    TWCR = (uint8_t)(BIT(TWINT) | BIT(TWEN) | BIT(TWSTO));
    s_twi.result = result;
}

/* One step of the transfer, after TWINT. */
BOARD_ISR_INLINE void twi_step(void)
{
    if (--s_twi.steps_left == 0u) {                 /* more steps than the transfer has */
        twi_finish(ROBOT_I2C_BUS);
        return;
    }
    switch (TW_STATUS) {
    case TW_START:                                  /* every transfer begins by writing */
        TWDR = s_twi.sla_w;
        twi_go(0u);
        break;
    case TW_REP_START:
        TWDR = (uint8_t)(s_twi.sla_w | TW_READ);
        twi_go(0u);
        break;
    case TW_MT_SLA_ACK:
    case TW_MT_DATA_ACK:
        if (s_twi.tx_left != 0u) {
            TWDR = *s_twi.tx;
            s_twi.tx++;
            s_twi.tx_left--;
            twi_go(0u);
        } else if (s_twi.rx_left != 0u) {
            twi_go(BIT(TWSTA));
        } else {
            twi_finish(ROBOT_I2C_OK);
        }
        break;
    case TW_MR_DATA_ACK:
        *s_twi.rx = TWDR;
        s_twi.rx++;
        s_twi.rx_left--;
        twi_go(s_twi.rx_left > 1u ? BIT(TWEA) : 0u);   /* ACK all but the last byte */
        break;
    case TW_MR_SLA_ACK:
        twi_go(s_twi.rx_left > 1u ? BIT(TWEA) : 0u);
        break;
    case TW_MR_DATA_NACK:                           /* the last byte */
        *s_twi.rx = TWDR;
        s_twi.rx_left = 0u;
        twi_finish(ROBOT_I2C_OK);
        break;
    case TW_MT_SLA_NACK:
    case TW_MR_SLA_NACK:
    case TW_MT_DATA_NACK:
        twi_finish(ROBOT_I2C_NACK);
        break;
    case TW_MT_ARB_LOST:                            /* another master has the bus: no STOP */
        TWCR = (uint8_t)(BIT(TWINT) | BIT(TWEN));
        s_twi.result = ROBOT_I2C_BUS;
        break;
    default:                                        /* TW_BUS_ERROR, or no state of a master */
        twi_finish(ROBOT_I2C_BUS);
        break;
    }
}

ISR(TWI_vect)
{
    twi_step();
}

/* Bounded wait while TWSTO is set (a STOP under way); 1 if it ended in time. */
static uint8_t twi_stop_done(void)
{
    uint8_t loops;
    for (loops = TWI_STOP_LOOPS; loops != 0u; loops--) {
        if (!(TWCR & BIT(TWSTO))) return 1u;
    }
    return 0u;
}

/* Set up a transfer and send its START (the STOP of the one before finished first, bounded;
 * a STOP that never ends resets the TWI). */
static void twi_begin(uint8_t addr, const volatile uint8_t *tx, uint8_t tx_len, volatile uint8_t *rx, uint8_t rx_len)
{
    s_twi.sla_w = (uint8_t)(addr << 1);
    s_twi.tx = tx;
    s_twi.tx_left = tx_len;
    s_twi.rx = rx;
    s_twi.rx_left = rx_len;
    s_twi.steps_left = (uint16_t)((uint16_t)tx_len + rx_len + 6u);  /* START, SLA+W, tx, START, SLA+R, rx: + 1 */
    s_twi.result = ROBOT_I2C_BUSY;
    if (!twi_stop_done()) TWCR = 0u;
    twi_go(BIT(TWSTA));
}

/* Wait for the transfer to end, each step within TWI_STEP_CYCLES; a step that does not come:
 * STOP, the TWI released, ROBOT_I2C_TIMEOUT.  Needs interrupts enabled (hal_init). */
static int8_t twi_wait(void)
{
    uint16_t steps_left = s_twi.steps_left;
    uint32_t since = hal_cycles();
    int8_t result;
    while ((result = s_twi.result) == ROBOT_I2C_BUSY) {
        uint32_t now = hal_cycles();
        if (s_twi.steps_left != steps_left) {
            steps_left = s_twi.steps_left;
            since = now;
        } else if (now - since > TWI_STEP_CYCLES) {
            robot_i2c_abort();
            return ROBOT_I2C_TIMEOUT;
        }
    }
    s_twi.result = ROBOT_I2C_OK;
    return result;
}

void robot_i2c_init(void)
{
    TWCR = 0u;
    PORTC |= (uint8_t)(BIT(PC4) | BIT(PC5));       /* weak pull-ups beside the bus's own */
    TWSR = 0u;                                      /* prescaler 1 */
    TWBR = (uint8_t)TWI_TWBR;
    s_twi.result = ROBOT_I2C_OK;
    TWCR = BIT(TWEN);
}

int8_t robot_i2c_write(uint8_t addr, const uint8_t *data, uint8_t len)
{
    if (s_twi.result == ROBOT_I2C_BUSY) return ROBOT_I2C_BUS;
    twi_begin(addr, data, len, NULL, 0u);
    return twi_wait();
}

int8_t robot_i2c_read_reg(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len)
{
    int8_t result = robot_i2c_start_read(addr, reg, data, len);
    return result == ROBOT_I2C_OK ? twi_wait() : result;
}

int8_t robot_i2c_start_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len)
{
    if (s_twi.result == ROBOT_I2C_BUSY || len == 0u || len > TWI_READ_MAX) return ROBOT_I2C_BUS;
    s_twi.reg = reg;
    s_twi.started = hal_cycles();
    twi_begin(addr, &s_twi.reg, 1u, data, len);
    return ROBOT_I2C_OK;
}

int8_t robot_i2c_poll(void)
{
    int8_t result = s_twi.result;
    if (result == ROBOT_I2C_BUSY) {
        if ((uint32_t)(hal_cycles() - s_twi.started) <= TWI_ASYNC_CYCLES) return ROBOT_I2C_BUSY;
        robot_i2c_abort();
        return ROBOT_I2C_TIMEOUT;
    }
    s_twi.result = ROBOT_I2C_OK;
    return result;
}

/* A STOP (the interrupt off, so the transfer takes no further step), then the TWI off: SDA and
 * SCL are port inputs again (pull-ups) and the TWI's state machine is reset; the next transfer
 * switches it back on. */
void robot_i2c_abort(void)
{
    uint8_t sreg = board_lock();
    TWCR = (uint8_t)(BIT(TWINT) | BIT(TWEN) | BIT(TWSTO));
    s_twi.result = ROBOT_I2C_OK;
    board_unlock(sreg);
    (void)twi_stop_done();
    TWCR = 0u;
}

/* ==== ADC ============================================================================ */

#define ADC_INPUTS 8u
#define ADC_MUX_AVCC BIT(REFS0)
#define ADC_CONVERT (uint8_t)(BIT(ADEN) | BIT(ADSC) | BIT(ADIE) | BIT(ADPS2) | BIT(ADPS1) | BIT(ADPS0))
#define ADC_DIGITAL_PINS 0x0Fu        /* A0..A3 lose their digital input; A4/A5 are the TWI's */

static volatile uint16_t s_adc_counts[ADC_INPUTS];  /* the latest conversion of each input */
static volatile uint8_t s_adc_new[ADC_INPUTS];      /* conversions since robot_adc_latest, <= 255 */
static volatile uint8_t s_adc_following[ADC_INPUTS];/* the input converted after input k */
static volatile uint8_t s_adc_input;                /* the input being converted */
static volatile uint8_t s_adc_first;                /* the sweep's first input (ADC_INPUTS: none) */
static volatile uint8_t s_adc_busy;                 /* a sweep is running */

/* One conversion done: the next input of the sweep, or the sweep ends after the last one. */
ISR(ADC_vect)
{
    uint8_t input = s_adc_input;
    s_adc_counts[input] = ADC;
    if (s_adc_new[input] != 255u) s_adc_new[input]++;
    input = s_adc_following[input];
    if (input == s_adc_first) {
        s_adc_busy = 0u;
        ADCSRA = (uint8_t)(ADC_CONVERT & (uint8_t)~BIT(ADSC));
        return;
    }
    s_adc_input = input;
    ADMUX = (uint8_t)(ADC_MUX_AVCC | input);
    ADCSRA = ADC_CONVERT;
}

void robot_adc_sweep(void)
{
    uint8_t sreg = board_lock();
    if (!s_adc_busy && s_adc_first != ADC_INPUTS) {
        s_adc_busy = 1u;
        s_adc_input = s_adc_first;
        ADMUX = (uint8_t)(ADC_MUX_AVCC | s_adc_first);
        ADCSRA = (uint8_t)(ADC_CONVERT | BIT(ADIF));
    }
    board_unlock(sreg);
}

void robot_adc_start(uint8_t channel_mask)
{
    uint8_t k, next, first = ADC_INPUTS;
    ADCSRA = 0u;                                    /* off: a running conversion ends, no interrupt */
    s_adc_busy = 0u;
    s_adc_first = ADC_INPUTS;
    for (k = 0u; k < ADC_INPUTS; k++) {
        s_adc_counts[k] = 0u;
        s_adc_new[k] = 0u;
        if (!(channel_mask & BIT(k))) continue;
        if (first == ADC_INPUTS) first = k;
        next = k;
        do {
            next = (uint8_t)((next + 1u) & (ADC_INPUTS - 1u));
        } while (!(channel_mask & BIT(next)));
        s_adc_following[k] = next;
    }
    if (first == ADC_INPUTS) return;                /* no channel: the ADC stays off */
    DIDR0 = (uint8_t)(channel_mask & ADC_DIGITAL_PINS);
    s_adc_first = first;
    robot_adc_sweep();                              /* ADIF written 1 there: a stale flag cleared */
}

uint8_t robot_adc_latest(uint8_t ch, uint16_t *counts)
{
    uint8_t fresh, sreg;
    if (ch >= ADC_INPUTS) {
        *counts = 0u;
        return 0u;
    }
    sreg = board_lock();
    *counts = s_adc_counts[ch];
    fresh = s_adc_new[ch];
    s_adc_new[ch] = 0u;
    board_unlock(sreg);
    return fresh;
}

/* ==== reset cause and watchdog ======================================================== */

static uint8_t s_reset_flags BOARD_NOINIT;

/* avr-libc's .init3 calls it (the stack and r1 are set up by then, in .init2): an ordinary
 * function, so that gcc can size its stack (it cannot for a naked one). */
#if defined(__AVR__)
__asm__(".section .init3,\"ax\",@progbits\n\tcall robot_board_save_reset_flags\n\t.text\n");
#endif

__attribute__((used)) void robot_board_save_reset_flags(void)
{
    s_reset_flags = MCUSR;
    MCUSR = 0u;                                     /* WDRF first: while it is set WDE stays on */
    wdt_disable();
}

uint8_t robot_reset_cause(void)
{
    uint8_t cause = 0u;
    if (s_reset_flags & BIT(PORF)) cause |= ROBOT_RESET_POWER;
    if (s_reset_flags & BIT(EXTRF)) cause |= ROBOT_RESET_EXTERNAL;
    if (s_reset_flags & BIT(BORF)) cause |= ROBOT_RESET_BROWNOUT;
    if (s_reset_flags & BIT(WDRF)) cause |= ROBOT_RESET_WATCHDOG;
    return cause;
}

void robot_watchdog_start(void)
{
    wdt_enable(WDTO_30MS);                          /* system-reset mode; the timed sequence in asm */
}

void robot_watchdog_kick(void)
{
    wdt_reset();
}

/* ==== UART transmit ring ============================================================== */

#define UART_RING 128u                /* power of two; head - tail (mod 256) counts the bytes queued */

static volatile uint8_t s_tx_ring[UART_RING];
static volatile uint8_t s_tx_head;    /* bytes queued, mod 256 (main loop) */
static volatile uint8_t s_tx_tail;    /* bytes handed to UDR0, mod 256 (the interrupt) */

ISR(USART_UDRE_vect)
{
    uint8_t tail = s_tx_tail;
    if (tail != s_tx_head) {
        UDR0 = s_tx_ring[tail & (UART_RING - 1u)];
        tail++;
        s_tx_tail = tail;
    }
    if (tail == s_tx_head) UCSR0B &= (uint8_t)~BIT(UDRIE0);    /* empty: no more interrupts */
}

uint16_t robot_uart_free(void)
{
    return (uint16_t)(UART_RING - (uint8_t)(s_tx_head - s_tx_tail));
}

void robot_uart_put(uint8_t byte)
{
    uint8_t head = s_tx_head, sreg;
    if ((uint8_t)(head - s_tx_tail) >= UART_RING) return;      /* full: dropped */
    s_tx_ring[head & (UART_RING - 1u)] = byte;
    s_tx_head = (uint8_t)(head + 1u);
    sreg = board_lock();                            /* UCSR0B is shared with the RX interrupt */
    UCSR0B |= BIT(UDRIE0);
    board_unlock(sreg);
}

/* ==== SPI master: the NRF24L01 ========================================================= */

#define SPI_SCK    PB5                /* D13 */
#define SPI_MISO   PB4                /* D12 */
#define SPI_MOSI   PB3                /* D11 */
#define RADIO_CSN  PB2                /* D10, also the SPI's SS: an output keeps the SPI a master */
#define RADIO_CE   PB1                /* D9 */
#define RADIO_IRQ  PD4                /* D4, the radio's active-low IRQ */

/* Polls of SPIF a byte may take: a byte is 32 cycles at clk/4, a poll at least 4: 8 polls; the
 * bound (>= 400 cycles) is only reached by a stuck SPI. */
#define SPI_BYTE_POLLS 100u

/* PORTB is the main loop's only (EN, CSN, CE); PORTD's STEP and DIR bits are the compare
 * interrupts': its bit here is a single sbi/cbi, which no interrupt can split. */
void robot_spi_init(void)
{
    PORTB |= BIT(RADIO_CSN);                        /* high before output: the radio deselected */
    PORTB &= (uint8_t)~(BIT(RADIO_CE) | BIT(SPI_SCK) | BIT(SPI_MOSI));
    DDRB |= (uint8_t)(BIT(RADIO_CSN) | BIT(RADIO_CE) | BIT(SPI_SCK) | BIT(SPI_MOSI));
    DDRB &= (uint8_t)~BIT(SPI_MISO);
    DDRD &= (uint8_t)~BIT(RADIO_IRQ);
    PORTD |= BIT(RADIO_IRQ);                        /* pull-up: no radio reads as no interrupt */
    SPSR = 0u;                                      /* SPI2X off */
    SPCR = (uint8_t)(BIT(SPE) | BIT(MSTR));         /* mode 0, MSB first, clk/4: 4 MHz */
}

int8_t robot_spi_transfer(const uint8_t *tx, uint8_t *rx, uint8_t len)
{
    int8_t result = ROBOT_SPI_OK;
    uint8_t i;
    PORTB &= (uint8_t)~BIT(RADIO_CSN);
    for (i = 0u; i < len; i++) {
        uint8_t polls, byte;
        SPDR = tx != NULL ? tx[i] : 0xFFu;
        for (polls = SPI_BYTE_POLLS; polls != 0u && !(SPSR & BIT(SPIF)); polls--) {
        }
        if (polls == 0u) {
            result = ROBOT_SPI_TIMEOUT;
            break;
        }
        byte = SPDR;                                /* SPSR read with SPIF set, then SPDR: SPIF cleared */
        if (rx != NULL) rx[i] = byte;
    }
    PORTB |= BIT(RADIO_CSN);
    return result;
}

void robot_radio_ce(uint8_t on)
{
    if (on) PORTB |= BIT(RADIO_CE); else PORTB &= (uint8_t)~BIT(RADIO_CE);
}

uint8_t robot_radio_irq(void)
{
    return (uint8_t)((PIND & BIT(RADIO_IRQ)) == 0u);          /* low: asserted */
}
