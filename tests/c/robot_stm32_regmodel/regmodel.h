/*
 * A register model of the STM32F103 parts robot_board_stm32f1.c drives, for host unit tests:
 * RCC (clock enables, CFGR, CSR), GPIOA/GPIOB (modes, ODR/BSRR/BRR, IDR, a log of pin edges),
 * TIM2 (prescaler, counter, compares -> TIM2_IRQHandler), I2C1 with an MPU6050-like slave (SR1/SR2
 * flag sequences timed at the configured SCL rate), ADC1 (calibration, conversions -> EOC ->
 * ADC1_2_IRQHandler), IWDG, NVIC ISER/ICER/ICPR, SPI1 master with a radio on CSN (PA4) that answers
 * each byte with it XOR REGMODEL_SPI_ANSWER (0xFF with CSN high), CE (PB0) and the radio's IRQ (PB1:
 * low when the test says, else its pull-up; a floating input reads 0), and the hal functions the
 * board calls.
 *
 * Time is CPU cycles at hclk; each register access costs REGMODEL_ACCESS_CYCLES, so the board's
 * busy waits move time on.  Interrupts run between main-loop register accesses when enabled
 * (NVIC) and not masked (PRIMASK), to completion (no nesting).  Anything the model does not expect
 * (an unknown address, a peripheral used with its clock off, a clock bit cleared, an I2C sequence
 * out of order...) counts in regmodel.errors; regmodel.first_error says what.
 */
#ifndef REGMODEL_H
#define REGMODEL_H

#include <stdint.h>

#include "robot_regmodel.h"

#define REGMODEL_ACCESS_CYCLES 6u
#define REGMODEL_EDGES         32768u
#define REGMODEL_UART          1024u
#define REGMODEL_ADC_SEQ       64u
#define REGMODEL_SPI_LOG       256u
#define REGMODEL_SPI_ANSWER    0x5Au

/* CFGR of hal_init at 72 MHz from an 8 MHz crystal (PLL x9, APB1 /2), and on the HSI fallback. */
#define REGMODEL_CFGR_72MHZ    ((7u << 18) | (1u << 16) | (4u << 8) | (2u << 2) | 2u)
#define REGMODEL_CFGR_HSI      0u

enum { REGMODEL_STUCK_NONE, REGMODEL_STUCK_SB, REGMODEL_STUCK_SDA };

typedef struct {
    uint64_t t;               /* cycles */
    uint8_t pin;              /* GPIOB pin */
    uint8_t level;
} regmodel_edge_t;

typedef struct {
    uint64_t now;             /* CPU cycles since regmodel_reset */
    uint32_t hclk;
    unsigned errors;
    char first_error[200];
    uint32_t primask;
    int isr_depth;

    struct { uint32_t cfgr, apb2enr, apb1enr, csr; } rcc;
    uint32_t nvic_iser0;

    struct {
        uint32_t crl[2], crh[2], odr[2];      /* [0] GPIOA, [1] GPIOB */
        uint8_t level[16];                    /* GPIOB pins as the outside sees them */
        regmodel_edge_t edges[REGMODEL_EDGES];
        unsigned n_edges;
    } gpio;

    struct {
        uint32_t cr1, dier, sr, ccmr1, ccmr2, ccer, cnt, psc, psc_active, arr, ccr[4];
        uint64_t next_tick;
        unsigned isr_calls;
    } tim2;

    struct {
        /* the slave (set by the test) */
        uint8_t present, slave_addr;
        uint8_t regs[256];
        uint8_t ptr;                          /* the slave's register pointer */
        unsigned nack_data_after;             /* 0: never; else NACK the byte after this many of a write */
        int stuck;                            /* REGMODEL_STUCK_* */
        unsigned release_clocks;              /* STUCK_SDA: SDA let go after this many SCL clocks, 0 never */
        /* the peripheral */
        uint32_t cr1, cr2, oar1, oar2, dr, sr1, ccr, trise;
        uint8_t master, tra, sr1_read, busy_latched, sda_held;
        int ev;                               /* bus activity under way, ends at ev_t */
        uint64_t ev_t;
        uint8_t tx_byte, rx_byte, dr_full, dr_tx, shift, shift_full, shift_acked;
        uint8_t ack_pos;                      /* CR1.ACK at the end of the last byte (or address): POS's ACK */
        uint8_t addr_byte, wr_first;
        /* what happened (for the checks) */
        unsigned starts, stops, addr_nacks, data_nacks, swrst;
        unsigned wr_bytes;                    /* bytes the slave took in the last write (register number too) */
        unsigned rd_sent;                     /* bytes the slave sent in the last read phase */
        int rd_nacked_at;                     /* index of the first NACKed byte of it, -1 none */
        unsigned rd_acked_after_nack;         /* bytes ACKed after a NACK (never right) */
        unsigned gpio_clocks, gpio_starts, gpio_stops;
    } i2c;

    struct {
        uint32_t sr, cr1, cr2, smpr1, smpr2, sqr1, sqr2, sqr3, dr;
        uint8_t dr_ch, converting, conv_ch, cal_stuck, calibrated, rstcal_done;
        uint64_t on_t, conv_t, cal_t, rstcal_t;
        uint16_t input[8];                    /* base value of each input; conversions add 17 each */
        unsigned conversions[8], serviced[8], overwritten;
        uint16_t last_value[8];
        uint8_t seq[REGMODEL_ADC_SEQ];        /* the channels converted, in order (first ones) */
        unsigned n_seq;
        unsigned isr_calls;
    } adc;

    struct {
        uint8_t running, unlocked;
        uint32_t pr, rlr, pr_eff, rlr_eff, counter;
        uint64_t pvu_until, rvu_until, next_dec, reset_at;   /* reset_at: 0 none */
        unsigned ignored_writes;
    } iwdg;

    struct {
        uint32_t cr1, cr2;
        uint8_t stuck;                        /* 1: TXE never set, no byte completes */
        uint8_t irq_low;                      /* 1: the radio drives IRQ (PB1) low */
        uint8_t dr, rxne, shifting, buffered, buffer, answer;
        uint64_t start_t, done_t;
        /* what happened */
        uint8_t sent[REGMODEL_SPI_LOG];
        unsigned bytes, bytes_csn_high, overruns;
        unsigned csn_falls, csn_rises, ce_rises;
        uint8_t csn_high, ce_high;
        uint32_t cr1_at_byte;                 /* CR1 when the last byte started */
        uint64_t byte_cycles;                 /* CPU cycles of the last byte */
    } spi;

    uint8_t uart[REGMODEL_UART];
    unsigned n_uart;
} regmodel_t;

extern regmodel_t regmodel;

/* The parts as hal_init leaves them: core hclk, RCC_CFGR cfgr, reset flags csr; USART1 on. */
void regmodel_reset(uint32_t hclk, uint32_t cfgr, uint32_t csr);
/* The main loop idles for us microseconds (interrupts run). */
void regmodel_run_us(uint32_t us);
/* The same for a number of CPU cycles (a command placed to the cycle). */
void regmodel_run_cycles(uint64_t cycles);
/* Pending writes and read effects of the board's last access applied (every model call does it). */
void regmodel_sync(void);
uint64_t regmodel_us_to_cycles(uint64_t us);
/* 4-bit CRL/CRH field of a pin: port 0 GPIOA, 1 GPIOB. */
uint32_t regmodel_pin_mode(int port, unsigned pin);
/* CPU cycles of one SCL period as I2C1 is set up (0: not set up). */
uint64_t regmodel_i2c_scl_cycles(void);
/* Make the I2C bus stuck: REGMODEL_STUCK_SB (START ignored until SWRST) or REGMODEL_STUCK_SDA (the
 * slave holds SDA low, BUSY set, until release_clocks SCL clocks on the pins, 0: never, and then a
 * SWRST); gpio_clocks restarts at 0. */
void regmodel_i2c_stick(int mode, unsigned release_clocks);

#endif /* REGMODEL_H */
