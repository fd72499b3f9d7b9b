/*
 * A register model of the ATmega328P parts the robot board layer drives, for host tests of
 * firmware/apps/patrol_robot/boards/atmega328p/robot_board_atmega328p.c compiled unchanged
 * against the stand-in headers beside this file (avr/io.h, avr/interrupt.h, avr/wdt.h,
 * util/twi.h).
 *
 * Time is the model's clock in CPU cycles (= Timer1 ticks at clk/1): every register access
 * of the code under test takes one, regmodel_run lets the main loop idle.  Interrupts are
 * taken between accesses, by priority (vector number), when pending, enabled and SREG.I set.
 *
 * Modelled:
 *   Timer1    TCNT1 from the clock, the compare flags and interrupts, TEMP (the byte shared by
 *             the 16-bit registers: the high byte latched by a TCNT1L read, set by a 16-bit
 *             compare write, read and written as TCNT1H), TOV1 (never cleared: no overflow
 *             interrupt, that is hal_atmega328p.c's)
 *   pins      PORTD/DDRD STEP and DIR edges of both channels, PB0 (EN, active low, pulled up)
 *   TWI       master operations at the SCL rate of TWBR/TWPS, one MPU6050-like slave, a
 *             stuck bus (nothing completes), a lost arbitration, a bus error
 *   ADC       single conversions (13 ADC clocks, 25 the first after ADEN) at the ADPS prescaler
 *   USART0    UDR0 into the transmit buffer and shift register (a byte per 160 cycles: 1 Mbaud)
 *   watchdog  the avr-libc sequences, and the rule that WDE stays on while MCUSR.WDRF is set
 *   SPI       master bytes at the SPR/SPI2X rate, a radio on CSN (PB2) answering each byte sent
 *             with it XOR REGMODEL_SPI_ANSWER (0xFF with CSN high: nobody drives MISO), a stuck
 *             SPI (SPIF never set), CE (PB1), the radio's IRQ on PD4 (a floating input reads 0)
 *
 * How the model sees a write: registers the board only writes (UDR0, ADCSRA) take every
 * access as a write; a 16-bit access to OCR1A/B counts as a write (TEMP).  TWCR and TIFR1
 * are read and written: the model keeps a reserved bit (REGMODEL_TWCR_MARK, bit 1 of TWCR;
 * REGMODEL_TIFR1_MARK, bit 7 of TIFR1) set in what it stores, so a whole-register write by
 * the code (which never sets that bit) shows as the bit gone.  A read-modify-write of TWCR
 * is not seen (it is wrong on hardware too: it clears TWINT); one of TIFR1 that changes the
 * value shown is an error (it clears every flag set), one that does not is taken as a read.
 * SPDR is read and written: an access that changed
 * the value shown is a write; one that did not is a read while a received byte waits (SPIF set
 * since the last SPDR access), else a write of the value shown.  Misuse the model notices (a UDR0 write with UDRE0 clear, a TWI step in a state
 * where it means nothing, an interrupt storm, ...) is kept as regmodel_error().
 */
#ifndef REGMODEL_H
#define REGMODEL_H

#include <stdint.h>

#define REGMODEL_TWCR_MARK 0x02u
#define REGMODEL_TIFR1_MARK 0x80u
#define REGMODEL_LOG 4096u              /* entries kept of each log */
#define REGMODEL_UART_TICKS 160u        /* cycles per byte: 10 bits at 1 Mbaud, 16 MHz */

#define REGMODEL_CLOCK_LIMIT 100000000u  /* cycles (6 s) a test may take: beyond, regmodel_hung() */

void regmodel_reset(void);              /* registers at their reset values, the model idle, clock 0 */
void regmodel_hung(void);               /* the test driver's: report the hang, do not return */
uint32_t regmodel_now(void);
void regmodel_run(uint32_t ticks);      /* the main loop idles `ticks` cycles, interrupts are taken */
void regmodel_sync(void);               /* take in the code's last access (its write, its pin edges) */
uint8_t regmodel_peek(uint8_t addr);    /* a register as stored, without an access (after a sync) */
uint16_t regmodel_peek16(uint8_t addr);
void regmodel_poke(uint8_t addr, uint8_t value);   /* set a register without an access (reset flags...) */
const char *regmodel_error(void);       /* the first misuse seen, or 0 */

/* ---- step pins ---- */
typedef struct {
    uint32_t pulses;                    /* rising STEP edges */
    uint32_t last_rise;
    uint32_t min_width, max_width;      /* STEP high, cycles */
    uint32_t min_dir_setup;             /* DIR unchanged before a rise, cycles */
    uint32_t dir_changes;               /* DIR edges */
    uint32_t dir_while_high;            /* DIR edges while STEP was high */
    uint32_t last_dir_change;
    uint8_t step_level, dir_level;
    uint32_t n;                         /* entries in the logs below (<= REGMODEL_LOG) */
    uint32_t rise[REGMODEL_LOG];        /* time of each rise */
    uint8_t dir_high[REGMODEL_LOG];     /* DIR at that rise */
    uint8_t enabled[REGMODEL_LOG];      /* EN driven low at that rise */
} regmodel_steps_t;

typedef struct {
    regmodel_steps_t ch[2];             /* 0: STEP PD2 / DIR PD5, 1: STEP PD3 / DIR PD6 */
    uint8_t en_low;                     /* PB0 driven low now (drivers enabled) */
    uint32_t en_low_edges;              /* times PB0 went from high (or floating: pulled up) to low */
    uint32_t compa_isr, compb_isr;
} regmodel_pins_t;

regmodel_pins_t *regmodel_pins(void);

/* ---- TWI ---- */
typedef struct {
    uint8_t address;                    /* the slave's 7-bit address (0x68); others NACK */
    uint8_t regs[256];                  /* its registers, the pointer auto-incremented */
    uint8_t stuck;                      /* 1: SCL held low, no operation completes */
    uint8_t lose_arbitration;           /* 1: the next address phase loses arbitration (once) */
    uint8_t bus_error;                  /* 1: the next operation ends in a bus error (once) */
    uint8_t repeats;                    /* 1: a broken TWI, every step ends in the START status */
    uint32_t starts, repeated_starts, stops, releases;   /* releases: TWEN written 0 while on */
    uint32_t addr_acks, addr_nacks, written, read_acked, read_nacked;
    uint32_t isr_calls;
    uint32_t bit_ticks;                 /* SCL period of the last operation, cycles */
    uint8_t owner;                      /* the master holds the bus (START sent, no STOP yet) */
} regmodel_twi_t;

regmodel_twi_t *regmodel_twi(void);

/* ---- ADC ---- */
typedef struct {
    uint16_t value[8];                  /* what input k converts to (then + 1 each conversion of it) */
    uint32_t n;                         /* conversions done (log entries: the first REGMODEL_LOG) */
    uint8_t channel[REGMODEL_LOG];
    uint8_t admux[REGMODEL_LOG];        /* ADMUX at the conversion's start */
    uint8_t adcsra[REGMODEL_LOG];       /* ADCSRA written to start it */
    uint16_t result[REGMODEL_LOG];
    uint32_t took[REGMODEL_LOG];        /* cycles from start to result */
    uint32_t isr_calls;
} regmodel_adc_t;

regmodel_adc_t *regmodel_adc(void);

/* ---- USART0 transmitter ---- */
typedef struct {
    uint32_t n;                         /* bytes sent out of the shift register */
    uint8_t sent[REGMODEL_LOG];
    uint32_t isr_calls;
} regmodel_uart_t;

regmodel_uart_t *regmodel_uart(void);

/* ---- watchdog ---- */
typedef struct {
    uint8_t on;                         /* system-reset mode running */
    uint32_t enables, disables, kicks;
} regmodel_wdt_t;

regmodel_wdt_t *regmodel_wdt(void);

/* ---- SPI master and the radio's pins ---- */
#define REGMODEL_SPI_ANSWER 0x5Au

typedef struct {
    uint8_t stuck;                      /* 1: a byte never completes (SPIF never set) */
    uint8_t irq_low;                    /* 1: the radio drives its IRQ (PD4) low */
    uint32_t bytes;                     /* bytes started (log: the first REGMODEL_LOG) */
    uint8_t sent[REGMODEL_LOG];
    uint32_t bytes_csn_high;            /* bytes started while CSN was high (no radio selected) */
    uint32_t csn_falls, csn_rises;      /* CSN edges (an input counts as high: the radio's pull-up) */
    uint8_t csn_high, ce_high;          /* the levels now */
    uint32_t ce_rises;
    uint8_t spcr;                       /* SPCR at the last byte's start */
    uint32_t byte_ticks;                /* cycles of the last byte */
} regmodel_spi_t;

regmodel_spi_t *regmodel_spi(void);

#endif /* REGMODEL_H */
