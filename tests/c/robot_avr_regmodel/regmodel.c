/*
 * The register model (regmodel.h has what it models and how it sees writes).
 */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define REGMODEL_ADDRESSES              /* a register's name is its address: no accesses here */
#include "regmodel.h"
#include <avr/io.h>
#include <util/twi.h>

#define BIT(n) ((uint8_t)(1u << (n)))
#define SREG_I 0x80u
#define NEVER 0xFFFFFFFFu
#define STORM 100                       /* interrupts in a row with no access of the main loop */

/* The interrupt handlers of robot_board_atmega328p.c, by priority (vector number). */
void TIMER1_COMPA_vect(void);
void TIMER1_COMPB_vect(void);
void USART_UDRE_vect(void);
void ADC_vect(void);
void TWI_vect(void);

static uint8_t mem[256];                /* the register file, by data-space address */
static uint16_t wide;                   /* what a 16-bit access reads and writes */
static struct { uint8_t pending, addr, width; } last;   /* the access not taken in yet */
static uint32_t now;
static uint8_t in_isr;
static char error[200];

static uint8_t tifr;                    /* Timer1's flags */
static regmodel_pins_t pins;

enum { TWI_NONE, TWI_START, TWI_STOP, TWI_ADDRESS, TWI_WRITE, TWI_READ };
static struct {
    regmodel_twi_t pub;
    uint8_t enabled, twint, control;    /* control: TWEA TWSTA TWSTO TWEN TWIE as last written */
    uint8_t status;
    uint8_t op, byte, ack;              /* the operation in flight, its byte, TWEA at its start */
    uint32_t done_at;
    uint8_t pointer_next;               /* the next byte written is the register pointer */
    uint8_t pointer;
} twi;

static struct {
    regmodel_adc_t pub;
    uint8_t on, converting, flag, control, channel, admux, adcsra;
    uint32_t started, done_at;
    uint32_t count[8];
} adc;

static struct {
    regmodel_uart_t pub;
    uint8_t udre, shifting, shift, buffer;
    uint32_t done_at;
} uart;

static regmodel_wdt_t wdt;

static struct {
    regmodel_spi_t pub;
    uint8_t spif, shifting, byte, shown, unread;
    uint32_t started, done_at;
} spi;

static void settle(void);

static void fail(const char *fmt, ...)
{
    va_list ap;
    if (error[0]) return;
    va_start(ap, fmt);
    vsnprintf(error, sizeof error, fmt, ap);
    va_end(ap);
}

const char *regmodel_error(void) { return error[0] ? error : 0; }
uint32_t regmodel_now(void) { return now; }
uint8_t regmodel_peek(uint8_t addr) { settle(); return mem[addr]; }
static uint16_t mem16(uint8_t addr) { return (uint16_t)(mem[addr] | (mem[(uint8_t)(addr + 1u)] << 8)); }
uint16_t regmodel_peek16(uint8_t addr) { settle(); return mem16(addr); }
void regmodel_poke(uint8_t addr, uint8_t value) { mem[addr] = value; }
regmodel_pins_t *regmodel_pins(void) { return &pins; }
regmodel_twi_t *regmodel_twi(void) { return &twi.pub; }
regmodel_adc_t *regmodel_adc(void) { return &adc.pub; }
regmodel_uart_t *regmodel_uart(void) { return &uart.pub; }
regmodel_wdt_t *regmodel_wdt(void) { return &wdt; }
regmodel_spi_t *regmodel_spi(void) { return &spi.pub; }

/* ---- pins ---- */

static void sample_channel(regmodel_steps_t *c, uint8_t step, uint8_t dir)
{
    if (dir != c->dir_level) {
        c->dir_changes++;
        if (c->step_level) c->dir_while_high++;
        c->last_dir_change = now;
        c->dir_level = dir;
    }
    if (step && !c->step_level) {
        uint32_t setup = now - c->last_dir_change;
        if (setup < c->min_dir_setup) c->min_dir_setup = setup;
        if (c->n < REGMODEL_LOG) {
            c->rise[c->n] = now;
            c->dir_high[c->n] = dir;
            c->enabled[c->n] = pins.en_low;
            c->n++;
        }
        c->pulses++;
        c->last_rise = now;
    } else if (!step && c->step_level) {
        uint32_t width = now - c->last_rise;
        if (c->min_width == 0u || width < c->min_width) c->min_width = width;
        if (width > c->max_width) c->max_width = width;
    }
    c->step_level = step;
}

/* Output levels after the latest access (an input pin: low for STEP/DIR, high for EN: pull-ups). */
static void sample_pins(void)
{
    uint8_t d = (uint8_t)(mem[PORTD] & mem[DDRD]);
    uint8_t en_low = (mem[DDRB] & BIT(PB0)) && !(mem[PORTB] & BIT(PB0));
    uint8_t csn_high = !(mem[DDRB] & BIT(PB2)) || (mem[PORTB] & BIT(PB2));
    uint8_t ce_high = (mem[DDRB] & BIT(PB1)) && (mem[PORTB] & BIT(PB1));
    if (en_low && !pins.en_low) pins.en_low_edges++;
    pins.en_low = en_low;
    if (csn_high != spi.pub.csn_high) {
        if (csn_high) spi.pub.csn_rises++; else spi.pub.csn_falls++;
        spi.pub.csn_high = csn_high;
    }
    if (ce_high && !spi.pub.ce_high) spi.pub.ce_rises++;
    spi.pub.ce_high = ce_high;
    sample_channel(&pins.ch[0], (d & BIT(PD2)) != 0u, (d & BIT(PD5)) != 0u);
    sample_channel(&pins.ch[1], (d & BIT(PD3)) != 0u, (d & BIT(PD6)) != 0u);
}

/* ---- TWI ---- */

static void twi_store(void)
{
    mem[TWCR] = (uint8_t)(twi.control | (twi.twint ? BIT(TWINT) : 0u) | REGMODEL_TWCR_MARK);
    mem[TWSR] = (uint8_t)(twi.status | (mem[TWSR] & 0x03u));
}

static uint32_t twi_bit_ticks(void)
{
    uint32_t prescale = 1u << (2u * (mem[TWSR] & 0x03u));
    return 16u + 2u * mem[TWBR] * prescale;
}

static void twi_begin(uint8_t op, uint32_t bits)
{
    twi.op = op;
    twi.pub.bit_ticks = twi_bit_ticks();
    twi.done_at = twi.pub.stuck ? NEVER : now + bits * twi.pub.bit_ticks;
}

/* TWCR written by the code (the mark gone). */
static void twi_written(uint8_t v)
{
    twi.control = (uint8_t)(v & (BIT(TWEA) | BIT(TWSTA) | BIT(TWSTO) | BIT(TWEN) | BIT(TWIE)));
    if (!(v & BIT(TWEN))) {                         /* TWI off: the pins released, everything reset */
        if (twi.enabled) twi.pub.releases++;
        twi.enabled = 0u;
        twi.twint = 0u;
        twi.op = TWI_NONE;
        twi.status = TW_NO_INFO;
        twi.pub.owner = 0u;
        twi_store();
        return;
    }
    twi.enabled = 1u;
    if (v & BIT(TWINT)) {                           /* TWINT written 1: the next operation */
        twi.twint = 0u;
        twi.op = TWI_NONE;
        if (v & BIT(TWSTO)) {
            twi_begin(TWI_STOP, 1u);
        } else if (v & BIT(TWSTA)) {
            twi_begin(TWI_START, 1u);
        } else {
            twi.byte = mem[TWDR];
            twi.ack = (v & BIT(TWEA)) != 0u;
            switch (twi.status) {
            case TW_START:
            case TW_REP_START:
                twi_begin(TWI_ADDRESS, 9u);
                break;
            case TW_MT_SLA_ACK:
            case TW_MT_DATA_ACK:
                twi_begin(TWI_WRITE, 9u);
                break;
            case TW_MR_SLA_ACK:
            case TW_MR_DATA_ACK:
                twi_begin(TWI_READ, 9u);
                break;
            case TW_MT_ARB_LOST:                    /* released: not addressed slave mode */
                twi.status = TW_NO_INFO;
                break;
            default:
                fail("TWI: a byte started in state 0x%02X (START, repeated START or STOP expected)",
                     (unsigned)twi.status);
            }
        }
    }
    twi_store();
}

static void twi_complete(void)
{
    uint8_t op = twi.op;
    twi.op = TWI_NONE;
    if (twi.pub.repeats && op != TWI_STOP) {        /* START again and again, nothing done */
        twi.status = TW_START;
        twi.twint = 1u;
        twi_store();
        return;
    }
    if (twi.pub.bus_error && op != TWI_STOP) {
        twi.pub.bus_error = 0u;
        twi.status = TW_BUS_ERROR;
        twi.pub.owner = 0u;
        twi.twint = 1u;
        twi_store();
        return;
    }
    switch (op) {
    case TWI_STOP:
        if (twi.pub.owner) twi.pub.stops++;
        twi.pub.owner = 0u;
        twi.control &= (uint8_t)~BIT(TWSTO);
        twi.status = TW_NO_INFO;
        twi_store();                                /* no TWINT after a STOP */
        return;
    case TWI_START:
        if (twi.pub.owner) twi.pub.repeated_starts++; else twi.pub.starts++;
        twi.status = twi.pub.owner ? TW_REP_START : TW_START;
        twi.pub.owner = 1u;
        break;
    case TWI_ADDRESS: {
        uint8_t read = twi.byte & 1u;
        if (twi.pub.lose_arbitration) {
            twi.pub.lose_arbitration = 0u;
            twi.pub.owner = 0u;
            twi.status = TW_MT_ARB_LOST;
        } else if ((twi.byte >> 1) == twi.pub.address) {
            twi.pub.addr_acks++;
            twi.status = read ? TW_MR_SLA_ACK : TW_MT_SLA_ACK;
            twi.pointer_next = !read;
        } else {
            twi.pub.addr_nacks++;
            twi.status = read ? TW_MR_SLA_NACK : TW_MT_SLA_NACK;
        }
        break;
    }
    case TWI_WRITE:
        if (twi.pointer_next) {
            twi.pointer = twi.byte;
            twi.pointer_next = 0u;
        } else {
            twi.pub.regs[twi.pointer++] = twi.byte;
        }
        twi.pub.written++;
        twi.status = TW_MT_DATA_ACK;
        break;
    case TWI_READ:
        mem[TWDR] = twi.pub.regs[twi.pointer++];
        if (twi.ack) twi.pub.read_acked++; else twi.pub.read_nacked++;
        twi.status = twi.ack ? TW_MR_DATA_ACK : TW_MR_DATA_NACK;
        break;
    default:
        return;
    }
    twi.twint = 1u;
    twi_store();
}

/* ---- ADC ---- */

static void adc_store(void)
{
    mem[ADCSRA] = (uint8_t)(adc.control | (adc.flag ? BIT(ADIF) : 0u) | (adc.converting ? BIT(ADSC) : 0u));
}

/* ADCSRA written (every access of the board is a write). */
static void adc_written(uint8_t v)
{
    static const uint8_t prescale[8] = {2u, 2u, 4u, 8u, 16u, 32u, 64u, 128u};
    if (v & BIT(ADIF)) adc.flag = 0u;               /* written 1: cleared */
    if (v & BIT(ADATE)) fail("ADC: auto trigger (ADATE) is not modelled");
    adc.control = (uint8_t)(v & (uint8_t)~(BIT(ADIF) | BIT(ADSC)));
    if (!(v & BIT(ADEN))) {
        adc.on = 0u;
        adc.converting = 0u;
    } else {
        uint8_t first = !adc.on;
        adc.on = 1u;
        if ((v & BIT(ADSC)) && !adc.converting) {
            adc.converting = 1u;
            adc.channel = (uint8_t)(mem[ADMUX] & 0x0Fu);
            adc.admux = mem[ADMUX];
            adc.adcsra = v;
            adc.started = now;
            adc.done_at = now + (first ? 25u : 13u) * prescale[v & 7u];
        }
    }
    adc_store();
}

static void adc_complete(void)
{
    regmodel_adc_t *p = &adc.pub;
    uint16_t result = 0u;
    if (adc.channel < 8u) result = (uint16_t)((p->value[adc.channel] + adc.count[adc.channel]++) & 0x3FFu);
    mem[ADCL] = (uint8_t)result;
    mem[ADCH] = (uint8_t)(result >> 8);
    if (p->n < REGMODEL_LOG) {
        p->channel[p->n] = adc.channel;
        p->admux[p->n] = adc.admux;
        p->adcsra[p->n] = adc.adcsra;
        p->result[p->n] = result;
        p->took[p->n] = now - adc.started;
    }
    p->n++;
    adc.converting = 0u;
    adc.flag = 1u;
    adc_store();
}

/* ---- USART0 transmitter ---- */

static void uart_store(void)
{
    mem[UCSR0A] = (uint8_t)((mem[UCSR0A] & (uint8_t)~BIT(UDRE0)) | (uart.udre ? BIT(UDRE0) : 0u));
}

/* UDR0 written (the board never reads it: reception is hal_atmega328p.c's). */
static void uart_written(uint8_t byte)
{
    if (!(mem[UCSR0B] & BIT(TXEN0))) {
        fail("UDR0 written with the transmitter off");
    } else if (!uart.udre) {
        fail("UDR0 written while UDRE0 = 0: a byte lost");
    } else if (!uart.shifting) {
        uart.shift = byte;
        uart.shifting = 1u;
        uart.done_at = now + REGMODEL_UART_TICKS;
    } else {
        uart.buffer = byte;
        uart.udre = 0u;
    }
    uart_store();
}

static void uart_complete(void)
{
    if (uart.pub.n < REGMODEL_LOG) uart.pub.sent[uart.pub.n] = uart.shift;
    uart.pub.n++;
    if (!uart.udre) {
        uart.shift = uart.buffer;
        uart.udre = 1u;
        uart.done_at = now + REGMODEL_UART_TICKS;
    } else {
        uart.shifting = 0u;
    }
    uart_store();
}

/* ---- SPI master ---- */

static void spi_store(void)
{
    mem[SPSR] = (uint8_t)((mem[SPSR] & BIT(SPI2X)) | (spi.spif ? BIT(SPIF) : 0u));
}

/* SPDR written: a byte starts. */
static void spi_written(uint8_t byte)
{
    static const uint8_t divider[4] = {4u, 16u, 64u, 128u};
    uint8_t spcr = mem[SPCR];
    spi.spif = 0u;
    spi.unread = 0u;
    if (spi.shifting) {
        fail("SPDR written during a byte (WCOL: the byte lost)");
        return;
    }
    if ((spcr & (BIT(SPE) | BIT(MSTR))) != (BIT(SPE) | BIT(MSTR))) {
        fail("SPDR written with the SPI off or not a master (SPCR %02X)", (unsigned)spcr);
        return;
    }
    if (!(mem[DDRB] & BIT(PB2))) fail("SPI master with SS (PB2) an input: a low level there drops MSTR");
    if ((mem[DDRB] & (BIT(PB5) | BIT(PB3))) != (BIT(PB5) | BIT(PB3))) fail("SCK (PB5) or MOSI (PB3) not an output");
    if (spi.pub.bytes < REGMODEL_LOG) spi.pub.sent[spi.pub.bytes] = byte;
    spi.pub.bytes++;
    if (spi.pub.csn_high) spi.pub.bytes_csn_high++;
    spi.pub.spcr = spcr;
    spi.byte = spi.pub.csn_high ? 0xFFu : (uint8_t)(byte ^ REGMODEL_SPI_ANSWER);
    spi.shifting = 1u;
    spi.started = now;
    spi.done_at = now + 8u * (uint32_t)(divider[spcr & 3u] >> ((mem[SPSR] & BIT(SPI2X)) ? 1 : 0));
    spi_store();
}

static void spi_complete(void)
{
    spi.shifting = 0u;
    spi.pub.byte_ticks = now - spi.started;
    mem[SPDR] = spi.byte;
    spi.shown = spi.byte;
    spi.unread = 1u;
    spi.spif = 1u;
    spi_store();
}

/* SPDR accessed (see regmodel.h: a read or a write). */
static void spi_accessed(void)
{
    if (mem[SPDR] != spi.shown || !spi.unread) {
        spi_written(mem[SPDR]);
    } else {
        spi.unread = 0u;
        spi.spif = 0u;
        spi_store();
    }
    mem[SPDR] = spi.shown;
}

/* The input register of port D: outputs as driven, PD4 the radio's IRQ (pulled up or floating). */
static uint8_t pind(void)
{
    uint8_t out = (uint8_t)(mem[PORTD] & mem[DDRD]);
    uint8_t irq_high = !spi.pub.irq_low && !(mem[DDRD] & BIT(PD4)) && (mem[PORTD] & BIT(PD4));
    return (uint8_t)((out & (uint8_t)~BIT(PD4)) | (irq_high ? BIT(PD4) : 0u));
}

/* ---- time, accesses, interrupts ---- */

static void advance(uint32_t ticks)
{
    for (; ticks != 0u; ticks--) {
        uint16_t count;
        now++;
        if (now == REGMODEL_CLOCK_LIMIT) regmodel_hung();
        count = (uint16_t)now;
        if (count == mem16(OCR1A)) tifr |= BIT(OCF1A);
        if (count == mem16(OCR1B)) tifr |= BIT(OCF1B);
        if (count == 0u) tifr |= BIT(TOV1);
        mem[TIFR1] = (uint8_t)(tifr | REGMODEL_TIFR1_MARK);
        if (twi.op != TWI_NONE && now >= twi.done_at) twi_complete();
        if (adc.converting && now >= adc.done_at) adc_complete();
        if (uart.shifting && now >= uart.done_at) uart_complete();
        if (spi.shifting && !spi.pub.stuck && now >= spi.done_at) spi_complete();
    }
}

/* Take in the access before: what its write does. */
static void settle(void)
{
    if (last.pending) {
        uint8_t a = last.addr;
        last.pending = 0u;
        if (last.width == 2u) {
            mem[a] = (uint8_t)wide;
            mem[a + 1u] = (uint8_t)(wide >> 8);
            if (a == OCR1A || a == OCR1B) mem[TCNT1H] = (uint8_t)(wide >> 8);   /* TEMP */
        } else if (a == UDR0) {
            uart_written(mem[UDR0]);
        } else if (a == ADCSRA) {
            adc_written(mem[ADCSRA]);
        } else if (a == SPDR) {
            spi_accessed();
        } else if (a == SPSR) {
            spi_store();                            /* SPIF read-only: only SPI2X is written */
        } else if (a == TIFR1) {
            uint8_t v = mem[TIFR1];
            if (v & REGMODEL_TIFR1_MARK) {          /* a read (the value shown), or a read-modify-write */
                if (v != (uint8_t)(tifr | REGMODEL_TIFR1_MARK)) {
                    fail("TIFR1 read-modify-written: on the AVR that clears every flag set");
                    tifr &= (uint8_t)~v;
                }
            } else {
                tifr &= (uint8_t)~v;                /* written: a 1 clears its flag */
            }
            mem[TIFR1] = (uint8_t)(tifr | REGMODEL_TIFR1_MARK);
        }
    }
    if (!(mem[TWCR] & REGMODEL_TWCR_MARK)) twi_written(mem[TWCR]);
    sample_pins();
}

static void call_isr(void (*isr)(void))
{
    in_isr = 1u;
    mem[SREG] &= (uint8_t)~SREG_I;
    isr();
    settle();
    mem[SREG] |= SREG_I;
    in_isr = 0u;
}

static void take_interrupts(void)
{
    int taken;
    for (taken = 0; !in_isr && (mem[SREG] & SREG_I); taken++) {
        if (taken == STORM) {
            fail("an interrupt storm: %d interrupts in a row", STORM);
            return;
        }
        if ((tifr & BIT(OCF1A)) && (mem[TIMSK1] & BIT(OCIE1A))) {
            tifr &= (uint8_t)~BIT(OCF1A);
            mem[TIFR1] = (uint8_t)(tifr | REGMODEL_TIFR1_MARK);
            pins.compa_isr++;
            call_isr(TIMER1_COMPA_vect);
        } else if ((tifr & BIT(OCF1B)) && (mem[TIMSK1] & BIT(OCIE1B))) {
            tifr &= (uint8_t)~BIT(OCF1B);
            mem[TIFR1] = (uint8_t)(tifr | REGMODEL_TIFR1_MARK);
            pins.compb_isr++;
            call_isr(TIMER1_COMPB_vect);
        } else if ((mem[UCSR0B] & BIT(UDRIE0)) && uart.udre) {
            uart.pub.isr_calls++;
            call_isr(USART_UDRE_vect);
        } else if (adc.flag && (adc.control & BIT(ADIE))) {
            adc.flag = 0u;
            adc_store();
            adc.pub.isr_calls++;
            call_isr(ADC_vect);
        } else if (twi.twint && (twi.control & BIT(TWIE))) {
            twi.pub.isr_calls++;
            call_isr(TWI_vect);
        } else {
            return;
        }
    }
}

static void begin_access(uint8_t addr, uint8_t width)
{
    settle();
    advance(1u);
    take_interrupts();
    if (addr == TCNT1L) {                           /* TCNT1 now; TEMP latches its high byte */
        mem[TCNT1L] = (uint8_t)now;
        mem[TCNT1H] = (uint8_t)(now >> 8);
    }
    if (addr == PIND) mem[PIND] = pind();
    last.pending = 1u;
    last.addr = addr;
    last.width = width;
}

volatile uint8_t *regmodel_io8(uint8_t addr)
{
    begin_access(addr, 1u);
    return &mem[addr];
}

volatile uint16_t *regmodel_io16(uint8_t addr)
{
    begin_access(addr, 2u);
    wide = mem16(addr);
    return &wide;
}

void regmodel_sync(void)
{
    settle();
}

void regmodel_run(uint32_t ticks)
{
    uint32_t end = now + ticks;
    settle();
    while ((int32_t)(now - end) < 0) {              /* interrupts take their accesses' time too */
        advance(1u);
        take_interrupts();
    }
}

void regmodel_sei(void)
{
    settle();
    advance(1u);
    mem[SREG] |= SREG_I;
}

void regmodel_cli(void)
{
    settle();
    advance(1u);
    mem[SREG] &= (uint8_t)~SREG_I;
}

/* ---- watchdog (avr-libc's sequences) ---- */

void wdt_enable(uint8_t timeout)
{
    settle();
    advance(1u);
    mem[WDTCSR] = (uint8_t)(((timeout & 8u) ? BIT(WDP3) : 0u) | BIT(WDE) | (timeout & 7u));
    wdt.on = 1u;
    wdt.enables++;
}

void wdt_disable(void)
{
    settle();
    advance(1u);
    if (mem[MCUSR] & BIT(WDRF)) {
        fail("wdt_disable with MCUSR.WDRF set: WDE stays on");
        return;
    }
    mem[WDTCSR] = 0u;
    wdt.on = 0u;
    wdt.disables++;
}

void regmodel_wdr(void)
{
    settle();
    advance(1u);
    wdt.kicks++;
}

void regmodel_reset(void)
{
    memset(mem, 0, sizeof mem);
    memset(&last, 0, sizeof last);
    memset(&pins, 0, sizeof pins);
    memset(&twi, 0, sizeof twi);
    memset(&adc, 0, sizeof adc);
    memset(&uart, 0, sizeof uart);
    memset(&wdt, 0, sizeof wdt);
    memset(&spi, 0, sizeof spi);
    spi.pub.csn_high = 1u;
    now = 0u;
    in_isr = 0u;
    tifr = 0u;
    mem[TIFR1] = REGMODEL_TIFR1_MARK;
    error[0] = '\0';
    twi.pub.address = 0x68u;
    twi.status = TW_NO_INFO;
    twi_store();
    uart.udre = 1u;
    uart_store();
    pins.ch[0].min_dir_setup = pins.ch[1].min_dir_setup = NEVER;
}
