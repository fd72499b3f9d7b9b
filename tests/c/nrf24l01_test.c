/*
 * Host tests of the NRF24L01 driver (firmware/apps/patrol_robot/nrf24l01.c) against a byte-level
 * model of the part behind a fake robot_spi_transfer: its registers (with the 5-byte address
 * registers), the TX, RX and ACK-payload FIFOs (3 deep), STATUS and FIFO_STATUS bits, the IRQ
 * pin, CE, and an 'air' that acknowledges a PTX packet (with an ACK payload the test queued) or
 * drops a number of attempts (MAX_RT when it drops them all).  Time is a fake hal_cycles at
 * 16 MHz that every call moves on.
 *
 *   nrf24l01_test             every test
 *   nrf24l01_test NAME...     the named tests
 *   nrf24l01_test --list      the test names
 *
 * Each test prints "ok NAME" or "FAIL NAME: line N: ..." per failed check; exit status 1 on a
 * failure.  Run by tests/test_nrf24l01.py.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "it3_hal.h"
#include "robot_hal.h"
#include "nrf24l01.h"

#include "c_test.h"

#define CPU_HZ 16000000u
#define US(x) ((uint32_t)(x) * (CPU_HZ / 1000000u))
#define FIFO_DEPTH 3u
#define SPI_BYTE_CYCLES 32u             /* 8 bits at clk/4 */
#define ATTEMPT_CYCLES US(1000)         /* one attempt on the model's air (a packet and its ACK) */

/* ---- the model ---- */

typedef struct {
    uint8_t data[FIFO_DEPTH][NRF24L01_PAYLOAD];
    uint8_t width[FIFO_DEPTH];
    uint8_t n;
} fifo_t;

static struct {
    uint8_t present;                    /* 0: no part, MISO reads `floating` */
    uint8_t floating;                   /* 0x00 or 0xFF */
    uint8_t plain;                      /* 1: a plain nRF24L01: no 250 kbps, FEATURE locked until ACTIVATE */
    uint8_t activated, activates;
    uint8_t stuck;                      /* 1: a PTX packet never finishes */
    uint8_t spi_fail;                   /* 1: robot_spi_transfer times out */
    uint8_t regs[0x20];
    uint8_t rx_addr_p0[5], tx_addr[5];
    uint8_t status;                     /* RX_DR TX_DS MAX_RT */
    uint8_t observe;
    fifo_t tx, rx;                      /* on the PRX, tx holds the ACK payloads */
    uint8_t ce;
    uint32_t ce_rise;
    uint32_t short_pulses;              /* CE pulses under 10 us (no packet sent) */
    uint8_t sending;                    /* a PTX packet on the air ... */
    uint32_t done_at;                   /* ... finishing then */
    uint8_t drops;                      /* attempts the air drops (of the next packet) */
    uint8_t peer_ack[NRF24L01_PAYLOAD]; /* the PRX's ACK payload, sent with the next ACK */
    uint8_t peer_ack_ready;
    uint32_t on_air;                    /* packets acknowledged by the model's PRX */
    uint8_t last_air[NRF24L01_PAYLOAD];
    uint32_t acks_sent;                 /* PRX: ACK payloads that went out */
    uint8_t last_ack[NRF24L01_PAYLOAD];
    uint32_t transfers;                 /* robot_spi_transfer calls */
    uint32_t reg_writes_ce_high;        /* W_REGISTER (not STATUS) with CE high: the datasheet forbids it */
} m;

static uint32_t s_now;

uint32_t hal_cycles(void)
{
    s_now += 20u;
    return s_now;
}

uint32_t hal_cpu_hz(void)
{
    return CPU_HZ;
}

static void fifo_push(fifo_t *f, const uint8_t *data, uint8_t width)
{
    if (f->n == FIFO_DEPTH) return;
    memset(f->data[f->n], 0, NRF24L01_PAYLOAD);
    memcpy(f->data[f->n], data, width);
    f->width[f->n] = width;
    f->n++;
}

static void fifo_pop(fifo_t *f)
{
    uint8_t i;
    if (f->n == 0u) return;
    for (i = 1u; i < f->n; i++) {
        memcpy(f->data[i - 1u], f->data[i], NRF24L01_PAYLOAD);
        f->width[i - 1u] = f->width[i];
    }
    f->n--;
}

static uint8_t powered_prx(void) { return (m.regs[0] & 0x03u) == 0x03u; }
static uint8_t ack_payloads(void) { return (m.regs[0x1D] & 0x06u) == 0x06u && (m.regs[0x1C] & 1u); }

/* A PTX packet finishes when its time has come: acknowledged (with the peer's ACK payload) or MAX_RT. */
static void model_update(void)
{
    uint8_t arc = m.regs[4] & 0x0Fu;
    if (!m.sending || m.stuck || (int32_t)(s_now - m.done_at) < 0) return;
    m.sending = 0u;
    if (m.drops > arc) {
        m.status |= 0x10u;
        m.observe = (uint8_t)((((m.observe >> 4) + 1u) & 0x0Fu) << 4 | arc);
        m.drops = 0u;
        return;
    }
    m.observe = (uint8_t)((m.observe & 0xF0u) | m.drops);
    m.drops = 0u;
    memcpy(m.last_air, m.tx.data[0], NRF24L01_PAYLOAD);
    m.on_air++;
    fifo_pop(&m.tx);
    m.status |= 0x20u;
    if (m.peer_ack_ready && ack_payloads()) {
        fifo_push(&m.rx, m.peer_ack, NRF24L01_PAYLOAD);
        m.peer_ack_ready = 0u;
        m.status |= 0x40u;
    }
}

static uint8_t status_byte(void)
{
    uint8_t pipe = m.rx.n ? 0u : 7u;
    return (uint8_t)(m.status | (uint8_t)(pipe << 1) | (m.tx.n == FIFO_DEPTH ? 1u : 0u));
}

static uint8_t reg_read(uint8_t reg, uint8_t k)
{
    switch (reg) {
    case 0x07: return status_byte();
    case 0x08: return m.observe;
    case 0x0A: return m.rx_addr_p0[k % 5u];
    case 0x10: return m.tx_addr[k % 5u];
    case 0x17:
        return (uint8_t)((m.rx.n == 0u ? 0x01u : 0u) | (m.rx.n == FIFO_DEPTH ? 0x02u : 0u) |
                         (m.tx.n == 0u ? 0x10u : 0u) | (m.tx.n == FIFO_DEPTH ? 0x20u : 0u));
    default: return m.regs[reg];
    }
}

static void reg_write(uint8_t reg, uint8_t k, uint8_t v)
{
    static const uint8_t writable[0x20] = {
        0x7F, 0x3F, 0x3F, 0x03, 0xFF, 0x7F, 0x3F, 0x70, 0x00, 0x00, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF,
        0xFF, 0x3F, 0x3F, 0x3F, 0x3F, 0x3F, 0x3F, 0x00, 0, 0, 0, 0, 0x3F, 0x07, 0, 0};
    uint8_t mask = writable[reg];
    if (reg != 0x07 && m.ce) m.reg_writes_ce_high++;
    if (m.plain && reg == 0x06) mask = (uint8_t)(mask & ~0x20u);          /* no RF_DR_LOW */
    if (m.plain && !m.activated && (reg == 0x1C || reg == 0x1D)) mask = 0u;
    switch (reg) {
    case 0x07: m.status &= (uint8_t)~(v & 0x70u); return;                 /* 1 clears */
    case 0x0A: m.rx_addr_p0[k % 5u] = v; return;
    case 0x10: m.tx_addr[k % 5u] = v; return;
    default: m.regs[reg] = (uint8_t)((m.regs[reg] & ~mask) | (v & mask)); return;
    }
}

/* The part's answer to one CSN frame.  tx and rx may be the same buffer, as on the boards: the frame
 * is copied in first. */
int8_t robot_spi_transfer(const uint8_t *tx_in, uint8_t *rx, uint8_t len)
{
    uint8_t tx[1u + NRF24L01_PAYLOAD], cmd, k;
    m.transfers++;
    s_now += (uint32_t)len * SPI_BYTE_CYCLES;
    if (m.spi_fail) return ROBOT_SPI_TIMEOUT;
    if (len > sizeof tx) {
        printf("model: a frame of %u bytes\n", (unsigned)len);
        return ROBOT_SPI_TIMEOUT;
    }
    memcpy(tx, tx_in, len);
    if (!m.present) {
        if (rx != NULL) memset(rx, m.floating, len);
        return ROBOT_SPI_OK;
    }
    model_update();
    if (len == 0u) return ROBOT_SPI_OK;
    cmd = tx[0];
    rx[0] = status_byte();
    for (k = 1u; k < len; k++) rx[k] = 0u;
    if (cmd < 0x20u) {
        for (k = 1u; k < len; k++) rx[k] = reg_read(cmd & 0x1Fu, (uint8_t)(k - 1u));
    } else if (cmd < 0x40u) {
        for (k = 1u; k < len; k++) reg_write(cmd & 0x1Fu, (uint8_t)(k - 1u), tx[k]);
    } else if (cmd == 0x60u) {
        if (len > 1u) rx[1] = m.rx.n ? m.rx.width[0] : 0u;
    } else if (cmd == 0x61u) {
        for (k = 1u; k < len; k++) rx[k] = m.rx.n ? m.rx.data[0][k - 1u] : 0u;
        if (len != 1u + NRF24L01_PAYLOAD) printf("model: R_RX_PAYLOAD of %u bytes\n", (unsigned)(len - 1u));
        fifo_pop(&m.rx);
    } else if (cmd == 0xA0u || cmd == 0xA8u) {
        if (cmd == 0xA0u && powered_prx()) printf("model: W_TX_PAYLOAD on the PRX\n");
        fifo_push(&m.tx, tx + 1, (uint8_t)(len - 1u));
    } else if (cmd == 0xE1u) {
        m.tx.n = 0u;
    } else if (cmd == 0xE2u) {
        m.rx.n = 0u;
    } else if (cmd == 0x50u && len == 2u && tx[1] == 0x73u) {
        m.activates++;
        if (m.plain) m.activated = (uint8_t)!m.activated;
    }
    return ROBOT_SPI_OK;
}

void robot_radio_ce(uint8_t on)
{
    s_now += 4u;
    if (on && !m.ce) m.ce_rise = s_now;
    if (!on && m.ce) {
        uint8_t ptx_up = (m.regs[0] & 0x03u) == 0x02u;
        if (s_now - m.ce_rise < US(10)) {
            m.short_pulses++;
        } else if (ptx_up && m.tx.n && !m.sending) {
            m.sending = 1u;
            m.done_at = s_now + (uint32_t)(m.drops + 1u) * ATTEMPT_CYCLES;
        }
    }
    m.ce = on ? 1u : 0u;
}

uint8_t robot_radio_irq(void)
{
    s_now += 4u;
    model_update();
    return (uint8_t)((m.status & 0x70u & ~m.regs[0]) != 0u);
}

/* The model's PTX sends a packet of `width` bytes to the driver's PRX (listening: powered, CE high);
 * the PRX's first ACK payload goes back with the acknowledgement, and then TX_DS is set (datasheet:
 * on the PRX, TX_DS means an ACK payload was sent). */
static void air_packet(const uint8_t *data, uint8_t width)
{
    if (!powered_prx() || !m.ce) return;
    fifo_push(&m.rx, data, width);
    m.status |= 0x40u;
    if (m.tx.n && ack_payloads()) {
        memcpy(m.last_ack, m.tx.data[0], NRF24L01_PAYLOAD);
        m.acks_sent++;
        fifo_pop(&m.tx);
        m.status |= 0x20u;
    }
}

static void model_reset(void)
{
    static const uint8_t junk[NRF24L01_PAYLOAD] = {0xEEu};
    memset(&m, 0, sizeof m);
    m.present = 1u;
    m.regs[0x00] = 0x08u;
    m.regs[0x01] = 0x3Fu;
    m.regs[0x02] = 0x03u;
    m.regs[0x03] = 0x03u;
    m.regs[0x04] = 0x03u;
    m.regs[0x05] = 0x02u;
    m.regs[0x06] = 0x0Fu;
    memset(m.rx_addr_p0, 0xE7, 5);
    memset(m.tx_addr, 0xE7, 5);
    fifo_push(&m.tx, junk, NRF24L01_PAYLOAD);      /* left over from before a reset of the MCU */
    fifo_push(&m.rx, junk, NRF24L01_PAYLOAD);
    m.status = 0x70u;
}

/* ---- the tests ---- */


static nrf24l01_config_t config(uint8_t role)
{
    nrf24l01_config_t c = {NRF24L01_PTX, 76u, NRF24L01_1MBPS, 3u, 15u, 2u, 0u, {0xC2u, 0x11u, 0x5Au, 0x3Du, 0x91u}};
    c.role = role;
    return c;
}

static void payload(uint8_t *p, uint8_t seed)
{
    uint8_t i;
    for (i = 0u; i < NRF24L01_PAYLOAD; i++) p[i] = (uint8_t)(seed + 7u * i);
}

/* poll_tx until it is not BUSY (bounded by 1 s of the fake clock); *polls the BUSY answers. */
static int8_t poll_until_done(uint32_t *polls)
{
    uint32_t start = s_now;
    int8_t rc;
    *polls = 0u;
    while ((rc = nrf24l01_poll_tx()) == NRF24L01_BUSY && s_now - start < CPU_HZ) {
        (*polls)++;
        s_now += US(100);
    }
    return rc;
}

static void test_init_registers(void)
{
    static const uint8_t rates[3] = {NRF24L01_250KBPS, NRF24L01_1MBPS, NRF24L01_2MBPS};
    static const uint8_t rf_setup[3] = {0x26u, 0x06u, 0x0Eu};
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t i;
    for (i = 0u; i < 3u; i++) {
        uint32_t t0;
        int8_t rc;
        model_reset();
        c.rate = rates[i];
        c.retry_delay = 5u;
        t0 = s_now;
        rc = nrf24l01_init(&c);
        CHECK(rc == NRF24L01_OK, "init returned %d", rc);
        CHECK(m.regs[0x00] == 0x0Eu, "CONFIG %02X, not EN_CRC | CRCO | PWR_UP (PTX)", m.regs[0x00]);
        CHECK(m.regs[0x01] == 0x01u && m.regs[0x02] == 0x01u, "EN_AA %02X EN_RXADDR %02X", m.regs[1], m.regs[2]);
        CHECK(m.regs[0x03] == 0x03u, "SETUP_AW %02X", m.regs[3]);
        CHECK(m.regs[0x04] == 0x5Fu, "SETUP_RETR %02X, not ARD 5 ARC 15", m.regs[4]);
        CHECK(m.regs[0x05] == 76u, "RF_CH %u", m.regs[5]);
        CHECK(m.regs[0x06] == rf_setup[i], "RF_SETUP %02X at rate %u, not %02X", m.regs[6], rates[i], rf_setup[i]);
        CHECK(memcmp(m.tx_addr, c.address, 5) == 0 && memcmp(m.rx_addr_p0, c.address, 5) == 0,
              "TX_ADDR / RX_ADDR_P0 not the address");
        CHECK(m.regs[0x11] == 32u, "RX_PW_P0 %u", m.regs[0x11]);
        CHECK(m.regs[0x1D] == 0x06u && m.regs[0x1C] == 0x01u, "FEATURE %02X DYNPD %02X", m.regs[0x1D], m.regs[0x1C]);
        CHECK(m.tx.n == 0u && m.rx.n == 0u, "FIFOs not flushed: tx %u rx %u", m.tx.n, m.rx.n);
        CHECK(m.status == 0u, "STATUS flags %02X not cleared", m.status);
        CHECK(!m.ce && m.activates == 0u, "PTX: CE %u, ACTIVATEs %u", m.ce, m.activates);
        CHECK(s_now - t0 >= US(4500) && s_now - t0 < US(20000), "init took %lu cycles: not the power-up wait",
              (unsigned long)(s_now - t0));
    }
}

static void test_init_prx(void)
{
    nrf24l01_config_t c = config(NRF24L01_PRX);
    int8_t rc;
    model_reset();
    rc = nrf24l01_init(&c);
    CHECK(rc == NRF24L01_OK, "init returned %d", rc);
    CHECK(m.regs[0x00] == 0x0Fu, "CONFIG %02X, not EN_CRC | CRCO | PWR_UP | PRIM_RX", m.regs[0x00]);
    CHECK(m.ce == 1u, "the PRX not listening (CE low)");
    CHECK(m.reg_writes_ce_high == 0u, "%lu registers written with CE high", (unsigned long)m.reg_writes_ce_high);
    CHECK(nrf24l01_send((const uint8_t *)m.peer_ack) == NRF24L01_ERR_STATE, "send on the PRX accepted");
}

static void test_missing_part(void)
{
    static const uint8_t floating[2] = {0x00u, 0xFFu};
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t i;
    for (i = 0u; i < 2u; i++) {
        uint32_t t0;
        int8_t rc;
        model_reset();
        m.present = 0u;
        m.floating = floating[i];
        t0 = s_now;
        rc = nrf24l01_init(&c);
        CHECK(rc == NRF24L01_ERR_MISSING, "MISO %02X: init returned %d", floating[i], rc);
        CHECK(s_now - t0 >= US(100000) && s_now - t0 < US(150000), "MISO %02X: gave up after %lu cycles, not ~100 ms",
              floating[i], (unsigned long)(s_now - t0));
        CHECK(nrf24l01_send(m.peer_ack) == NRF24L01_ERR_STATE && nrf24l01_poll_tx() == NRF24L01_ERR_STATE,
              "send/poll accepted after a failed init");
    }
}

static void test_plain_nrf24l01(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    int8_t rc;
    model_reset();
    m.plain = 1u;
    rc = nrf24l01_init(&c);
    CHECK(rc == NRF24L01_OK, "1 Mbps on a plain nRF24L01: %d", rc);
    CHECK(m.activates == 1u && m.regs[0x1D] == 0x06u, "ACTIVATEs %u, FEATURE %02X", m.activates, m.regs[0x1D]);
    model_reset();
    m.plain = 1u;
    c.rate = NRF24L01_250KBPS;
    c.retry_delay = 5u;
    rc = nrf24l01_init(&c);
    CHECK(rc == NRF24L01_ERR_MISSING, "250 kbps on a plain nRF24L01 (RF_DR_LOW does not hold): %d", rc);
}

static void test_bad_config(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    model_reset();
    c.channel = 126u;
    CHECK(nrf24l01_init(&c) == NRF24L01_ERR_CONFIG, "channel 126 accepted");
    c = config(NRF24L01_PTX);
    c.rate = NRF24L01_250KBPS;
    c.retry_delay = 4u;                                /* 1250 us: a 32-byte ACK payload does not fit */
    CHECK(nrf24l01_init(&c) == NRF24L01_ERR_CONFIG, "ARD 1250 us at 250 kbps accepted");
    c = config(NRF24L01_PTX);
    c.retransmits = 16u;
    CHECK(nrf24l01_init(&c) == NRF24L01_ERR_CONFIG, "16 retransmits accepted");
    CHECK(m.transfers == 0u, "a bad configuration reached the part");
}

static void test_send_sent(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t p[NRF24L01_PAYLOAD];
    uint32_t polls;
    int8_t rc;
    model_reset();
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    CHECK(nrf24l01_poll_tx() == NRF24L01_IDLE, "poll with nothing sent not IDLE");
    payload(p, 3u);
    rc = nrf24l01_send(p);
    CHECK(rc == NRF24L01_OK, "send returned %d", rc);
    CHECK(m.short_pulses == 0u && m.sending, "the CE pulse did not start the packet (short pulses %lu)",
          (unsigned long)m.short_pulses);
    CHECK(nrf24l01_send(p) == NRF24L01_ERR_STATE, "a second send while in flight accepted");
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_SENT, "poll returned %d", rc);
    CHECK(polls > 0u, "poll_tx did not answer BUSY while the packet was on the air");
    CHECK(m.on_air == 1u && memcmp(m.last_air, p, sizeof p) == 0, "the payload on the air is not the one sent");
    CHECK((m.status & 0x20u) == 0u, "TX_DS not cleared");
    CHECK(nrf24l01_counters()->sent == 1u && nrf24l01_counters()->retransmits == 0u, "counters");
    CHECK(nrf24l01_poll_tx() == NRF24L01_IDLE, "poll after SENT not IDLE");
}

static void test_send_retransmits(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t p[NRF24L01_PAYLOAD];
    uint32_t polls;
    int8_t rc;
    model_reset();
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    payload(p, 9u);
    m.drops = 3u;
    CHECK(nrf24l01_send(p) == NRF24L01_OK, "send");
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_SENT, "poll returned %d", rc);
    m.drops = 5u;
    CHECK(nrf24l01_send(p) == NRF24L01_OK, "send 2");
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_SENT, "poll 2 returned %d", rc);
    CHECK(nrf24l01_counters()->sent == 2u && nrf24l01_counters()->retransmits == 8u,
          "sent %lu retransmits %lu, not 2 and 3 + 5", (unsigned long)nrf24l01_counters()->sent,
          (unsigned long)nrf24l01_counters()->retransmits);
}

static void test_send_lost(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t p[NRF24L01_PAYLOAD];
    uint32_t polls;
    int8_t rc;
    model_reset();
    c.retransmits = 4u;
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    payload(p, 1u);
    m.drops = 5u;                                      /* the first attempt and all 4 retransmits */
    CHECK(nrf24l01_send(p) == NRF24L01_OK, "send");
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_LOST, "poll returned %d", rc);
    CHECK(m.tx.n == 0u, "the lost payload left in the TX FIFO");
    CHECK((m.status & 0x10u) == 0u, "MAX_RT not cleared (the part sends nothing more while it is set)");
    CHECK(nrf24l01_counters()->lost == 1u && nrf24l01_counters()->retransmits == 4u && nrf24l01_counters()->sent == 0u,
          "lost %lu retransmits %lu", (unsigned long)nrf24l01_counters()->lost,
          (unsigned long)nrf24l01_counters()->retransmits);
    payload(p, 2u);
    CHECK(nrf24l01_send(p) == NRF24L01_OK, "send after a loss");
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_SENT && memcmp(m.last_air, p, sizeof p) == 0, "the next packet: %d", rc);
}

static void test_stuck_part(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t p[NRF24L01_PAYLOAD];
    uint32_t polls, t0, bound = US(16u * (3u * 250u + 2000u) + 1000u);
    int8_t rc;
    model_reset();
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    payload(p, 1u);
    m.stuck = 1u;
    CHECK(nrf24l01_send(p) == NRF24L01_OK, "send");
    t0 = s_now;
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_ERR_TIMEOUT, "poll on a stuck part returned %d", rc);
    CHECK(s_now - t0 > bound && s_now - t0 < bound + US(1000), "gave up after %lu cycles, the bound is %lu",
          (unsigned long)(s_now - t0), (unsigned long)bound);
    CHECK(m.tx.n == 0u && nrf24l01_poll_tx() == NRF24L01_IDLE, "the stuck packet not flushed / still in flight");
}

static void test_spi_error(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t p[NRF24L01_PAYLOAD] = {0u};
    model_reset();
    m.spi_fail = 1u;
    CHECK(nrf24l01_init(&c) == NRF24L01_ERR_SPI, "init on a stuck SPI");
    model_reset();
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    m.spi_fail = 1u;
    CHECK(nrf24l01_send(p) == NRF24L01_ERR_SPI, "send on a stuck SPI");
    CHECK(nrf24l01_receive(p) == NRF24L01_ERR_SPI, "receive on a stuck SPI");
}

static void test_ack_payload(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t p[NRF24L01_PAYLOAD], got[NRF24L01_PAYLOAD];
    uint32_t polls;
    int8_t rc;
    model_reset();
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    CHECK(nrf24l01_receive(got) == 0, "a payload before anything came");
    payload(m.peer_ack, 0x40u);
    m.peer_ack_ready = 1u;
    payload(p, 5u);
    CHECK(nrf24l01_send(p) == NRF24L01_OK, "send");
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_SENT, "poll returned %d", rc);
    memset(got, 0, sizeof got);
    rc = nrf24l01_receive(got);
    CHECK(rc == 1 && memcmp(got, m.peer_ack, sizeof got) == 0, "the ACK payload not received: %d", rc);
    CHECK(nrf24l01_receive(got) == 0, "a second payload out of one");
    CHECK((m.status & 0x40u) == 0u, "RX_DR not cleared");
    CHECK(nrf24l01_counters()->received == 1u, "received %lu", (unsigned long)nrf24l01_counters()->received);
}

static void test_prx_receive(void)
{
    nrf24l01_config_t c = config(NRF24L01_PRX);
    uint8_t p[3][NRF24L01_PAYLOAD], got[NRF24L01_PAYLOAD], ack[NRF24L01_PAYLOAD];
    uint8_t i;
    int8_t rc;
    model_reset();
    c.use_irq = 1u;
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    payload(ack, 0x80u);
    CHECK(nrf24l01_queue_ack(ack) == NRF24L01_OK, "queue_ack");
    for (i = 0u; i < 3u; i++) {
        payload(p[i], (uint8_t)(10u * i));
        air_packet(p[i], NRF24L01_PAYLOAD);
    }
    CHECK(m.acks_sent == 1u && memcmp(m.last_ack, ack, sizeof ack) == 0, "the ACK payload did not go out");
    for (i = 0u; i < 3u; i++) {
        memset(got, 0, sizeof got);
        rc = nrf24l01_receive(got);
        CHECK(rc == 1 && memcmp(got, p[i], sizeof got) == 0, "packet %u: %d", i, rc);
    }
    CHECK(nrf24l01_receive(got) == 0, "a fourth packet out of three");
    {
        uint32_t before = m.transfers;
        CHECK(nrf24l01_receive(got) == 0 && m.transfers == before, "IRQ high and the FIFO empty: SPI used");
    }
    CHECK(nrf24l01_counters()->received == 3u, "received %lu", (unsigned long)nrf24l01_counters()->received);
    CHECK(m.ce == 1u, "the PRX stopped listening");
}

static void test_bad_width(void)
{
    nrf24l01_config_t c = config(NRF24L01_PRX);
    uint8_t p[NRF24L01_PAYLOAD], got[NRF24L01_PAYLOAD];
    int8_t rc;
    model_reset();
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    payload(p, 0x33u);
    air_packet(p, 20u);
    rc = nrf24l01_receive(got);
    CHECK(rc == 0 && m.rx.n == 0u, "a 20-byte payload: %d, RX FIFO %u", rc, m.rx.n);
    CHECK(nrf24l01_counters()->dropped == 1u && nrf24l01_counters()->received == 0u, "dropped %lu",
          (unsigned long)nrf24l01_counters()->dropped);
    air_packet(p, NRF24L01_PAYLOAD);
    rc = nrf24l01_receive(got);
    CHECK(rc == 1 && memcmp(got, p, sizeof got) == 0, "the next 32-byte payload: %d", rc);
}

static void test_irq_polling(void)
{
    nrf24l01_config_t c = config(NRF24L01_PTX);
    uint8_t p[NRF24L01_PAYLOAD];
    uint32_t polls, before;
    int8_t rc;
    model_reset();
    c.use_irq = 1u;
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    payload(p, 1u);
    m.drops = 2u;
    CHECK(nrf24l01_send(p) == NRF24L01_OK, "send");
    before = m.transfers;
    CHECK(nrf24l01_poll_tx() == NRF24L01_BUSY && m.transfers == before, "IRQ high: poll_tx used the SPI");
    rc = poll_until_done(&polls);
    CHECK(rc == NRF24L01_SENT && nrf24l01_counters()->retransmits == 2u, "poll returned %d", rc);
    CHECK(m.transfers - before <= 4u, "%lu SPI transfers for one packet's polls", (unsigned long)(m.transfers - before));
}

static void test_flush_ack(void)
{
    nrf24l01_config_t c = config(NRF24L01_PRX);
    uint8_t old[NRF24L01_PAYLOAD], newer[NRF24L01_PAYLOAD], p[NRF24L01_PAYLOAD], got[NRF24L01_PAYLOAD];
    model_reset();
    CHECK(nrf24l01_flush_ack() == NRF24L01_ERR_STATE, "flush_ack before init accepted");
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "init");
    payload(old, 0x10u);
    payload(newer, 0x20u);
    payload(p, 0x30u);
    CHECK(nrf24l01_queue_ack(old) == NRF24L01_OK && nrf24l01_queue_ack(old) == NRF24L01_OK, "queue_ack");
    CHECK(nrf24l01_flush_ack() == NRF24L01_OK && m.tx.n == 0u, "flush_ack: %u ACK payloads left", m.tx.n);
    CHECK(nrf24l01_queue_ack(newer) == NRF24L01_OK, "queue_ack after the flush");
    air_packet(p, NRF24L01_PAYLOAD);
    CHECK(m.acks_sent == 1u && memcmp(m.last_ack, newer, sizeof newer) == 0, "the ACK payload sent is not the new one");
    CHECK(nrf24l01_receive(got) == 1 && memcmp(got, p, sizeof got) == 0, "the packet not received");
    air_packet(p, NRF24L01_PAYLOAD);
    CHECK(m.acks_sent == 1u, "an ACK payload after the only one went out");
    model_reset();
    c = config(NRF24L01_PTX);
    CHECK(nrf24l01_init(&c) == NRF24L01_OK, "PTX init");
    CHECK(nrf24l01_flush_ack() == NRF24L01_ERR_STATE, "flush_ack on the PTX accepted");
}

static void test_retry_init(void)
{
    nrf24l01_config_t c = config(NRF24L01_PRX);
    uint32_t t0;
    int8_t rc;
    model_reset();
    m.present = 0u;
    m.floating = 0xFFu;
    t0 = s_now;
    rc = nrf24l01_retry_init(&c);
    CHECK(rc == NRF24L01_ERR_MISSING, "retry_init with no part returned %d", rc);
    CHECK(s_now - t0 < US(1000), "retry_init with no part took %lu cycles, not one look",
          (unsigned long)(s_now - t0));
    CHECK(nrf24l01_flush_ack() == NRF24L01_ERR_STATE, "flush_ack accepted after a failed retry");
    m.present = 1u;
    t0 = s_now;
    rc = nrf24l01_retry_init(&c);
    CHECK(rc == NRF24L01_OK, "retry_init with the part returned %d", rc);
    CHECK(m.regs[0x00] == 0x0Fu && m.ce == 1u && m.tx.n == 0u, "CONFIG %02X CE %u TX FIFO %u after retry_init",
          m.regs[0x00], m.ce, m.tx.n);
    CHECK(s_now - t0 >= US(4500) && s_now - t0 < US(20000), "retry_init took %lu cycles: not the power-up wait",
          (unsigned long)(s_now - t0));
}

static const c_test_t s_tests[] = {
    {"init_registers", test_init_registers},
    {"init_prx", test_init_prx},
    {"missing_part", test_missing_part},
    {"plain_nrf24l01", test_plain_nrf24l01},
    {"bad_config", test_bad_config},
    {"send_sent", test_send_sent},
    {"send_retransmits", test_send_retransmits},
    {"send_lost", test_send_lost},
    {"stuck_part", test_stuck_part},
    {"spi_error", test_spi_error},
    {"ack_payload", test_ack_payload},
    {"prx_receive", test_prx_receive},
    {"bad_width", test_bad_width},
    {"irq_polling", test_irq_polling},
    {"flush_ack", test_flush_ack},
    {"retry_init", test_retry_init},
};

int main(int argc, char **argv)
{
    return c_test_main(s_tests, sizeof s_tests / sizeof s_tests[0], NULL, argc, argv);
}
