/*
 * it3gen HAL for the ATmega328P (16 MHz, Arduino Uno class): USART0 with U2X,
 * polled TX and an RX-complete interrupt into a ring buffer; Timer1 at clk/1
 * as the cycle counter, extended to 32 bits by its overflow interrupt.
 * Runs on hardware, in simavr (cycle-accurate: hal_cycles() are CPU cycles)
 * and in qemu-system-avr -M uno (whose timers are not cycle-accurate).
 *
 * Start-up code and vector table: avr-libc's crt (see docs/firmware.md).
 */
#include <stdint.h>
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>

#include "it3_hal.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#ifndef IT3_BAUD
#define IT3_BAUD 1000000u
#endif
#ifndef IT3_RX_RING
#define IT3_RX_RING 32u                      /* power of two, <= 256: a MEAS arriving during a step or reply */
#endif

/*
 * U2X: baud = F_CPU / (8 (UBRR + 1)).  By default the divisor must be exact (0 %
 * error); IT3_BAUD_ALLOW_ERROR (make AVR_BAUD_ALLOW_ERROR=1) accepts the nearest
 * divisor within 2.5 % (e.g. 115200 at 16 MHz: 2.1 %).
 */
#define UBRR_DIV ((F_CPU + 4UL * IT3_BAUD) / (8UL * IT3_BAUD))          /* rounded divisor */
#if UBRR_DIV < 1 || UBRR_DIV > 4096
#error "IT3_BAUD: out of range for this F_CPU"
#endif
#if !defined(IT3_BAUD_ALLOW_ERROR)
#if (F_CPU % (8UL * IT3_BAUD)) != 0
#error "IT3_BAUD: F_CPU / (8 * BAUD) must be an integer (0 % error with U2X), e.g. 2000000, 1000000, 500000, 250000; or AVR_BAUD_ALLOW_ERROR=1"
#endif
#elif (F_CPU / (8UL * UBRR_DIV)) * 1000UL > IT3_BAUD * 1025UL || (F_CPU / (8UL * UBRR_DIV)) * 1000UL < IT3_BAUD * 975UL
#error "IT3_BAUD: more than 2.5 % baud error at this F_CPU"
#endif
#define UBRR_VALUE ((uint16_t)(UBRR_DIV - 1UL))

#define WAIT_LOOPS 60000u                    /* bound of every UART wait (> 1 byte at 2400 baud) */

static volatile uint16_t s_t1_wraps;
static volatile uint8_t s_rx[IT3_RX_RING];
static volatile uint8_t s_rx_head, s_rx_tail;
static volatile uint8_t s_rx_paused;

ISR(TIMER1_OVF_vect)
{
    s_t1_wraps++;
}

/*
 * Ring full: leave the byte in UDR0 and mask the interrupt until the main loop
 * has taken a byte.  On hardware further bytes then overrun (and the frame fails
 * its CRC); an emulator with flow control (QEMU) simply waits.
 */
ISR(USART_RX_vect)
{
    uint8_t next = (uint8_t)((s_rx_head + 1u) & (IT3_RX_RING - 1u));
    if (next == s_rx_tail) {
        UCSR0B = (uint8_t)(UCSR0B & (uint8_t)~(1u << RXCIE0));
        s_rx_paused = 1u;
        return;
    }
    s_rx[s_rx_head] = UDR0;
    s_rx_head = next;
}

void hal_init(void)
{
    /* Timer1: normal mode, clk/1, overflow interrupt */
    TCCR1A = 0;
    TCCR1B = (uint8_t)(1u << CS10);
    TCNT1 = 0;
    TIMSK1 = (uint8_t)(1u << TOIE1);
    /* USART0: 8N1, U2X, RX interrupt */
    UBRR0 = UBRR_VALUE;
    UCSR0A = (uint8_t)(1u << U2X0);
    UCSR0C = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00));
    UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0));
    sei();
}

int hal_uart_getc(uint8_t *c)
{
    uint8_t tail = s_rx_tail;
    if (tail == s_rx_head) return 0;
    *c = s_rx[tail];
    s_rx_tail = (uint8_t)((tail + 1u) & (IT3_RX_RING - 1u));
    if (s_rx_paused) {                       /* room again: take the byte waiting in UDR0 */
        s_rx_paused = 0;
        UCSR0B = (uint8_t)(UCSR0B | (1u << RXCIE0));
    }
    return 1;
}

/* Wait, bounded, for a bit of UCSR0A. */
static void wait_uart(uint8_t bit)
{
    uint16_t i;
    for (i = 0; i < WAIT_LOOPS && !(UCSR0A & (1u << bit)); i++) {
    }
}

void hal_uart_putc(uint8_t c)
{
    wait_uart(UDRE0);
    UCSR0A = (uint8_t)((1u << U2X0) | (1u << TXC0));   /* clear TXC0 (write 1), keep U2X */
    UDR0 = c;
}

/*
 * Lock-free (no cli): QEMU's AVR model only re-checks pending interrupts when one
 * is raised or on RETI, so an interrupt raised while the main loop polls with
 * interrupts masked would wait for the next one (milliseconds).  Retry when the
 * overflow ISR ran in between (also catches a torn 16-bit read of the wrap count).
 * Main-loop context only (s_last).  QEMU derives TCNT1 from host time and runs
 * the overflow late, so its count can step back by a wrap: the result is
 * clamped to be monotonic (never taken on hardware or in simavr).
 */
uint32_t hal_cycles(void)
{
    static uint32_t s_last;
    uint32_t v;
    uint8_t tries;
    for (tries = 0; tries < 8u; tries++) {
        uint16_t h1 = s_t1_wraps;
        uint16_t lo = TCNT1;
        uint8_t pending = (uint8_t)(TIFR1 & (1u << TOV1));
        uint16_t h2 = s_t1_wraps;
        if (h1 != h2) continue;
        if (pending && lo < 0x8000u) h1++;   /* wrapped, ISR not run yet (interrupts masked) */
        v = ((uint32_t)h1 << 16) | lo;
        if ((int32_t)(v - s_last) < 0) v = s_last;
        s_last = v;
        return v;
    }
    return s_last;
}

uint32_t hal_cpu_hz(void)
{
    return (uint32_t)F_CPU;
}

void hal_halt(void)
{
    wait_uart(UDRE0);
    wait_uart(TXC0);
    cli();
    SMCR = (uint8_t)((1u << SM1) | (1u << SE));   /* power-down, sleep enabled (set_sleep_mode trips -Wconversion) */
    for (;;) sleep_cpu();                    /* simavr: "sleeping with interrupts off", exits */
}
