/*
 * vrobot_probe: a small ATmega328P firmware that exercises the virtual robot (hil/vrobot) from
 * the AVR's side, for tests/test_vrobot.py.  Register level, 16 MHz, C99.
 *
 * At boot it prints "R <MCUSR> W <WHO_AM_I or error> C <ACCEL_CONFIG read back>" (hex), having
 * woken the MPU6050 and set its accelerometer range to PROBE_AFS; then, every 2 ms period (Timer0),
 * it updates robot_status (the patrol robot's layout, fields derived from the period so a reader
 * can check the layout) and every PROBE_REPORT_PERIODS periods prints
 *   "P <period> <microsteps> <burst status> <ax> <ay> <az> <temp> <gx> <gy> <gz> <adc0> <adc1>"
 * (decimal; burst status 0 or the TWSR at the failure).  From PROBE_STEP_START_MS on it pulses
 * PROBE_STEPS microsteps on both motors at PROBE_STEP_HZ (Timer1 compare), forwards, drivers
 * enabled (EN low).  With PROBE_WATCHDOG 1 the watchdog runs at 30 ms, kicked every period.
 * Every byte received on the UART is echoed as "E <hex>".
 */
#include <stdint.h>

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>

#ifndef PROBE_STEP_HZ
#define PROBE_STEP_HZ 1000u
#endif
#ifndef PROBE_STEPS
#define PROBE_STEPS 1000u
#endif
#ifndef PROBE_STEP_START_MS
#define PROBE_STEP_START_MS 200u
#endif
#ifndef PROBE_WATCHDOG
#define PROBE_WATCHDOG 0
#endif
#ifndef PROBE_AFS
#define PROBE_AFS 0u
#endif
#define PROBE_REPORT_PERIODS 25u          /* 50 ms */
#define PERIOD_MS 2u
#define TWI_WAIT_LOOPS 20000u             /* bound of every TWI wait (~5 ms) */
#define ADC_WAIT_LOOPS 20000u
#define MPU_ADDR 0x68u

typedef struct {
    uint32_t period;
    int32_t r_um;
    int32_t y_um;
    int32_t u_mN;
    int32_t rate;
    uint32_t work_cycles_max;
    uint16_t faults;
    uint16_t misses;
    uint8_t state;
    uint8_t pad[3];
} robot_status_t;

volatile robot_status_t robot_status;
static volatile uint16_t steps_left;
static volatile int32_t steps_done;

ISR(TIMER1_COMPA_vect)
{
    if (!steps_left)
        return;
    PORTD |= (uint8_t)((1u << PD2) | (1u << PD3));
    __asm__ __volatile__("nop\n\tnop\n\tnop\n\tnop");
    PORTD &= (uint8_t)~((1u << PD2) | (1u << PD3));
    steps_left--;
    steps_done++;
}

static void uart_init(void)
{
    UCSR0A = (uint8_t)(1u << U2X0);
    UBRR0 = 1u;                                      /* 16 MHz / (8 * 2) = 1 Mbaud */
    UCSR0B = (uint8_t)((1u << TXEN0) | (1u << RXEN0));
    UCSR0C = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00));
}

static void uart_put(char c)
{
    while (!(UCSR0A & (1u << UDRE0)))
        ;
    UDR0 = (uint8_t)c;
}

static void put_str(const char *s)
{
    while (*s)
        uart_put(*s++);
}

/* Decimal by subtracting powers of ten: no 32-bit division, which would cost the AVR ~600 cycles a digit. */
static void put_dec(int32_t v)
{
    static const uint32_t powers[] = {1000000000u, 100000000u, 10000000u, 1000000u, 100000u, 10000u, 1000u,
                                      100u, 10u, 1u};
    uint32_t u = v < 0 ? (uint32_t)(-(v + 1)) + 1u : (uint32_t)v;
    uint8_t started = 0;
    if (v < 0)
        uart_put('-');
    for (uint8_t i = 0; i < sizeof powers / sizeof powers[0]; i++) {
        uint8_t digit = 0;
        while (u >= powers[i]) {
            u -= powers[i];
            digit++;
        }
        if (digit || started || powers[i] == 1u) {
            uart_put((char)('0' + digit));
            started = 1;
        }
    }
}

static void put_hex(uint8_t v)
{
    static const char digits[] = "0123456789abcdef";
    uart_put(digits[v >> 4]);
    uart_put(digits[v & 15u]);
}

/* Wait for TWINT (bounded); the status, or 0xFF on a timeout. */
static uint8_t twi_wait(void)
{
    for (uint16_t i = 0; i < TWI_WAIT_LOOPS; i++)
        if (TWCR & (1u << TWINT))
            return (uint8_t)(TWSR & 0xF8u);
    return 0xFFu;
}

static void twi_stop(void)
{
    TWCR = (uint8_t)((1u << TWINT) | (1u << TWSTO) | (1u << TWEN));
}

/* Start (or repeat) and send the address byte; 0, or the status that went wrong. */
static uint8_t twi_address(uint8_t sla, uint8_t want)
{
    TWCR = (uint8_t)((1u << TWINT) | (1u << TWSTA) | (1u << TWEN));
    uint8_t st = twi_wait();
    if (st != 0x08u && st != 0x10u)
        return st;
    TWDR = sla;
    TWCR = (uint8_t)((1u << TWINT) | (1u << TWEN));
    st = twi_wait();
    return st == want ? 0u : st;
}

static uint8_t twi_send(uint8_t byte)
{
    TWDR = byte;
    TWCR = (uint8_t)((1u << TWINT) | (1u << TWEN));
    const uint8_t st = twi_wait();
    return st == 0x28u ? 0u : st;
}

/* Write value to register reg: 0, or the failing status. */
static uint8_t mpu_write(uint8_t reg, uint8_t value)
{
    uint8_t st = twi_address((uint8_t)(MPU_ADDR << 1), 0x18u);
    if (!st)
        st = twi_send(reg);
    if (!st)
        st = twi_send(value);
    twi_stop();
    return st;
}

/* Read n bytes from register reg on: 0, or the failing status. */
static uint8_t mpu_read(uint8_t reg, uint8_t *data, uint8_t n)
{
    uint8_t st = twi_address((uint8_t)(MPU_ADDR << 1), 0x18u);
    if (!st)
        st = twi_send(reg);
    if (!st)
        st = twi_address((uint8_t)((MPU_ADDR << 1) | 1u), 0x40u);
    for (uint8_t i = 0; !st && i < n; i++) {
        const uint8_t last = (uint8_t)(i + 1u == n);
        TWCR = (uint8_t)((1u << TWINT) | (1u << TWEN) | (last ? 0u : (1u << TWEA)));
        const uint8_t got = twi_wait();
        if (got != (last ? 0x58u : 0x50u))
            st = got;
        else
            data[i] = TWDR;
    }
    twi_stop();
    return st;
}

/* One conversion of channel ch against AVCC; 0xFFFF on a timeout. */
static uint16_t adc_read(uint8_t ch)
{
    ADMUX = (uint8_t)((1u << REFS0) | ch);
    ADCSRA = (uint8_t)((1u << ADEN) | (1u << ADSC) | 7u);
    for (uint16_t i = 0; i < ADC_WAIT_LOOPS; i++)
        if (!(ADCSRA & (1u << ADSC)))
            return ADC;
    return 0xFFFFu;
}

static void report(uint32_t period)
{
    uint8_t raw[14] = {0};
    const uint8_t st = mpu_read(0x3Bu, raw, sizeof raw);
    int32_t microsteps;
    cli();
    microsteps = steps_done;
    sei();
    put_str("P ");
    put_dec((int32_t)period);
    uart_put(' ');
    put_dec(microsteps);
    uart_put(' ');
    put_dec(st);
    for (uint8_t i = 0; i < 7u; i++) {
        uart_put(' ');
        put_dec(st ? 0 : (int16_t)(uint16_t)((uint16_t)raw[2u * i] << 8 | raw[2u * i + 1u]));
    }
    uart_put(' ');
    put_dec(adc_read(0));
    uart_put(' ');
    put_dec(adc_read(1));
    uart_put('\n');
}

int main(void)
{
    const uint8_t cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
    uart_init();
    TWSR = 0;
    TWBR = 12u;                                      /* 400 kHz */
    TWCR = (uint8_t)(1u << TWEN);

    uint8_t who = 0, afs = 0;
    uint8_t st = mpu_read(0x75u, &who, 1);
    if (!st)
        st = mpu_write(0x6Bu, 0x01u);                /* awake, PLL on the gyro X clock */
    if (!st)
        st = mpu_write(0x1Cu, (uint8_t)(PROBE_AFS << 3));
    if (!st)
        st = mpu_read(0x1Cu, &afs, 1);
    put_str("R ");
    put_hex(cause);
    put_str(" W ");
    put_hex(st ? st : who);
    put_str(" C ");
    put_hex(afs);
    uart_put('\n');

    DDRD |= (uint8_t)((1u << PD2) | (1u << PD3) | (1u << PD5) | (1u << PD6));
    PORTD = (uint8_t)((PORTD | (1u << PD5)) & ~(1u << PD6));   /* left DIR high, right DIR low: forward */
    DDRB |= (uint8_t)(1u << PB0);
    PORTB &= (uint8_t)~(1u << PB0);                  /* drivers enabled */

    TCCR0A = (uint8_t)(1u << WGM01);                 /* CTC, 16 MHz / 256 / 125 = 2 ms */
    TCCR0B = (uint8_t)(1u << CS02);
    OCR0A = 124u;
#if PROBE_STEP_HZ
    TCCR1A = 0;
    TCCR1B = (uint8_t)((1u << WGM12) | (1u << CS10));   /* CTC on OCR1A, clk/1 */
    OCR1A = (uint16_t)(F_CPU / PROBE_STEP_HZ - 1u);
    TIMSK1 = (uint8_t)(1u << OCIE1A);
#endif
    if (PROBE_WATCHDOG)
        wdt_enable(WDTO_30MS);
    sei();

    for (uint32_t period = 1;; period++) {
        while (!(TIFR0 & (1u << OCF0A))) {
            if (UCSR0A & (1u << RXC0)) {
                const uint8_t byte = UDR0;
                put_str("E ");
                put_hex(byte);
                uart_put('\n');
            }
        }
        TIFR0 = (uint8_t)(1u << OCF0A);
        if (PROBE_WATCHDOG)
            wdt_reset();
        if (period == PROBE_STEP_START_MS / PERIOD_MS) {
            cli();
            steps_left = PROBE_STEPS;
            sei();
        }
        int32_t microsteps;
        cli();
        microsteps = steps_done;
        sei();
        robot_status.r_um = -(int32_t)period;
        robot_status.y_um = microsteps;
        robot_status.u_mN = (int32_t)period * 3;
        robot_status.rate = (int32_t)PROBE_STEP_HZ;
        robot_status.work_cycles_max = period * 7u;
        robot_status.faults = (uint16_t)(period & 0x7Fu);
        robot_status.misses = (uint16_t)period;
        robot_status.state = (uint8_t)(period % 5u);
        robot_status.period = period;                /* last: a reader sees whole updates */
        if (period % PROBE_REPORT_PERIODS == 0)
            report(period);
    }
}
