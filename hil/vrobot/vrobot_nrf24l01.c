/* The virtual nRF24L01+ (vrobot_nrf24l01.h). */
#include "vrobot_nrf24l01.h"

#include <string.h>

#include <avr_ioport.h>
#include <avr_spi.h>
#include <sim_cycle_timers.h>

#define CYCLES_PER_US 16u
#define NEVER UINT64_MAX
#define CSN_PIN 2                     /* PB2 */
#define CE_PIN 1                      /* PB1 */
#define IRQ_PIN 4                     /* PD4 */

/* commands */
#define CMD_R_REGISTER 0x00u
#define CMD_W_REGISTER 0x20u
#define CMD_ACTIVATE 0x50u
#define CMD_R_RX_PL_WID 0x60u
#define CMD_R_RX_PAYLOAD 0x61u
#define CMD_W_TX_PAYLOAD 0xA0u
#define CMD_W_ACK_PAYLOAD 0xA8u       /* | pipe 0..5 */
#define CMD_W_TX_PAYLOAD_NOACK 0xB0u
#define CMD_FLUSH_TX 0xE1u
#define CMD_FLUSH_RX 0xE2u

/* registers */
#define REG_CONFIG 0x00u
#define REG_EN_AA 0x01u
#define REG_EN_RXADDR 0x02u
#define REG_SETUP_AW 0x03u
#define REG_SETUP_RETR 0x04u
#define REG_RF_CH 0x05u
#define REG_RF_SETUP 0x06u
#define REG_STATUS 0x07u
#define REG_OBSERVE_TX 0x08u
#define REG_RX_ADDR_P0 0x0Au
#define REG_RX_ADDR_P1 0x0Bu
#define REG_RX_ADDR_P2 0x0Cu
#define REG_TX_ADDR 0x10u
#define REG_RX_PW_P0 0x11u
#define REG_FIFO_STATUS 0x17u
#define REG_DYNPD 0x1Cu
#define REG_FEATURE 0x1Du

#define CONFIG_PRIM_RX 0x01u
#define CONFIG_PWR_UP 0x02u
#define CONFIG_CRCO 0x04u
#define CONFIG_EN_CRC 0x08u
#define STATUS_FLAGS 0x70u            /* RX_DR TX_DS MAX_RT; CONFIG's MASK_* bits are the same */
#define STATUS_MAX_RT 0x10u
#define STATUS_TX_DS 0x20u
#define STATUS_RX_DR 0x40u
#define RF_DR_LOW 0x20u
#define RF_DR_HIGH 0x08u
#define FEATURE_EN_DYN_ACK 0x01u
#define FEATURE_EN_ACK_PAY 0x02u
#define FEATURE_EN_DPL 0x04u

static uint64_t us_cycles(uint64_t us)
{
    return us * CYCLES_PER_US;
}

/* ---- FIFOs ---- */

static void fifo_push(vrobot_nrf_fifo_t *f, const uint8_t *data, uint8_t length, uint8_t pipe, uint8_t no_ack)
{
    if (f->n == VROBOT_NRF_FIFO)
        return;                                   /* full: the datasheet drops the write */
    memset(f->data[f->n], 0, VROBOT_AIR_PAYLOAD);
    memcpy(f->data[f->n], data, length);
    f->length[f->n] = length;
    f->pipe[f->n] = pipe;
    f->no_ack[f->n] = no_ack;
    f->n++;
}

static void fifo_pop(vrobot_nrf_fifo_t *f)
{
    if (!f->n)
        return;
    f->n--;
    memmove(f->data[0], f->data[1], (size_t)f->n * VROBOT_AIR_PAYLOAD);
    memmove(f->length, f->length + 1, f->n);
    memmove(f->pipe, f->pipe + 1, f->n);
    memmove(f->no_ack, f->no_ack + 1, f->n);
}

/* ---- the configuration as the registers hold it ---- */

static int prim_rx(const vrobot_nrf24l01_t *r)
{
    return r->reg[REG_CONFIG] & CONFIG_PRIM_RX;
}

static uint8_t rate(const vrobot_nrf24l01_t *r)
{
    const uint8_t rf = r->reg[REG_RF_SETUP];
    return rf & RF_DR_LOW ? 0u : rf & RF_DR_HIGH ? 2u : 1u;
}

static uint8_t address_bytes(const vrobot_nrf24l01_t *r)
{
    const uint8_t aw = r->reg[REG_SETUP_AW] & 0x03u;
    return aw ? (uint8_t)(aw + 2u) : 5u;          /* 0 is illegal; taken as 5 */
}

/* CRC bytes: EN_CRC, forced on by any auto-acknowledge; CRCO chooses 2. */
static uint8_t crc_bytes(const vrobot_nrf24l01_t *r)
{
    const uint8_t config = r->reg[REG_CONFIG];
    if (!(config & CONFIG_EN_CRC) && !(r->reg[REG_EN_AA] & 0x3Fu))
        return 0u;
    return config & CONFIG_CRCO ? 2u : 1u;
}

static int dynamic_payload(const vrobot_nrf24l01_t *r, int pipe)
{
    return (r->reg[REG_FEATURE] & FEATURE_EN_DPL) && (r->reg[REG_DYNPD] & (1u << pipe));
}

/* Pipe p's address: pipes 0 and 1 their own, pipes 2..5 their LSByte on pipe 1's others. */
static void pipe_address(const vrobot_nrf24l01_t *r, int pipe, uint8_t *out)
{
    memcpy(out, r->rx_address[pipe == 0 ? 0 : 1], VROBOT_AIR_ADDRESS);
    if (pipe >= 2)
        out[0] = r->reg[REG_RX_ADDR_P2 + (unsigned)pipe - 2u];
}

static uint8_t status_byte(const vrobot_nrf24l01_t *r)
{
    const uint8_t pipe = r->rx.n ? r->rx.pipe[0] : 7u;
    return (uint8_t)(r->flags | (uint8_t)(pipe << 1) | (r->tx.n == VROBOT_NRF_FIFO ? 1u : 0u));
}

/* ---- the IRQ pin ---- */

static void drive_irq(vrobot_nrf24l01_t *r)
{
    const int asserted = !r->absent && (r->flags & STATUS_FLAGS & ~r->reg[REG_CONFIG]) != 0;
    const uint8_t level = (uint8_t)!asserted;     /* absent: the firmware's pull-up holds it high */
    avr_ioport_external_t ext = {.name = 'D', .mask = 1u << IRQ_PIN, .value = (unsigned)level << IRQ_PIN};
    avr_ioctl(r->avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);   /* what PORTD writes leave on the pin */
    avr_raise_irq(r->irq_pin, level);
}

static void set_flags(vrobot_nrf24l01_t *r, uint8_t flags)
{
    r->flags |= flags;
    drive_irq(r);
}

/* ---- events ---- */

static avr_cycle_count_t tick(avr_t *avr, avr_cycle_count_t when, void *param);

static uint64_t next_due(const vrobot_nrf24l01_t *r)
{
    uint64_t next = NEVER;
    for (int e = 0; e < VROBOT_NRF_EVENTS; e++)
        if (r->event_at[e] < next)
            next = r->event_at[e];
    for (unsigned i = 0; i < VROBOT_NRF_HEARING; i++)
        if (r->hearing_at[i] < next)
            next = r->hearing_at[i];
    return next;
}

/* The simavr timer at the next event (from a tick, its return value does it). */
static void rearm(vrobot_nrf24l01_t *r)
{
    if (r->in_tick)
        return;
    const uint64_t next = next_due(r);
    if (next == NEVER) {
        avr_cycle_timer_cancel(r->avr, tick, r);
        return;
    }
    avr_cycle_timer_register(r->avr, next > r->avr->cycle ? next - r->avr->cycle : 0u, tick, r);
}

static void at(vrobot_nrf24l01_t *r, vrobot_nrf_event_t e, uint64_t when)
{
    r->event_at[e] = when;
    rearm(r);
}

static void cancel_all(vrobot_nrf24l01_t *r)
{
    for (int e = 0; e < VROBOT_NRF_EVENTS; e++)
        r->event_at[e] = NEVER;
    r->mode = VROBOT_NRF_IDLE;
    rearm(r);
}

/* ---- PTX ---- */

/* A transmission can start: powered, PTX, idle, a payload, MAX_RT cleared (the datasheet: no
 * further communication while it is set). */
static int ptx_ready(const vrobot_nrf24l01_t *r)
{
    return r->powered && !prim_rx(r) && r->mode == VROBOT_NRF_IDLE && r->tx.n && !(r->flags & STATUS_MAX_RT);
}

static void ptx_settle(vrobot_nrf24l01_t *r, uint64_t now)
{
    if (!ptx_ready(r))
        return;
    r->mode = VROBOT_NRF_TX_SETTLING;
    at(r, VROBOT_NRF_EV_TX_START, now + us_cycles(VROBOT_NRF_SETTLE_US));
}

static void ptx_attempt(vrobot_nrf24l01_t *r, uint64_t now)
{
    r->mode = VROBOT_NRF_TX_SENDING;
    vrobot_air_send(r->air, r->side, &r->sending, now);
    at(r, VROBOT_NRF_EV_TX_END, now + r->sending.air_cycles);
}

/* The TX FIFO's head on air: a new packet (the next PID). */
static void ptx_start(vrobot_nrf24l01_t *r, uint64_t now)
{
    vrobot_air_frame_t *f = &r->sending;
    if (!r->tx.n || !r->powered || prim_rx(r) || (r->flags & STATUS_MAX_RT)) {
        r->mode = VROBOT_NRF_IDLE;
        return;
    }
    memset(f, 0, sizeof *f);
    f->kind = VROBOT_AIR_PACKET;
    f->channel = r->reg[REG_RF_CH];
    f->rate = rate(r);
    f->crc_bytes = crc_bytes(r);
    f->address_bytes = address_bytes(r);
    memcpy(f->address, r->tx_address, VROBOT_AIR_ADDRESS);
    r->pid = (uint8_t)((r->pid + 1u) & 3u);
    f->pid = r->pid;
    f->no_ack = r->tx.no_ack[0];
    f->dynamic = (uint8_t)dynamic_payload(r, 0);
    f->length = r->tx.length[0];
    memcpy(f->payload, r->tx.data[0], f->length);
    f->crc = vrobot_air_crc(f);
    f->air_cycles = vrobot_air_cycles(f->rate, f->address_bytes, f->length, f->crc_bytes);
    r->retransmit_count = 0u;
    r->counters.packets++;
    ptx_attempt(r, now);
}

/* The packet is over: the next one if CE is still high. */
static void ptx_done(vrobot_nrf24l01_t *r, uint64_t now)
{
    r->mode = VROBOT_NRF_IDLE;
    if (r->ce)
        ptx_settle(r, now);
}

static void ptx_acknowledged(vrobot_nrf24l01_t *r, uint64_t now)
{
    fifo_pop(&r->tx);
    r->counters.acks_received++;
    set_flags(r, STATUS_TX_DS);
    ptx_done(r, now);
}

static void ptx_tx_end(vrobot_nrf24l01_t *r, uint64_t now)
{
    const unsigned ard_us = 250u * ((r->reg[REG_SETUP_RETR] >> 4) + 1u);
    if (!(r->reg[REG_EN_AA] & 1u) || r->sending.no_ack) {
        ptx_acknowledged(r, now);                 /* no ACK asked for: sent is done */
        return;
    }
    r->mode = VROBOT_NRF_TX_WAIT_ACK;
    at(r, VROBOT_NRF_EV_ACK_DEADLINE, now + us_cycles(ard_us));
}

static void ptx_no_ack(vrobot_nrf24l01_t *r, uint64_t now)
{
    if (r->retransmit_count < (r->reg[REG_SETUP_RETR] & 0x0Fu)) {
        r->retransmit_count++;
        r->counters.retransmits++;
        ptx_attempt(r, now);
        return;
    }
    r->counters.max_rt++;
    if (r->lost_count < 15u)
        r->lost_count++;
    r->mode = VROBOT_NRF_IDLE;
    set_flags(r, STATUS_MAX_RT);
}

static void ptx_ack_end(vrobot_nrf24l01_t *r, uint64_t now)
{
    if (r->heard.length) {
        if (r->rx.n < VROBOT_NRF_FIFO) {
            fifo_push(&r->rx, r->heard.payload, r->heard.length, 0u, 0u);
            r->counters.ack_payloads++;
            r->flags |= STATUS_RX_DR;
        }
    }
    ptx_acknowledged(r, now);
}

/* ---- PRX ---- */

static int listening(const vrobot_nrf24l01_t *r, uint64_t now)
{
    return r->powered && prim_rx(r) && r->ce && now >= r->listen_from && r->mode == VROBOT_NRF_IDLE;
}

/* The enabled pipe whose address the frame has, or -1. */
static int pipe_of(const vrobot_nrf24l01_t *r, const vrobot_air_frame_t *f)
{
    uint8_t address[VROBOT_AIR_ADDRESS];
    if (f->address_bytes != address_bytes(r))
        return -1;
    for (int pipe = 0; pipe < 6; pipe++) {
        pipe_address(r, pipe, address);
        if ((r->reg[REG_EN_RXADDR] & (1u << pipe)) && memcmp(address, f->address, f->address_bytes) == 0)
            return pipe;
    }
    return -1;
}

/* The acknowledgement of a packet on pipe, with the ACK payload queued for it (kept until a new packet). */
static void prx_acknowledge(vrobot_nrf24l01_t *r, const vrobot_air_frame_t *packet, int pipe, uint64_t now)
{
    vrobot_air_frame_t ack;
    const uint8_t feature = r->reg[REG_FEATURE];
    memset(&ack, 0, sizeof ack);
    ack.kind = VROBOT_AIR_ACK;
    ack.channel = packet->channel;
    ack.rate = packet->rate;
    ack.crc_bytes = packet->crc_bytes;
    ack.address_bytes = packet->address_bytes;
    memcpy(ack.address, packet->address, VROBOT_AIR_ADDRESS);
    ack.pid = packet->pid;
    ack.dynamic = 1u;
    if ((feature & FEATURE_EN_DPL) && (feature & FEATURE_EN_ACK_PAY) && r->tx.n && r->tx.pipe[0] == pipe) {
        ack.length = r->tx.length[0];
        memcpy(ack.payload, r->tx.data[0], ack.length);
        r->ack_payload_sent = 1u;
    }
    ack.crc = vrobot_air_crc(&ack);
    ack.air_cycles = vrobot_air_cycles(ack.rate, ack.address_bytes, ack.length, ack.crc_bytes);
    const uint64_t start = now + us_cycles(VROBOT_NRF_SETTLE_US);
    r->counters.acks_sent++;
    vrobot_air_send(r->air, r->side, &ack, start);
    r->mode = VROBOT_NRF_RX_ACKING;
    at(r, VROBOT_NRF_EV_ACK_SENT, start + ack.air_cycles);
}

static void prx_rx_end(vrobot_nrf24l01_t *r, uint64_t now)
{
    const vrobot_air_frame_t *f = &r->heard;
    const int pipe = r->heard_pipe;
    r->mode = VROBOT_NRF_IDLE;
    if (!(r->powered && prim_rx(r) && r->ce))
        return;                                   /* CE fell or powered down meanwhile */
    const int dynamic = dynamic_payload(r, pipe);
    if (dynamic != f->dynamic || (!dynamic && f->length != (r->reg[REG_RX_PW_P0 + (unsigned)pipe] & 0x3Fu)))
        return;                                   /* another framing: its CRC fails here */
    const int duplicate = r->last_valid && f->pid == r->last_pid && f->crc == r->last_crc;
    if (duplicate) {
        r->counters.duplicates++;
    } else {
        if (r->rx.n == VROBOT_NRF_FIFO) {
            r->counters.rx_full++;
            return;
        }
        r->last_valid = 1u;
        r->last_pid = f->pid;
        r->last_crc = f->crc;
        if (r->ack_payload_sent) {                /* the ACK payload went out with the last packet's ACK */
            fifo_pop(&r->tx);
            r->ack_payload_sent = 0u;
            r->flags |= STATUS_TX_DS;
        }
        fifo_push(&r->rx, f->payload, f->length, (uint8_t)pipe, 0u);
        r->counters.received++;
        r->flags |= STATUS_RX_DR;
    }
    drive_irq(r);
    if ((r->reg[REG_EN_AA] & (1u << pipe)) && !f->no_ack)
        prx_acknowledge(r, f, pipe, now);
}

/* ---- a frame reaching this radio ---- */

static int tuned(const vrobot_nrf24l01_t *r, const vrobot_air_frame_t *f)
{
    return f->channel == r->reg[REG_RF_CH] && f->rate == rate(r) && f->crc_bytes == crc_bytes(r);
}

static void heard(vrobot_nrf24l01_t *r, const vrobot_air_frame_t *f, uint64_t now)
{
    if (r->absent || !tuned(r, f))
        return;
    if (f->kind == VROBOT_AIR_ACK) {              /* the PTX waiting for its ACK: one starting in the window */
        uint8_t address[VROBOT_AIR_ADDRESS];
        pipe_address(r, 0, address);
        if (r->mode != VROBOT_NRF_TX_WAIT_ACK || f->pid != r->sending.pid
            || memcmp(address, f->address, f->address_bytes) != 0)
            return;
        r->heard = *f;
        r->event_at[VROBOT_NRF_EV_ACK_DEADLINE] = NEVER;
        r->mode = VROBOT_NRF_TX_RX_ACK;
        at(r, VROBOT_NRF_EV_ACK_END, now + f->air_cycles);
        return;
    }
    const int pipe = pipe_of(r, f);
    if (!listening(r, now) || pipe < 0)
        return;
    r->heard = *f;
    r->heard_pipe = pipe;
    r->mode = VROBOT_NRF_RX_RECEIVING;
    at(r, VROBOT_NRF_EV_RX_END, now + f->air_cycles);
}

void vrobot_nrf24l01_hear(vrobot_nrf24l01_t *r, const vrobot_air_frame_t *frame, uint64_t when)
{
    for (unsigned i = 0; i < VROBOT_NRF_HEARING; i++) {
        if (r->hearing_at[i] == NEVER) {
            r->hearing[i] = *frame;
            r->hearing_at[i] = when;
            rearm(r);
            return;
        }
    }
    r->hearing_overflows++;
}

static void run_event(vrobot_nrf24l01_t *r, vrobot_nrf_event_t e, uint64_t now)
{
    switch (e) {
    case VROBOT_NRF_EV_STANDBY:
        r->powered = 1u;
        r->listen_from = now + us_cycles(VROBOT_NRF_SETTLE_US);
        if (r->ce)
            ptx_settle(r, now);
        break;
    case VROBOT_NRF_EV_TX_START:
        if (r->mode == VROBOT_NRF_TX_SETTLING)
            ptx_start(r, now);
        break;
    case VROBOT_NRF_EV_TX_END:
        ptx_tx_end(r, now);
        break;
    case VROBOT_NRF_EV_ACK_DEADLINE:
        ptx_no_ack(r, now);
        break;
    case VROBOT_NRF_EV_ACK_END:
        ptx_ack_end(r, now);
        break;
    case VROBOT_NRF_EV_RX_END:
        prx_rx_end(r, now);
        break;
    case VROBOT_NRF_EV_ACK_SENT:
        r->mode = VROBOT_NRF_IDLE;                /* back to RX, settling again */
        r->listen_from = now + us_cycles(VROBOT_NRF_SETTLE_US);
        break;
    default:
        break;
    }
}

/* Everything due by now, in time order (a frame heard before an event due at the same cycle). */
static avr_cycle_count_t tick(avr_t *avr, avr_cycle_count_t when, void *param)
{
    vrobot_nrf24l01_t *r = (vrobot_nrf24l01_t *)param;
    (void)when;
    r->in_tick = 1;
    for (;;) {
        uint64_t first = NEVER;
        int event = -1, frame = -1;
        for (unsigned i = 0; i < VROBOT_NRF_HEARING; i++)
            if (r->hearing_at[i] < first) {
                first = r->hearing_at[i];
                frame = (int)i;
            }
        for (int e = 0; e < VROBOT_NRF_EVENTS; e++)
            if (r->event_at[e] < first) {
                first = r->event_at[e];
                event = e;
                frame = -1;
            }
        if (first > avr->cycle)
            break;
        if (event >= 0) {
            r->event_at[event] = NEVER;
            run_event(r, (vrobot_nrf_event_t)event, first);
        } else {
            const vrobot_air_frame_t f = r->hearing[frame];
            r->hearing_at[frame] = NEVER;
            heard(r, &f, first);
        }
    }
    r->in_tick = 0;
    const uint64_t next = next_due(r);
    return next == NEVER ? 0u : next;
}

/* ---- registers ---- */

static void power(vrobot_nrf24l01_t *r, uint8_t was, uint8_t config)
{
    if (!(was & CONFIG_PWR_UP) && (config & CONFIG_PWR_UP)) {
        at(r, VROBOT_NRF_EV_STANDBY, r->avr->cycle + us_cycles(VROBOT_NRF_STANDBY_US));
    } else if ((was & CONFIG_PWR_UP) && !(config & CONFIG_PWR_UP)) {
        r->powered = 0u;                          /* power down: whatever was on air is abandoned */
        cancel_all(r);
    } else if ((was ^ config) & CONFIG_PRIM_RX) {
        r->mode = VROBOT_NRF_IDLE;                /* the role changed: from standby again */
        r->listen_from = r->avr->cycle + us_cycles(VROBOT_NRF_SETTLE_US);
    }
}

static void write_register(vrobot_nrf24l01_t *r, uint8_t reg, uint8_t k, uint8_t v)
{
    static const uint8_t writable[0x20] = {
        0x7F, 0x3F, 0x3F, 0x03, 0xFF, 0x7F, 0x3F, 0x70, 0x00, 0x00, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF,
        0xFF, 0x3F, 0x3F, 0x3F, 0x3F, 0x3F, 0x3F, 0x00, 0x00, 0x00, 0x00, 0x00, 0x3F, 0x07, 0x00, 0x00};
    if (reg == REG_RX_ADDR_P0 || reg == REG_RX_ADDR_P1 || reg == REG_TX_ADDR) {
        uint8_t *address = reg == REG_TX_ADDR ? r->tx_address : r->rx_address[reg - REG_RX_ADDR_P0];
        if (k < VROBOT_AIR_ADDRESS)
            address[k] = v;
        return;
    }
    if (k)
        return;                                   /* one-byte registers take the first byte */
    if (reg == REG_STATUS) {
        r->flags = (uint8_t)(r->flags & ~(v & STATUS_FLAGS));   /* a one clears */
        drive_irq(r);
        return;
    }
    const uint8_t was = r->reg[reg];
    r->reg[reg] = (uint8_t)((was & ~writable[reg]) | (v & writable[reg]));
    if (reg == REG_RF_CH)
        r->lost_count = 0u;                       /* writing RF_CH resets PLOS_CNT */
    if (reg == REG_CONFIG) {
        power(r, was, r->reg[reg]);
        drive_irq(r);                             /* the MASK_* bits */
    }
}

static uint8_t read_register(const vrobot_nrf24l01_t *r, uint8_t reg, uint8_t k)
{
    if (reg == REG_RX_ADDR_P0 || reg == REG_RX_ADDR_P1 || reg == REG_TX_ADDR) {
        const uint8_t *address = reg == REG_TX_ADDR ? r->tx_address : r->rx_address[reg - REG_RX_ADDR_P0];
        return k < VROBOT_AIR_ADDRESS ? address[k] : 0u;
    }
    switch (reg) {
    case REG_STATUS:
        return status_byte(r);
    case REG_OBSERVE_TX:
        return (uint8_t)(r->lost_count << 4 | r->retransmit_count);
    case REG_FIFO_STATUS:
        return (uint8_t)((r->rx.n == 0u ? 0x01u : 0u) | (r->rx.n == VROBOT_NRF_FIFO ? 0x02u : 0u)
                         | (r->tx.n == 0u ? 0x10u : 0u) | (r->tx.n == VROBOT_NRF_FIFO ? 0x20u : 0u));
    default:
        return r->reg[reg];
    }
}

/* ---- SPI ---- */

/* The answer to data byte k (k = 0 after the command byte) and what the byte does. */
static uint8_t data_byte(vrobot_nrf24l01_t *r, uint8_t k, uint8_t in)
{
    const uint8_t cmd = r->command;
    if (cmd < CMD_W_REGISTER)
        return read_register(r, cmd & 0x1Fu, k);
    if (cmd < CMD_ACTIVATE) {
        write_register(r, cmd & 0x1Fu, k, in);
        return 0u;
    }
    if (cmd == CMD_R_RX_PL_WID)
        return r->rx.n ? r->rx.length[0] : 0u;
    if (cmd == CMD_R_RX_PAYLOAD)
        return r->rx.n && k < r->rx.length[0] ? r->rx.data[0][k] : 0u;
    if (k < VROBOT_AIR_PAYLOAD)
        r->in[k] = in;                            /* a payload being written */
    return 0u;
}

static void command_byte(vrobot_nrf24l01_t *r, uint8_t cmd)
{
    r->command = cmd;
    if (cmd == CMD_FLUSH_TX) {
        r->tx.n = 0u;
        r->ack_payload_sent = 0u;
    } else if (cmd == CMD_FLUSH_RX) {
        r->rx.n = 0u;
    }
}

/* CSN rose after `bytes` data bytes: a written payload is taken, a read one popped. */
static void frame_end(vrobot_nrf24l01_t *r, uint8_t bytes)
{
    const uint8_t cmd = r->command, length = bytes < VROBOT_AIR_PAYLOAD ? bytes : (uint8_t)VROBOT_AIR_PAYLOAD;
    if (cmd == CMD_R_RX_PAYLOAD && bytes) {
        fifo_pop(&r->rx);
    } else if ((cmd == CMD_W_TX_PAYLOAD || cmd == CMD_W_TX_PAYLOAD_NOACK) && bytes && !prim_rx(r)) {
        const uint8_t no_ack = cmd == CMD_W_TX_PAYLOAD_NOACK && (r->reg[REG_FEATURE] & FEATURE_EN_DYN_ACK);
        fifo_push(&r->tx, r->in, length, 0u, no_ack);
        if (r->ce)
            ptx_settle(r, r->avr->cycle);         /* standby-II: CE already high */
    } else if ((cmd & 0xF8u) == CMD_W_ACK_PAYLOAD && (cmd & 7u) < 6u && bytes && prim_rx(r)) {
        fifo_push(&r->tx, r->in, length, (uint8_t)(cmd & 7u), 0u);
    }
}

static void mosi(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_nrf24l01_t *r = (vrobot_nrf24l01_t *)param;
    const uint8_t in = (uint8_t)value;
    (void)irq;
    if (r->absent || !r->selected || r->avr->cycle < us_cycles(VROBOT_NRF_POR_US))
        return;                                   /* MISO floats: the master reads 0x00 */
    uint8_t out;
    if (r->index == 0u) {
        out = status_byte(r);
        command_byte(r, in);
    } else {
        out = data_byte(r, (uint8_t)(r->index - 1u), in);
    }
    if (r->index < 0xFFu)
        r->index++;
    avr_raise_irq(r->miso, out);
}

static void csn_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_nrf24l01_t *r = (vrobot_nrf24l01_t *)param;
    (void)irq;
    if (!value) {
        r->selected = 1u;
        r->index = 0u;
        return;
    }
    if (r->selected && r->index && !r->absent)
        frame_end(r, (uint8_t)(r->index - 1u));
    r->selected = 0u;
}

static void ce_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_nrf24l01_t *r = (vrobot_nrf24l01_t *)param;
    const uint64_t now = r->avr->cycle;
    (void)irq;
    if (value && !r->ce) {
        r->ce = 1u;
        r->ce_rise = now;
        r->listen_from = now + us_cycles(VROBOT_NRF_SETTLE_US);
        if (!r->absent)
            ptx_settle(r, now);
    } else if (!value && r->ce) {
        r->ce = 0u;
        if (r->mode == VROBOT_NRF_TX_SETTLING && now - r->ce_rise < us_cycles(VROBOT_NRF_CE_PULSE_US)) {
            r->event_at[VROBOT_NRF_EV_TX_START] = NEVER;   /* too short a pulse: nothing sent */
            r->mode = VROBOT_NRF_IDLE;
            rearm(r);
        }
    }
}

/* An MCU reset cleared simavr's cycle timers: the radio (on its own supply) goes on. */
static void mcu_reset(avr_io_t *io)
{
    vrobot_nrf24l01_t *r = (vrobot_nrf24l01_t *)io;
    rearm(r);
}

static void power_on_reset(vrobot_nrf24l01_t *r)
{
    static const uint8_t reset_values[0x20] = {
        0x08, 0x3F, 0x03, 0x03, 0x03, 0x02, 0x0E, 0x00, 0x00, 0x00, 0x00, 0x00, 0xC3, 0xC4, 0xC5, 0xC6,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00};
    memcpy(r->reg, reset_values, sizeof r->reg);
    memset(r->rx_address[0], 0xE7, VROBOT_AIR_ADDRESS);
    memset(r->rx_address[1], 0xC2, VROBOT_AIR_ADDRESS);
    memset(r->tx_address, 0xE7, VROBOT_AIR_ADDRESS);
    for (int e = 0; e < VROBOT_NRF_EVENTS; e++)
        r->event_at[e] = NEVER;
    for (unsigned i = 0; i < VROBOT_NRF_HEARING; i++)
        r->hearing_at[i] = NEVER;
}

void vrobot_nrf24l01_attach(vrobot_nrf24l01_t *r, avr_t *avr, vrobot_air_t *air, int side)
{
    memset(r, 0, sizeof *r);
    r->avr = avr;
    r->air = air;
    r->side = side;
    power_on_reset(r);
    r->io.kind = "nrf24l01";
    r->io.reset = mcu_reset;
    avr_register_io(avr, &r->io);
    r->miso = avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_INPUT);
    r->irq_pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), IRQ_PIN);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT), mosi, r);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), CSN_PIN), csn_changed, r);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), CE_PIN), ce_changed, r);
    vrobot_air_join(air, side, r);
    drive_irq(r);
}

void vrobot_nrf24l01_unplug(vrobot_nrf24l01_t *r)
{
    r->absent = 1;
    r->powered = 0u;
    cancel_all(r);
    drive_irq(r);
}
