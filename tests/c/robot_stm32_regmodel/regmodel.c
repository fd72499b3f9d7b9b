/*
 * The register model of regmodel.h (STM32F103 as robot_board_stm32f1.c uses it) and the hal
 * functions the board calls (hal_cycles, hal_cpu_hz, hal_uart_putc).
 *
 * Reference: RM0008 (STM32F10x reference manual): RCC 7.3, GPIO 9.2, TIM2 15.4, I2C 26.3 and 26.6,
 * ADC 11.3 and 11.12, IWDG 19.3.  The I2C master is modelled byte by byte: START, address, data
 * bytes of 9 SCL clocks at the configured rate, the ACK of a received byte decided by CR1.ACK at its
 * end (with POS: by CR1.ACK at the end of the byte before it, or of the address: "ACK controls the
 * next byte"), BTF when DR and the shift register are both full, STOP after the current byte; the
 * slave is a register file with an auto-incremented pointer (MPU6050).
 */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "it3_hal.h"
#include "regmodel.h"

void TIM2_IRQHandler(void);
void ADC1_2_IRQHandler(void);

regmodel_t regmodel;

#define M regmodel
#define NEVER UINT64_MAX

/* ---- errors --------------------------------------------------------------------------------- */

static void model_error(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void model_error(const char *fmt, ...)
{
    va_list ap;
    if (M.errors++ != 0u) return;
    va_start(ap, fmt);
    (void)vsnprintf(M.first_error, sizeof M.first_error, fmt, ap);
    va_end(ap);
}

/* ---- clocks --------------------------------------------------------------------------------- */

static uint32_t apb_div(uint32_t code)      /* PPRE1/PPRE2: 0xx /1, 100 /2, 101 /4, 110 /8, 111 /16 */
{
    return code < 4u ? 1u : 1u << (code - 3u);
}

static uint32_t apb1_div(void) { return apb_div((M.rcc.cfgr >> 8) & 7u); }
static uint32_t apb2_div(void) { return apb_div((M.rcc.cfgr >> 11) & 7u); }
static uint32_t adc_div(void) { return 2u * (((M.rcc.cfgr >> 14) & 3u) + 1u); }   /* ADCPRE: /2 /4 /6 /8 */

uint64_t regmodel_us_to_cycles(uint64_t us)
{
    return us * (M.hclk / 1000000u);
}

/* ---- GPIO ------------------------------------------------------------------------------------- */

static const uint8_t tracked_pins[] = {5u, 6u, 7u, 12u, 13u, 14u, 15u};   /* GPIOB pins of the board */

uint32_t regmodel_pin_mode(int port, unsigned pin)
{
    uint32_t cr = pin < 8u ? M.gpio.crl[port] : M.gpio.crh[port];
    return (cr >> (4u * (pin & 7u))) & 0xFu;
}

/* A GPIOB pin as the outside sees it: EN (PB5), SCL (PB6), SDA (PB7) have pull-ups. */
static uint8_t gpiob_level(unsigned pin)
{
    uint32_t mode = regmodel_pin_mode(1, pin);
    int output = (mode & 3u) != 0u, af = output && (mode & 8u) != 0u, od = output && (mode & 4u) != 0u;
    int held_low = pin == 7u && M.i2c.sda_held;
    int pulled_up = pin == 5u || pin == 6u || pin == 7u;
    if (output && !af) {
        int drive = (int)((M.gpio.odr[1] >> pin) & 1u);
        return (uint8_t)(od ? drive && !held_low : drive);
    }
    return (uint8_t)(pulled_up && !held_low);   /* input, or the I2C lines under the peripheral (idle) */
}

static int gpio_is_output(unsigned pin)
{
    uint32_t mode = regmodel_pin_mode(1, pin);
    return (mode & 3u) != 0u && (mode & 8u) == 0u;
}

/* Levels recomputed; edges logged; the I2C lines driven as GPIO clock and free a stuck slave. */
static void gpio_update(void)
{
    unsigned i, again;
    do {
        again = 0u;
        for (i = 0u; i < sizeof tracked_pins; i++) {
            unsigned pin = tracked_pins[i];
            uint8_t level = gpiob_level(pin);
            if (level == M.gpio.level[pin]) continue;
            M.gpio.level[pin] = level;
            if (M.gpio.n_edges < REGMODEL_EDGES) {
                regmodel_edge_t *e = &M.gpio.edges[M.gpio.n_edges++];
                e->t = M.now;
                e->pin = (uint8_t)pin;
                e->level = level;
            } else {
                model_error("pin edge log full");
            }
            if (pin == 6u && level == 0u && gpio_is_output(6u)) {
                M.i2c.gpio_clocks++;
                if (M.i2c.sda_held && M.i2c.release_clocks != 0u && M.i2c.gpio_clocks >= M.i2c.release_clocks) {
                    M.i2c.sda_held = 0u;
                    again = 1u;
                }
            }
            if (pin == 7u && M.gpio.level[6] && gpio_is_output(7u)) {
                if (level) M.i2c.gpio_stops++;
                else M.i2c.gpio_starts++;
            }
        }
    } while (again);
}

/* PA4 (CSN) an output, PA5/PA7 (SCK, MOSI) alternate push-pull outputs, PA6 (MISO) an input, or
 * analog (reset state of the ADC's set-up). */
static int spi_pin_mode_ok(unsigned pin, uint32_t field)
{
    int output = (field & 3u) != 0u;
    if (field == 0u) return 1;
    if (pin == 4u) return output && (field & 0xCu) == 0u;
    if (pin == 6u) return field == 0x4u || field == 0x8u;
    return output && (field & 0xCu) == 0x8u;
}

/* The radio's pins after a GPIO change: CSN (PA4, an input counts as high) and CE (PB0). */
static void spi_pins_update(void)
{
    uint32_t csn_mode = regmodel_pin_mode(0, 4u), ce_mode = regmodel_pin_mode(1, 0u);
    uint8_t csn_high = (uint8_t)(!((csn_mode & 3u) != 0u && (csn_mode & 8u) == 0u) || ((M.gpio.odr[0] >> 4) & 1u));
    uint8_t ce_high = (uint8_t)((ce_mode & 3u) != 0u && (ce_mode & 8u) == 0u && (M.gpio.odr[1] & 1u));
    if (csn_high != M.spi.csn_high) {
        if (csn_high) M.spi.csn_rises++; else M.spi.csn_falls++;
        M.spi.csn_high = csn_high;
    }
    if (ce_high && !M.spi.ce_high) M.spi.ce_rises++;
    M.spi.ce_high = ce_high;
}

/* PB1, the radio's IRQ: low when driven so, else high with the input's pull-up, else 0 (floating). */
static uint32_t radio_irq_level(void)
{
    return !M.spi.irq_low && regmodel_pin_mode(1, 1u) == 0x8u && (M.gpio.odr[1] & 2u) ? 1u : 0u;
}

/* A CR write may change only the board's pins: PA0..PA3 to analog, PA4..PA7 for SPI1, PB0-1, PB5-7
 * and PB12-15. */
static void gpio_cr_write(int port, int high, uint32_t v)
{
    uint32_t *cr = high ? &M.gpio.crh[port] : &M.gpio.crl[port];
    uint32_t changed = *cr ^ v;
    unsigned f;
    for (f = 0u; f < 8u; f++) {
        unsigned pin = f + (high ? 8u : 0u);
        uint32_t field = (v >> (4u * f)) & 0xFu;
        if (((changed >> (4u * f)) & 0xFu) == 0u) continue;
        if (port == 0 ? (high || (pin < 4u && field != 0u) || (pin >= 4u && !spi_pin_mode_ok(pin, field)))
                      : !(pin <= 1u || pin == 5u || pin == 6u || pin == 7u || (pin >= 12u && pin <= 15u)))
            model_error("GPIO%c pin %u set to mode 0x%X: not the board's", port ? 'B' : 'A', pin, (unsigned)field);
    }
    *cr = v;
    if (port == 1) gpio_update();
    spi_pins_update();
}

/* ---- SPI1 ------------------------------------------------------------------------------------------- */

static uint64_t spi_byte_cycles(void)
{
    return 8u * (2u << ((M.spi.cr1 >> 3) & 7u)) * apb2_div();
}

static void spi_begin(uint8_t byte)
{
    if (M.spi.bytes < REGMODEL_SPI_LOG) M.spi.sent[M.spi.bytes] = byte;
    M.spi.bytes++;
    if (M.spi.csn_high) M.spi.bytes_csn_high++;
    M.spi.cr1_at_byte = M.spi.cr1;
    M.spi.answer = M.spi.csn_high ? 0xFFu : (uint8_t)(byte ^ REGMODEL_SPI_ANSWER);
    M.spi.shifting = 1u;
    M.spi.start_t = M.now;
    M.spi.done_t = M.now + spi_byte_cycles();
}

static void spi_dr_write(uint8_t v)
{
    uint32_t cr1 = M.spi.cr1;
    if (!(cr1 & (1u << 6))) {
        model_error("SPI1 DR written with SPE off");
        return;
    }
    if (!(cr1 & (1u << 2)) || (cr1 & (3u << 8)) != (3u << 8))
        model_error("SPI1 not a master with software NSS high (CR1 0x%04X): a mode fault", (unsigned)cr1);
    if (M.spi.stuck || M.spi.buffered) {
        model_error("SPI1 DR written with TXE 0: a byte lost");
        return;
    }
    if (M.spi.shifting) {
        M.spi.buffer = v;
        M.spi.buffered = 1u;
    } else {
        spi_begin(v);
    }
}

static void spi_process(void)
{
    if (!M.spi.shifting || M.spi.stuck || M.now < M.spi.done_t) return;
    M.spi.shifting = 0u;
    M.spi.byte_cycles = M.now - M.spi.start_t;
    if (M.spi.rxne) M.spi.overruns++;
    M.spi.dr = M.spi.answer;
    M.spi.rxne = 1u;
    if (M.spi.buffered) {
        M.spi.buffered = 0u;
        spi_begin(M.spi.buffer);
    }
}

/* ---- TIM2 ------------------------------------------------------------------------------------- */

static int tim2_counting(void)
{
    return (M.tim2.cr1 & 1u) && (M.rcc.apb1enr & 1u);
}

/* CPU cycles a counter tick: (PSC+1) timer clocks; APB1 timers run at 2 x APB1 when it is divided. */
static uint64_t tim2_tick_cycles(void)
{
    uint32_t d = apb1_div();
    return (uint64_t)(M.tim2.psc_active + 1u) * (d == 1u ? 1u : d / 2u);
}

static void tim2_tick(void)
{
    unsigned c;
    if (M.tim2.cnt == M.tim2.arr) {
        M.tim2.cnt = 0u;
        M.tim2.sr |= 1u;                     /* UIF */
        M.tim2.psc_active = M.tim2.psc;
    } else {
        M.tim2.cnt = (M.tim2.cnt + 1u) & 0xFFFFu;
    }
    for (c = 0u; c < 4u; c++)
        if (M.tim2.cnt == M.tim2.ccr[c]) M.tim2.sr |= 1u << (1u + c);
}

static void tim2_process(void)
{
    while (tim2_counting() && M.now >= M.tim2.next_tick) {
        tim2_tick();
        M.tim2.next_tick += tim2_tick_cycles();
    }
}

/* ---- I2C1 --------------------------------------------------------------------------------------- */

enum { EV_NONE, EV_START, EV_ADDR, EV_TX, EV_RX, EV_STOP };

#define I2C_PE    (1u << 0)
#define I2C_START (1u << 8)
#define I2C_STOP  (1u << 9)
#define I2C_ACK   (1u << 10)
#define I2C_POS   (1u << 11)
#define I2C_SWRST (1u << 15)
#define I2C_SB    (1u << 0)
#define I2C_ADDR  (1u << 1)
#define I2C_BTF   (1u << 2)
#define I2C_RXNE  (1u << 6)
#define I2C_TXE   (1u << 7)
#define I2C_AF    (1u << 10)

/* CPU cycles of one SCL period from CCR (fast mode duty 2:1 or 16:9, or standard) at the real APB1. */
uint64_t regmodel_i2c_scl_cycles(void)
{
    uint32_t ccr = M.i2c.ccr & 0xFFFu, units;
    if ((M.i2c.cr2 & 0x3Fu) == 0u || ccr == 0u) return 0u;
    units = (M.i2c.ccr & (1u << 15)) ? ((M.i2c.ccr & (1u << 14)) ? 25u : 3u) : 2u;
    return (uint64_t)units * ccr * apb1_div();
}

static void i2c_event(int ev, uint64_t scl_periods)
{
    M.i2c.ev = ev;
    M.i2c.ev_t = M.now + scl_periods * regmodel_i2c_scl_cycles();
}

static int i2c_busy(void)
{
    return M.i2c.master || M.i2c.ev != EV_NONE || M.i2c.busy_latched || M.i2c.sda_held;
}

/* The slave puts its next register on the bus. */
static void i2c_rx_begin(void)
{
    M.i2c.rx_byte = M.i2c.regs[M.i2c.ptr];
    M.i2c.ptr = (uint8_t)(M.i2c.ptr + 1u);
    M.i2c.rd_sent++;
    i2c_event(EV_RX, 9u);
}

static void i2c_complete(void)
{
    int ev = M.i2c.ev;
    M.i2c.ev = EV_NONE;
    switch (ev) {
    case EV_START:
        M.i2c.cr1 &= ~I2C_START;
        M.i2c.sr1 = (M.i2c.sr1 & ~(I2C_BTF | I2C_TXE | I2C_ADDR)) | I2C_SB;
        M.i2c.master = 1u;
        M.i2c.tra = 0u;
        M.i2c.dr_full = M.i2c.shift_full = 0u;
        M.i2c.starts++;
        break;
    case EV_ADDR:
        if (M.i2c.present && (M.i2c.addr_byte >> 1) == M.i2c.slave_addr) {
            M.i2c.sr1 |= I2C_ADDR;
            M.i2c.tra = (M.i2c.addr_byte & 1u) == 0u;
            if (M.i2c.tra) {
                M.i2c.wr_first = 1u;
                M.i2c.wr_bytes = 0u;
            } else {
                M.i2c.rd_sent = 0u;
                M.i2c.rd_nacked_at = -1;
                M.i2c.ack_pos = (M.i2c.cr1 & I2C_ACK) != 0u;
            }
        } else {
            M.i2c.sr1 |= I2C_AF;
            M.i2c.addr_nacks++;
        }
        break;
    case EV_TX:
        if (M.i2c.nack_data_after != 0u && M.i2c.wr_bytes >= M.i2c.nack_data_after) {
            M.i2c.sr1 |= I2C_AF;
            M.i2c.data_nacks++;
            M.i2c.dr_full = 0u;
            break;
        }
        if (M.i2c.wr_first) {
            M.i2c.ptr = M.i2c.tx_byte;
            M.i2c.wr_first = 0u;
        } else {
            M.i2c.regs[M.i2c.ptr] = M.i2c.tx_byte;
            M.i2c.ptr = (uint8_t)(M.i2c.ptr + 1u);
        }
        M.i2c.wr_bytes++;
        if (M.i2c.dr_full) {
            M.i2c.tx_byte = M.i2c.dr_tx;
            M.i2c.dr_full = 0u;
            M.i2c.sr1 |= I2C_TXE;
            i2c_event(EV_TX, 9u);
        } else {
            M.i2c.sr1 |= I2C_BTF;
        }
        break;
    case EV_RX: {
        uint8_t ack_now = (M.i2c.cr1 & I2C_ACK) != 0u, ack = (M.i2c.cr1 & I2C_POS) ? M.i2c.ack_pos : ack_now;
        M.i2c.ack_pos = ack_now;
        if (!ack && M.i2c.rd_nacked_at < 0) M.i2c.rd_nacked_at = (int)M.i2c.rd_sent - 1;
        if (ack && M.i2c.rd_nacked_at >= 0) M.i2c.rd_acked_after_nack++;
        if ((M.i2c.sr1 & I2C_RXNE) == 0u) {
            M.i2c.dr = M.i2c.rx_byte;
            M.i2c.sr1 |= I2C_RXNE;
            if (ack) i2c_rx_begin();
        } else {
            M.i2c.shift = M.i2c.rx_byte;
            M.i2c.shift_full = 1u;
            M.i2c.shift_acked = ack;
            M.i2c.sr1 |= I2C_BTF;
        }
        break;
    }
    case EV_STOP:
        M.i2c.cr1 &= ~I2C_STOP;
        M.i2c.master = 0u;
        M.i2c.tra = 0u;
        M.i2c.sr1 &= ~(I2C_BTF | I2C_TXE);
        M.i2c.stops++;
        break;
    default:
        break;
    }
}

static int i2c_can_start(void)
{
    uint32_t scl = regmodel_pin_mode(1, 6u), sda = regmodel_pin_mode(1, 7u);
    if (regmodel_i2c_scl_cycles() == 0u) {
        model_error("I2C START with the clock not set up (CR2, CCR)");
        M.i2c.cr1 &= ~I2C_START;
        return 0;
    }
    if ((scl & 0xCu) != 0xCu || (scl & 3u) == 0u || (sda & 0xCu) != 0xCu || (sda & 3u) == 0u) {
        model_error("I2C START with PB6/PB7 not alternate open-drain (0x%X, 0x%X)", (unsigned)scl, (unsigned)sda);
        M.i2c.cr1 &= ~I2C_START;
        return 0;
    }
    return M.i2c.stuck != REGMODEL_STUCK_SB && !M.i2c.sda_held && !M.i2c.busy_latched;
}

/* Bus activity finished by now completed; at a byte boundary a requested STOP or START begins. */
static void i2c_update(void)
{
    for (;;) {
        if (M.i2c.ev != EV_NONE) {
            if (M.now < M.i2c.ev_t) return;
            i2c_complete();
            continue;
        }
        if ((M.i2c.cr1 & I2C_PE) == 0u || (M.i2c.cr1 & I2C_SWRST)) return;
        if (M.i2c.cr1 & I2C_STOP) {
            if (!M.i2c.master) {
                M.i2c.cr1 &= ~I2C_STOP;
                continue;
            }
            i2c_event(EV_STOP, 1u);
            continue;
        }
        if ((M.i2c.cr1 & I2C_START) && i2c_can_start()) {
            i2c_event(EV_START, 1u);
            continue;
        }
        return;
    }
}

static void i2c_reset_state(void)
{
    M.i2c.ev = EV_NONE;
    M.i2c.master = M.i2c.tra = M.i2c.sr1_read = 0u;
    M.i2c.dr_full = M.i2c.shift_full = 0u;
    M.i2c.sr1 = 0u;
}

static void i2c_cr1_write(uint32_t v)
{
    uint32_t old = M.i2c.cr1;
    if (v & I2C_SWRST) {                     /* every register to its reset value */
        i2c_reset_state();
        M.i2c.cr2 = M.i2c.oar1 = M.i2c.oar2 = M.i2c.ccr = M.i2c.dr = 0u;
        M.i2c.trise = 2u;
        M.i2c.cr1 = I2C_SWRST;
        M.i2c.swrst++;
        if (M.i2c.stuck == REGMODEL_STUCK_SB) M.i2c.stuck = REGMODEL_STUCK_NONE;
        if (!M.i2c.sda_held) M.i2c.busy_latched = 0u;
        return;
    }
    if ((v & I2C_PE) == 0u) {                /* disabled: the communication and the flags dropped */
        i2c_reset_state();
        M.i2c.cr1 = v & ~(I2C_START | I2C_STOP);
        return;
    }
    if ((old & I2C_PE) == 0u) {
        uint32_t mhz = M.hclk / apb1_div() / 1000000u;
        if ((M.i2c.cr2 & 0x3Fu) != mhz)
            model_error("I2C enabled with FREQ %u, APB1 is %u MHz", (unsigned)(M.i2c.cr2 & 0x3Fu), (unsigned)mhz);
    }
    M.i2c.cr1 = v;
    i2c_update();
}

static void i2c_dr_write(uint8_t v)
{
    if (M.i2c.sr1 & I2C_SB) {
        if (!M.i2c.sr1_read) model_error("I2C DR written at SB without an SR1 read first");
        M.i2c.sr1 &= ~I2C_SB;
        M.i2c.addr_byte = v;
        i2c_event(EV_ADDR, 9u);
    } else if (M.i2c.master && M.i2c.tra && (M.i2c.sr1 & I2C_ADDR) == 0u) {
        if ((M.i2c.sr1 & I2C_TXE) == 0u) model_error("I2C DR written with TXE clear");
        if (M.i2c.ev == EV_NONE) {
            M.i2c.tx_byte = v;
            M.i2c.sr1 = (M.i2c.sr1 & ~I2C_BTF) | I2C_TXE;
            i2c_event(EV_TX, 9u);
        } else {
            M.i2c.dr_tx = v;
            M.i2c.dr_full = 1u;
            M.i2c.sr1 &= ~I2C_TXE;
        }
    } else {
        model_error("I2C DR written outside a transmission");
    }
    M.i2c.sr1_read = 0u;
}

static void i2c_sr2_read_effect(void)
{
    if (M.i2c.sr1_read && (M.i2c.sr1 & I2C_ADDR)) {   /* SR1 then SR2: ADDR cleared */
        M.i2c.sr1 &= ~I2C_ADDR;
        if (M.i2c.tra) M.i2c.sr1 |= I2C_TXE;
        else i2c_rx_begin();
    }
    M.i2c.sr1_read = 0u;
}

static void i2c_dr_read_effect(void)
{
    M.i2c.sr1_read = 0u;
    if (M.i2c.tra) return;
    if ((M.i2c.sr1 & I2C_RXNE) == 0u) {
        model_error("I2C DR read with RXNE clear");
        return;
    }
    if (M.i2c.shift_full) {                   /* the shift register moves up, the bus goes on */
        M.i2c.dr = M.i2c.shift;
        M.i2c.shift_full = 0u;
        M.i2c.sr1 &= ~I2C_BTF;
        if (M.i2c.shift_acked && M.i2c.master) i2c_rx_begin();
    } else {
        M.i2c.sr1 &= ~I2C_RXNE;
    }
}

void regmodel_i2c_stick(int mode, unsigned release_clocks)
{
    regmodel_sync();
    M.i2c.stuck = mode;
    M.i2c.release_clocks = release_clocks;
    M.i2c.gpio_clocks = 0u;
    if (mode == REGMODEL_STUCK_SDA) {
        M.i2c.sda_held = 1u;
        M.i2c.busy_latched = 1u;
        gpio_update();
    }
}

/* ---- ADC1 ----------------------------------------------------------------------------------------- */

#define ADC_ADON    (1u << 0)
#define ADC_CAL     (1u << 2)
#define ADC_RSTCAL  (1u << 3)
#define ADC_EXTTRIG (1u << 20)
#define ADC_SWSTART (1u << 22)
#define ADC_EOC     (1u << 1)

static uint64_t adc_clock_cycles(void)       /* CPU cycles of one ADC clock */
{
    return (uint64_t)adc_div() * apb2_div();
}

static uint64_t adc_conversion_cycles(uint8_t ch)
{
    static const uint32_t sample_halves[8] = {3u, 15u, 27u, 57u, 83u, 111u, 143u, 479u};   /* 1.5 .. 239.5 */
    uint32_t smp = ch < 10u ? (M.adc.smpr2 >> (3u * ch)) & 7u : (M.adc.smpr1 >> (3u * (ch - 10u))) & 7u;
    return (sample_halves[smp] + 25u) * adc_clock_cycles() / 2u;   /* + 12.5 clocks */
}

static void adc_cr2_write(uint32_t v)
{
    uint32_t old = M.adc.cr2, rising = ~old & v;
    uint64_t stab = regmodel_us_to_cycles(1u);
    if (rising & ADC_ADON) {
        M.adc.on_t = M.now;
        if (M.hclk / apb2_div() / adc_div() > 14000000u) model_error("ADC clock above 14 MHz");
    }
    if ((old & ADC_ADON) && !(v & ADC_ADON)) M.adc.converting = 0u;
    if (rising & ADC_RSTCAL) {
        if (!(v & ADC_ADON)) model_error("ADC RSTCAL with ADON clear");
        M.adc.rstcal_t = M.now + 4u * adc_clock_cycles();
    }
    if (rising & ADC_CAL) {
        uint64_t need = 2u * adc_clock_cycles() > stab ? 2u * adc_clock_cycles() : stab;
        if (!(v & ADC_ADON)) model_error("ADC CAL with ADON clear");
        if (M.now - M.adc.on_t < need) model_error("ADC CAL %llu cycles after ADON, needs %llu",
                                                   (unsigned long long)(M.now - M.adc.on_t), (unsigned long long)need);
        M.adc.cal_t = M.adc.cal_stuck ? NEVER : M.now + 83u * adc_clock_cycles();
    }
    if (rising & ADC_SWSTART) {
        v &= ~ADC_SWSTART;                    /* cleared as the conversion starts */
        if (!(v & ADC_ADON) || !(v & ADC_EXTTRIG) || ((v >> 17) & 7u) != 7u)
            model_error("ADC SWSTART without ADON, EXTTRIG and EXTSEL = SWSTART");
        else if (v & (ADC_CAL | ADC_RSTCAL)) model_error("ADC SWSTART during calibration");
        else if (M.now - M.adc.on_t < stab) model_error("ADC SWSTART within t_STAB of ADON");
        else if (M.adc.converting) model_error("ADC SWSTART during a conversion");
        else {
            M.adc.converting = 1u;
            M.adc.conv_ch = (uint8_t)(M.adc.sqr3 & 0x1Fu);
            M.adc.conv_t = M.now + adc_conversion_cycles(M.adc.conv_ch);
        }
    }
    M.adc.cr2 = v;
}

static void adc_process(void)
{
    if ((M.adc.cr2 & ADC_RSTCAL) && M.now >= M.adc.rstcal_t) {
        M.adc.cr2 &= ~ADC_RSTCAL;
        M.adc.rstcal_done = 1u;
    }
    if ((M.adc.cr2 & ADC_CAL) && M.now >= M.adc.cal_t) {
        M.adc.cr2 &= ~ADC_CAL;
        M.adc.calibrated = M.adc.rstcal_done;
    }
    if (M.adc.converting && M.now >= M.adc.conv_t) {
        uint8_t ch = M.adc.conv_ch;
        uint16_t value = (uint16_t)((M.adc.input[ch & 7u] + 17u * M.adc.conversions[ch & 7u]) & 0xFFFu);
        M.adc.converting = 0u;
        if (M.adc.sr & ADC_EOC) M.adc.overwritten++;
        M.adc.dr = value;
        M.adc.dr_ch = ch;
        M.adc.sr |= ADC_EOC | (1u << 4);    /* EOC, STRT */
        M.adc.conversions[ch & 7u]++;
        M.adc.last_value[ch & 7u] = value;
        if (M.adc.n_seq < REGMODEL_ADC_SEQ) M.adc.seq[M.adc.n_seq] = ch;
        M.adc.n_seq++;
    }
}

/* ---- IWDG ------------------------------------------------------------------------------------------ */

#define LSI_HZ 40000u

static uint64_t iwdg_dec_cycles(void)
{
    return (uint64_t)(M.hclk / LSI_HZ) * (4u << M.iwdg.pr_eff);
}

static void iwdg_process(void)
{
    if (M.iwdg.pvu_until && M.now >= M.iwdg.pvu_until) {
        M.iwdg.pr_eff = M.iwdg.pr;
        M.iwdg.pvu_until = 0u;
    }
    if (M.iwdg.rvu_until && M.now >= M.iwdg.rvu_until) {
        M.iwdg.rlr_eff = M.iwdg.rlr;
        M.iwdg.rvu_until = 0u;
    }
    while (M.iwdg.running && M.now >= M.iwdg.next_dec) {
        if (M.iwdg.counter == 0u) {          /* the MCU resets */
            M.iwdg.reset_at = M.now;
            M.iwdg.running = 0u;
            break;
        }
        M.iwdg.counter--;
        M.iwdg.next_dec += iwdg_dec_cycles();
    }
}

static void iwdg_kr_write(uint32_t v)
{
    switch (v & 0xFFFFu) {
    case 0xCCCCu:
        if (!M.iwdg.running) {
            M.iwdg.running = 1u;
            M.iwdg.counter = M.iwdg.rlr_eff;
            M.iwdg.next_dec = M.now + iwdg_dec_cycles();
        }
        M.iwdg.unlocked = 0u;
        break;
    case 0x5555u:
        M.iwdg.unlocked = 1u;
        break;
    case 0xAAAAu:
        M.iwdg.counter = M.iwdg.rlr_eff;
        M.iwdg.unlocked = 0u;
        break;
    default:
        M.iwdg.unlocked = 0u;
        break;
    }
}

/* ---- the address map ---------------------------------------------------------------------------------- */

static void need_clock(uint32_t enr, uint32_t bit, const char *what, uint32_t addr)
{
    if ((enr & bit) == 0u) model_error("%s register 0x%08X used with its clock off", what, (unsigned)addr);
}

static int gpio_port(uint32_t addr)
{
    if ((addr & ~0x3FFu) == 0x40010800u) return 0;
    if ((addr & ~0x3FFu) == 0x40010C00u) return 1;
    return -1;
}

/* What a read of addr returns (no side effects; see reg_read_effect). */
static uint32_t reg_peek(uint32_t addr)
{
    int port = gpio_port(addr);
    if (port >= 0) {
        need_clock(M.rcc.apb2enr, port ? 1u << 3 : 1u << 2, "GPIO", addr);
        switch (addr & 0x3FFu) {
        case 0x00u: return M.gpio.crl[port];
        case 0x04u: return M.gpio.crh[port];
        case 0x08u: {
            uint32_t idr = 0u;
            unsigned i;
            if (port == 1) {
                for (i = 0u; i < sizeof tracked_pins; i++)
                    idr |= (uint32_t)M.gpio.level[tracked_pins[i]] << tracked_pins[i];
                idr |= (uint32_t)M.spi.ce_high | radio_irq_level() << 1;
            }
            return idr;
        }
        case 0x0Cu: return M.gpio.odr[port];
        case 0x10u: case 0x14u: return 0u;   /* BSRR, BRR: write only */
        default: break;
        }
    } else if (addr >= 0x40000000u && addr < 0x40000400u) {
        need_clock(M.rcc.apb1enr, 1u, "TIM2", addr);
        switch (addr & 0xFFu) {
        case 0x00u: return M.tim2.cr1;
        case 0x0Cu: return M.tim2.dier;
        case 0x10u: return M.tim2.sr;
        case 0x14u: return 0u;
        case 0x18u: return M.tim2.ccmr1;
        case 0x1Cu: return M.tim2.ccmr2;
        case 0x20u: return M.tim2.ccer;
        case 0x24u: return M.tim2.cnt;
        case 0x28u: return M.tim2.psc;
        case 0x2Cu: return M.tim2.arr;
        case 0x34u: case 0x38u: case 0x3Cu: case 0x40u: return M.tim2.ccr[((addr & 0xFFu) - 0x34u) / 4u];
        default: break;
        }
    } else if (addr >= 0x40005400u && addr < 0x40005800u) {
        need_clock(M.rcc.apb1enr, 1u << 21, "I2C1", addr);
        switch (addr & 0xFFu) {
        case 0x00u: return M.i2c.cr1;
        case 0x04u: return M.i2c.cr2;
        case 0x08u: return M.i2c.oar1;
        case 0x0Cu: return M.i2c.oar2;
        case 0x10u: return M.i2c.dr | 0xA500u;   /* reserved bits shown set: a byte written always differs */
        case 0x14u: return M.i2c.sr1;
        case 0x18u: return (M.i2c.master ? 1u : 0u) | (i2c_busy() ? 2u : 0u) | (M.i2c.tra ? 4u : 0u);
        case 0x1Cu: return M.i2c.ccr;
        case 0x20u: return M.i2c.trise;
        default: break;
        }
    } else if (addr >= 0x40013000u && addr < 0x40013400u) {
        need_clock(M.rcc.apb2enr, 1u << 12, "SPI1", addr);
        switch (addr & 0xFFu) {
        case 0x00u: return M.spi.cr1;
        case 0x04u: return M.spi.cr2;
        case 0x08u:
            return (M.spi.rxne ? 1u : 0u) | (!M.spi.stuck && !M.spi.buffered ? 2u : 0u)
                 | (M.spi.shifting ? 0x80u : 0u);
        case 0x0Cu: return M.spi.dr | 0xA500u;   /* reserved bits shown set: a byte written always differs */
        default: break;
        }
    } else if (addr >= 0x40012400u && addr < 0x40012800u) {
        need_clock(M.rcc.apb2enr, 1u << 9, "ADC1", addr);
        switch (addr & 0xFFu) {
        case 0x00u: return M.adc.sr;
        case 0x04u: return M.adc.cr1;
        case 0x08u: return M.adc.cr2;
        case 0x0Cu: return M.adc.smpr1;
        case 0x10u: return M.adc.smpr2;
        case 0x2Cu: return M.adc.sqr1;
        case 0x30u: return M.adc.sqr2;
        case 0x34u: return M.adc.sqr3;
        case 0x4Cu: return M.adc.dr;
        default: break;
        }
    } else {
        switch (addr) {
        case 0x40003000u: return 0u;         /* IWDG_KR: write only */
        case 0x40003004u: return M.iwdg.pr;
        case 0x40003008u: return M.iwdg.rlr;
        case 0x4000300Cu: return (M.iwdg.pvu_until ? 1u : 0u) | (M.iwdg.rvu_until ? 2u : 0u);
        case 0x40021004u: return M.rcc.cfgr;
        case 0x40021018u: return M.rcc.apb2enr;
        case 0x4002101Cu: return M.rcc.apb1enr;
        case 0x40021024u: return M.rcc.csr;
        case 0xE000E100u: return M.nvic_iser0;
        case 0xE000E180u: return M.nvic_iser0;
        case 0xE000E280u: return 0u;
        default: break;
        }
    }
    model_error("read of unexpected register 0x%08X", (unsigned)addr);
    return 0u;
}

/* The side effects of a read (the access's cell left unchanged). */
static void reg_read_effect(uint32_t addr)
{
    switch (addr) {
    case 0x40005414u: M.i2c.sr1_read = 1u; break;
    case 0x40005418u: i2c_sr2_read_effect(); break;
    case 0x40005410u: i2c_dr_read_effect(); break;
    case 0x4001300Cu: M.spi.rxne = 0u; break;
    case 0x4001244Cu:
        if (M.adc.sr & ADC_EOC) {
            M.adc.serviced[M.adc.dr_ch & 7u]++;
            M.adc.sr &= ~ADC_EOC;
        }
        break;
    default: break;
    }
}

static int has_read_effect(uint32_t addr)
{
    return addr == 0x40005414u || addr == 0x40005418u || addr == 0x40005410u || addr == 0x4001244Cu
        || addr == 0x4001300Cu;
}

static void enable_write(uint32_t *enr, uint32_t v, const char *name)
{
    if (*enr & ~v) model_error("RCC %s: clock bits 0x%08X cleared", name, (unsigned)(*enr & ~v));
    *enr = v;
}

static void reg_write(uint32_t addr, uint32_t v)
{
    int port = gpio_port(addr);
    if (port >= 0) {
        switch (addr & 0x3FFu) {
        case 0x00u: gpio_cr_write(port, 0, v); return;
        case 0x04u: gpio_cr_write(port, 1, v); return;
        case 0x0Cu: M.gpio.odr[port] = v & 0xFFFFu; break;
        case 0x10u: M.gpio.odr[port] = (M.gpio.odr[port] & ~(v >> 16)) | (v & 0xFFFFu); break;
        case 0x14u: M.gpio.odr[port] &= ~(v & 0xFFFFu); break;
        default: model_error("write of GPIO register 0x%08X", (unsigned)addr); return;
        }
        if (port == 1) gpio_update();
        spi_pins_update();
        return;
    }
    if (addr >= 0x40000000u && addr < 0x40000400u) {
        switch (addr & 0xFFu) {
        case 0x00u:
            if (!(M.tim2.cr1 & 1u) && (v & 1u)) M.tim2.next_tick = M.now + tim2_tick_cycles();
            M.tim2.cr1 = v;
            return;
        case 0x0Cu: M.tim2.dier = v; return;
        case 0x10u: M.tim2.sr &= v; return;   /* rc_w0 */
        case 0x14u:
            if (v & 1u) {                    /* UG */
                M.tim2.cnt = 0u;
                M.tim2.psc_active = M.tim2.psc;
                M.tim2.sr |= 1u;
                M.tim2.next_tick = M.now + tim2_tick_cycles();
            }
            return;
        case 0x18u: M.tim2.ccmr1 = v; return;
        case 0x1Cu: M.tim2.ccmr2 = v; return;
        case 0x20u: M.tim2.ccer = v; return;
        case 0x24u: M.tim2.cnt = v & 0xFFFFu; return;
        case 0x28u: M.tim2.psc = v & 0xFFFFu; return;
        case 0x2Cu: M.tim2.arr = v & 0xFFFFu; return;
        case 0x34u: case 0x38u: case 0x3Cu: case 0x40u:
            M.tim2.ccr[((addr & 0xFFu) - 0x34u) / 4u] = v & 0xFFFFu;
            return;
        default: break;
        }
    } else if (addr >= 0x40005400u && addr < 0x40005800u) {
        switch (addr & 0xFFu) {
        case 0x00u: i2c_cr1_write(v); return;
        case 0x04u: M.i2c.cr2 = v; return;
        case 0x08u: M.i2c.oar1 = v; return;
        case 0x0Cu: M.i2c.oar2 = v; return;
        case 0x10u: i2c_dr_write((uint8_t)v); i2c_update(); return;
        case 0x14u: M.i2c.sr1 &= v | 0xFFu; return;   /* error flags: rc_w0 */
        case 0x1Cu: case 0x20u:
            if (M.i2c.cr1 & I2C_PE) model_error("I2C CCR/TRISE written with PE set");
            if ((addr & 0xFFu) == 0x1Cu) M.i2c.ccr = v;
            else M.i2c.trise = v;
            return;
        default: break;
        }
    } else if (addr >= 0x40013000u && addr < 0x40013400u) {
        switch (addr & 0xFFu) {
        case 0x00u: M.spi.cr1 = v & 0xFFFFu; return;
        case 0x04u: M.spi.cr2 = v & 0xFFu; return;
        case 0x0Cu: spi_dr_write((uint8_t)v); return;
        default: break;
        }
    } else if (addr >= 0x40012400u && addr < 0x40012800u) {
        switch (addr & 0xFFu) {
        case 0x00u: M.adc.sr &= v; return;
        case 0x04u: M.adc.cr1 = v; return;
        case 0x08u: adc_cr2_write(v); return;
        case 0x0Cu: M.adc.smpr1 = v; return;
        case 0x10u: M.adc.smpr2 = v; return;
        case 0x2Cu: M.adc.sqr1 = v; return;
        case 0x30u: M.adc.sqr2 = v; return;
        case 0x34u: M.adc.sqr3 = v; return;
        default: break;
        }
    } else {
        switch (addr) {
        case 0x40003000u: iwdg_kr_write(v); return;
        case 0x40003004u: case 0x40003008u:
            if (!M.iwdg.unlocked) {
                M.iwdg.ignored_writes++;
                return;
            }
            if (addr == 0x40003004u) {
                M.iwdg.pr = v & 7u;
                M.iwdg.pvu_until = M.now + 5u * (M.hclk / LSI_HZ);
            } else {
                M.iwdg.rlr = v & 0xFFFu;
                M.iwdg.rvu_until = M.now + 5u * (M.hclk / LSI_HZ);
            }
            return;
        case 0x40021004u:
            if ((M.rcc.cfgr ^ v) & ~(3u << 14)) model_error("RCC_CFGR: bits other than ADCPRE changed");
            M.rcc.cfgr = v;
            return;
        case 0x40021018u: enable_write(&M.rcc.apb2enr, v, "APB2ENR"); return;
        case 0x4002101Cu: enable_write(&M.rcc.apb1enr, v, "APB1ENR"); return;
        case 0x40021024u:
            if (v & (1u << 24)) M.rcc.csr &= 0x00FFFFFFu;   /* RMVF: the reset flags cleared */
            M.rcc.csr = (M.rcc.csr & ~1u) | (v & 1u);
            return;
        case 0xE000E100u: M.nvic_iser0 |= v; return;
        case 0xE000E180u: M.nvic_iser0 &= ~v; return;
        case 0xE000E280u: return;            /* ICPR: the model pends nothing (lines are levels) */
        default: break;
        }
    }
    model_error("write of unexpected register 0x%08X = 0x%08X", (unsigned)addr, (unsigned)v);
}

/* ---- accesses, time, interrupts ----------------------------------------------------------------------- */

#define SLOTS 64u

typedef struct {
    uint32_t addr, shown;
    volatile uint32_t cell;
    uint8_t live, judged;
} slot_t;

static slot_t s_slot[SLOTS];
static unsigned s_next;

void regmodel_sync(void)
{
    unsigned i;
    for (i = 0u; i < SLOTS; i++) {
        slot_t *s = &s_slot[(s_next + i) % SLOTS];   /* oldest first */
        if (!s->live) continue;
        if (s->cell != s->shown) {
            uint32_t v = s->cell;
            if (s->judged && has_read_effect(s->addr))
                model_error("register 0x%08X written after being read in one expression", (unsigned)s->addr);
            s->shown = v;
            s->judged = 1u;
            reg_write(s->addr, v);
        } else if (!s->judged) {
            s->judged = 1u;
            reg_read_effect(s->addr);
        }
    }
}

static uint64_t next_event(void)
{
    uint64_t t = NEVER;
    if (tim2_counting() && M.tim2.next_tick < t) t = M.tim2.next_tick;
    if (M.i2c.ev != EV_NONE && M.i2c.ev_t < t) t = M.i2c.ev_t;
    if ((M.adc.cr2 & ADC_RSTCAL) && M.adc.rstcal_t < t) t = M.adc.rstcal_t;
    if ((M.adc.cr2 & ADC_CAL) && M.adc.cal_t < t) t = M.adc.cal_t;
    if (M.adc.converting && M.adc.conv_t < t) t = M.adc.conv_t;
    if (M.iwdg.running && M.iwdg.next_dec < t) t = M.iwdg.next_dec;
    if (M.iwdg.pvu_until && M.iwdg.pvu_until < t) t = M.iwdg.pvu_until;
    if (M.iwdg.rvu_until && M.iwdg.rvu_until < t) t = M.iwdg.rvu_until;
    if (M.spi.shifting && !M.spi.stuck && M.spi.done_t < t) t = M.spi.done_t;
    return t;
}

static void advance(uint64_t cycles);

static int tim2_irq(void)
{
    return (M.nvic_iser0 & (1u << 28)) && (M.tim2.sr & M.tim2.dier & 0x5Fu);
}

static int adc_irq(void)
{
    return (M.nvic_iser0 & (1u << 18)) && (M.adc.sr & ADC_EOC) && (M.adc.cr1 & (1u << 5));
}

static void run_isr(void (*isr)(void))
{
    M.isr_depth++;
    advance(12u);                            /* exception entry */
    isr();
    regmodel_sync();
    advance(12u);                            /* exit */
    M.isr_depth--;
}

/* Pending, enabled interrupts run when the main loop is not masking them (TIM2 first). */
static void dispatch(void)
{
    unsigned n;
    if (M.isr_depth || M.primask) return;
    for (n = 0u; n < 1000u; n++) {
        if (tim2_irq()) {
            M.tim2.isr_calls++;
            run_isr(TIM2_IRQHandler);
        } else if (adc_irq()) {
            M.adc.isr_calls++;
            run_isr(ADC1_2_IRQHandler);
        } else {
            return;
        }
    }
    model_error("interrupt storm: an ISR leaves its flag set");
    M.nvic_iser0 = 0u;
}

static void advance(uint64_t cycles)
{
    uint64_t target = M.now + cycles;
    while (M.now < target) {
        uint64_t t = next_event();
        if (t > M.now) M.now = t < target ? t : target;
        tim2_process();
        i2c_update();
        adc_process();
        iwdg_process();
        spi_process();
        dispatch();
    }
}

volatile uint32_t *regmodel_access(uint32_t addr)
{
    slot_t *s;
    regmodel_sync();
    advance(REGMODEL_ACCESS_CYCLES);
    regmodel_sync();
    s = &s_slot[s_next];
    s_next = (s_next + 1u) % SLOTS;
    s->addr = addr;
    s->shown = reg_peek(addr);
    s->cell = s->shown;
    s->live = 1u;
    s->judged = 0u;
    return &s->cell;
}

uint32_t robot_irq_save(void)
{
    uint32_t old = M.primask;
    regmodel_sync();
    M.primask = 1u;
    return old;
}

void robot_irq_restore(uint32_t primask)
{
    regmodel_sync();
    M.primask = primask;
    dispatch();
}

void regmodel_run_us(uint32_t us)
{
    regmodel_sync();
    advance(regmodel_us_to_cycles(us));
}

void regmodel_run_cycles(uint64_t cycles)
{
    regmodel_sync();
    advance(cycles);
}

void regmodel_reset(uint32_t hclk, uint32_t cfgr, uint32_t csr)
{
    unsigned i;
    memset(&M, 0, sizeof M);
    memset(s_slot, 0, sizeof s_slot);
    s_next = 0u;
    M.hclk = hclk;
    M.rcc.cfgr = cfgr;
    M.rcc.csr = csr;
    M.rcc.apb2enr = (1u << 14) | (1u << 2) | 1u;   /* hal_init: USART1, GPIOA, AFIO */
    for (i = 0u; i < 2u; i++) M.gpio.crl[i] = M.gpio.crh[i] = 0x44444444u;   /* floating inputs */
    M.gpio.crh[0] = 0x444444B4u;             /* hal_init: PA9 USART1 TX, PA10 RX */
    M.tim2.arr = 0xFFFFu;
    M.i2c.present = 1u;
    M.i2c.slave_addr = 0x68u;
    for (i = 0u; i < 256u; i++) M.i2c.regs[i] = (uint8_t)(i * 37u + 11u);
    M.i2c.regs[0x75] = 0x68u;                /* WHO_AM_I */
    M.i2c.trise = 2u;
    M.i2c.rd_nacked_at = -1;
    M.iwdg.rlr = M.iwdg.rlr_eff = 0xFFFu;
    for (i = 0u; i < 8u; i++) M.adc.input[i] = (uint16_t)(500u + 400u * i);
    for (i = 0u; i < 16u; i++) M.gpio.level[i] = 0u;
    for (i = 0u; i < sizeof tracked_pins; i++) M.gpio.level[tracked_pins[i]] = gpiob_level(tracked_pins[i]);
    M.spi.csn_high = 1u;                     /* PA4 a floating input */
}

/* ---- the hal functions the board calls ------------------------------------------------------------------- */

uint32_t hal_cycles(void)
{
    regmodel_sync();
    advance(2u);
    return (uint32_t)M.now;
}

uint32_t hal_cpu_hz(void)
{
    return M.hclk;
}

void hal_uart_putc(uint8_t c)
{
    regmodel_sync();
    advance(regmodel_us_to_cycles(10u));     /* one byte at 1 Mbaud */
    if (M.n_uart < REGMODEL_UART) M.uart[M.n_uart] = c;
    M.n_uart++;
}
