/*
 * NRF24L01(+) driver (nrf24l01.h has the API and the PTX/PRX scheme).  Register and command
 * numbers: the nRF24L01+ product specification v1.0, sections 8 and 9.
 */
#include <stddef.h>
#include <stdint.h>

#include "it3_hal.h"
#include "robot_hal.h"
#include "nrf24l01.h"

/* ---- commands and registers ---- */
#define CMD_R_REGISTER    0x00u
#define CMD_W_REGISTER    0x20u
#define CMD_R_RX_PL_WID   0x60u
#define CMD_R_RX_PAYLOAD  0x61u
#define CMD_W_TX_PAYLOAD  0xA0u
#define CMD_W_ACK_PAYLOAD 0xA8u       /* | pipe */
#define CMD_FLUSH_TX      0xE1u
#define CMD_FLUSH_RX      0xE2u
#define CMD_ACTIVATE      0x50u       /* plain nRF24L01: followed by 0x73, unlocks FEATURE and DYNPD */
#define CMD_NOP           0xFFu
#define ACTIVATE_KEY      0x73u

#define REG_CONFIG      0x00u
#define REG_EN_AA       0x01u
#define REG_EN_RXADDR   0x02u
#define REG_SETUP_AW    0x03u
#define REG_SETUP_RETR  0x04u
#define REG_RF_CH       0x05u
#define REG_RF_SETUP    0x06u
#define REG_STATUS      0x07u
#define REG_OBSERVE_TX  0x08u
#define REG_RX_ADDR_P0  0x0Au
#define REG_TX_ADDR     0x10u
#define REG_RX_PW_P0    0x11u
#define REG_FIFO_STATUS 0x17u
#define REG_DYNPD       0x1Cu
#define REG_FEATURE     0x1Du

#define CONFIG_PRIM_RX  0x01u
#define CONFIG_PWR_UP   0x02u
#define CONFIG_CRCO     0x04u         /* 2-byte CRC */
#define CONFIG_EN_CRC   0x08u
#define STATUS_MAX_RT   0x10u
#define STATUS_TX_DS    0x20u
#define STATUS_RX_DR    0x40u
#define FIFO_RX_EMPTY   0x01u
#define SETUP_AW_5      0x03u
#define RF_DR_LOW       0x20u
#define RF_DR_HIGH      0x08u
#define FEATURE_EN_DPL     0x04u
#define FEATURE_EN_ACK_PAY 0x02u
#define PIPE0           0x01u

#define POWER_ON_US     100000u       /* power-on reset (datasheet 6.1.7: 100 ms) */
#define POWER_UP_US     5000u         /* power down -> standby, Tpd2stby with the slowest crystal: 4.5 ms */
#define CE_PULSE_US     15u           /* >= 10 us starts a PTX packet */

typedef struct {
    uint8_t ready;                    /* nrf24l01_init succeeded */
    uint8_t role, use_irq;
    uint8_t in_flight;                /* a send not yet answered by poll_tx */
    uint8_t rx_more;                  /* the last receive took a payload: the FIFO may hold more */
    uint32_t sent_at;                 /* hal_cycles of the send */
    uint32_t tx_bound;                /* cycles after which a send without TX_DS or MAX_RT is an error */
    nrf24l01_counters_t counters;
} nrf24l01_state_t;

static nrf24l01_state_t s_radio;

static uint32_t cycles_us(uint32_t us)
{
    return us * (hal_cpu_hz() / 1000000u);
}

static void wait_us(uint32_t us)
{
    uint32_t start = hal_cycles(), n = cycles_us(us);
    while ((uint32_t)(hal_cycles() - start) < n) {
    }
}

/* One command: cmd, then len bytes of data out (data == NULL: NOPs), the answer into in (may be
 * NULL).  *status gets the STATUS byte every command returns first (may be NULL). */
static int8_t command(uint8_t cmd, const uint8_t *data, uint8_t *in, uint8_t len, uint8_t *status)
{
    uint8_t frame[1u + NRF24L01_PAYLOAD];     /* out and in at once: each byte is sent before its answer lands */
    uint8_t i;
    frame[0] = cmd;
    for (i = 0u; i < len; i++) frame[1u + i] = data != NULL ? data[i] : CMD_NOP;
    if (robot_spi_transfer(frame, frame, (uint8_t)(len + 1u)) < 0) return NRF24L01_ERR_SPI;
    if (status != NULL) *status = frame[0];
    for (i = 0u; i < len && in != NULL; i++) in[i] = frame[1u + i];
    return NRF24L01_OK;
}

static int8_t read_reg(uint8_t reg, uint8_t *value)
{
    return command((uint8_t)(CMD_R_REGISTER | reg), NULL, value, 1u, NULL);
}

static int8_t write_reg(uint8_t reg, uint8_t value)
{
    return command((uint8_t)(CMD_W_REGISTER | reg), &value, NULL, 1u, NULL);
}

/* Write len bytes to reg and read them back: a missing part (0x00 / 0xFF) or one that does not
 * keep the value is NRF24L01_ERR_MISSING. */
static int8_t write_checked(uint8_t reg, const uint8_t *value, uint8_t len)
{
    uint8_t back[NRF24L01_ADDRESS];
    uint8_t i;
    int8_t rc = command((uint8_t)(CMD_W_REGISTER | reg), value, NULL, len, NULL);
    if (rc == NRF24L01_OK) rc = command((uint8_t)(CMD_R_REGISTER | reg), NULL, back, len, NULL);
    for (i = 0u; i < len && rc == NRF24L01_OK; i++) {
        if (back[i] != value[i]) rc = NRF24L01_ERR_MISSING;
    }
    return rc;
}

static int8_t write_checked1(uint8_t reg, uint8_t value)
{
    return write_checked(reg, &value, 1u);
}

/* FEATURE (dynamic payloads, ACK payloads) and DYNPD pipe 0.  A plain nRF24L01 ignores them until
 * ACTIVATE; sent only when the first write did not hold (a second ACTIVATE would lock them again). */
static int8_t enable_ack_payloads(void)
{
    int8_t rc = write_checked1(REG_FEATURE, (uint8_t)(FEATURE_EN_DPL | FEATURE_EN_ACK_PAY));
    if (rc == NRF24L01_ERR_MISSING) {
        uint8_t key = ACTIVATE_KEY;
        rc = command(CMD_ACTIVATE, &key, NULL, 1u, NULL);
        if (rc == NRF24L01_OK) rc = write_checked1(REG_FEATURE, (uint8_t)(FEATURE_EN_DPL | FEATURE_EN_ACK_PAY));
    }
    if (rc == NRF24L01_OK) rc = write_checked1(REG_DYNPD, PIPE0);
    return rc;
}

static int8_t config_valid(const nrf24l01_config_t *c)
{
    uint8_t min_ard = c->rate == NRF24L01_250KBPS ? 5u : 1u;   /* 1500 us / 500 us */
    if (c->role > NRF24L01_PRX || c->channel > 125u || c->rate > NRF24L01_2MBPS || c->power > 3u ||
        c->retransmits > 15u || c->retry_delay > 15u || c->retry_delay < min_ard)
        return NRF24L01_ERR_CONFIG;
    return NRF24L01_OK;
}

/* Bounded wait (up to wait_us, at least one look) for an answer after the power-on reset: CONFIG
 * reads anything but what a missing part's MISO gives (0x00 or 0xFF: CONFIG's reset value is 0x08,
 * its bit 7 always 0). */
static int8_t wait_for_part(uint32_t wait_us)
{
    uint32_t start = hal_cycles(), bound = cycles_us(wait_us), elapsed;
    do {
        uint8_t config = 0u;
        elapsed = (uint32_t)(hal_cycles() - start);
        if (read_reg(REG_CONFIG, &config) != NRF24L01_OK) return NRF24L01_ERR_SPI;
        if (config != 0x00u && config != 0xFFu) return NRF24L01_OK;
    } while (elapsed < bound);
    return NRF24L01_ERR_MISSING;
}

/* nrf24l01_init and nrf24l01_retry_init: the part looked for during power_on_us, then set up. */
static int8_t init_part(const nrf24l01_config_t *config, uint32_t power_on_us)
{
    static const uint8_t rf_rate[3] = {RF_DR_LOW, 0u, RF_DR_HIGH};
    uint8_t base = (uint8_t)(CONFIG_EN_CRC | CONFIG_CRCO | (config->role == NRF24L01_PRX ? CONFIG_PRIM_RX : 0u));
    /* the one-byte registers, each written and read back (CONFIG first: powered down meanwhile) */
    const uint8_t setup[8][2] = {
        {REG_CONFIG, base},
        {REG_EN_AA, PIPE0},
        {REG_EN_RXADDR, PIPE0},
        {REG_SETUP_AW, SETUP_AW_5},
        {REG_SETUP_RETR, (uint8_t)((config->retry_delay << 4) | config->retransmits)},
        {REG_RF_CH, config->channel},
        {REG_RF_SETUP, (uint8_t)(rf_rate[config->rate % 3u] | (config->power << 1))},  /* % 3: read before the check */
        {REG_RX_PW_P0, NRF24L01_PAYLOAD},
    };
    static const uint8_t address_regs[2] = {REG_TX_ADDR, REG_RX_ADDR_P0};   /* the same: ACKs come on pipe 0 */
    static const uint8_t flushes[2] = {CMD_FLUSH_TX, CMD_FLUSH_RX};
    uint8_t status = 0u, i;
    int8_t rc = config_valid(config);
    s_radio.ready = 0u;
    s_radio.in_flight = 0u;
    s_radio.rx_more = 0u;
    s_radio.counters = (nrf24l01_counters_t){0u, 0u, 0u, 0u, 0u};
    if (rc != NRF24L01_OK) return rc;
    robot_radio_ce(0u);
    rc = wait_for_part(power_on_us);
    for (i = 0u; i < 8u && rc == NRF24L01_OK; i++) rc = write_checked1(setup[i][0], setup[i][1]);
    for (i = 0u; i < 2u && rc == NRF24L01_OK; i++) rc = write_checked(address_regs[i], config->address, NRF24L01_ADDRESS);
    if (rc == NRF24L01_OK) rc = enable_ack_payloads();
    for (i = 0u; i < 2u && rc == NRF24L01_OK; i++) rc = command(flushes[i], NULL, NULL, 0u, NULL);
    if (rc == NRF24L01_OK) rc = write_reg(REG_STATUS, (uint8_t)(STATUS_RX_DR | STATUS_TX_DS | STATUS_MAX_RT));
    if (rc == NRF24L01_OK) rc = command(CMD_NOP, NULL, NULL, 0u, &status);
    if (rc == NRF24L01_OK && (status & (STATUS_RX_DR | STATUS_TX_DS | STATUS_MAX_RT)) != 0u)
        rc = NRF24L01_ERR_MISSING;                                                  /* STATUS not cleared */
    if (rc == NRF24L01_OK) rc = write_checked1(REG_CONFIG, (uint8_t)(base | CONFIG_PWR_UP));
    if (rc != NRF24L01_OK) return rc;
    wait_us(POWER_UP_US);
    s_radio.role = config->role;
    s_radio.use_irq = config->use_irq;
    /* a packet's every attempt: the retry delay and a 32-byte packet with its ACK payload on air */
    s_radio.tx_bound = cycles_us((uint32_t)(config->retransmits + 1u) * ((uint32_t)(config->retry_delay + 1u) * 250u
                                                                         + 2000u) + 1000u);
    s_radio.ready = 1u;
    if (config->role == NRF24L01_PRX) robot_radio_ce(1u);                         /* listening */
    return NRF24L01_OK;
}

int8_t nrf24l01_init(const nrf24l01_config_t *config)
{
    return init_part(config, POWER_ON_US);
}

int8_t nrf24l01_retry_init(const nrf24l01_config_t *config)
{
    return init_part(config, 0u);
}

int8_t nrf24l01_send(const uint8_t payload[NRF24L01_PAYLOAD])
{
    int8_t rc;
    if (!s_radio.ready || s_radio.role != NRF24L01_PTX || s_radio.in_flight) return NRF24L01_ERR_STATE;
    rc = command(CMD_W_TX_PAYLOAD, payload, NULL, NRF24L01_PAYLOAD, NULL);
    if (rc != NRF24L01_OK) return rc;
    robot_radio_ce(1u);
    wait_us(CE_PULSE_US);
    robot_radio_ce(0u);
    s_radio.in_flight = 1u;
    s_radio.sent_at = hal_cycles();
    return NRF24L01_OK;
}

/* The retransmits of the packet just finished (OBSERVE_TX.ARC_CNT) into the counters. */
static int8_t count_retransmits(void)
{
    uint8_t observe = 0u;
    int8_t rc = read_reg(REG_OBSERVE_TX, &observe);
    if (rc == NRF24L01_OK) s_radio.counters.retransmits += (uint32_t)(observe & 0x0Fu);
    return rc;
}

int8_t nrf24l01_poll_tx(void)
{
    uint8_t status = 0u;
    int8_t rc;
    if (!s_radio.ready || s_radio.role != NRF24L01_PTX) return NRF24L01_ERR_STATE;
    if (!s_radio.in_flight) return NRF24L01_IDLE;
    if (s_radio.use_irq && !robot_radio_irq()) {
        rc = NRF24L01_BUSY;
    } else {
        rc = command(CMD_NOP, NULL, NULL, 0u, &status);
        if (rc != NRF24L01_OK) return rc;
        rc = NRF24L01_BUSY;
        if (status & STATUS_TX_DS) {
            rc = count_retransmits();
            if (rc == NRF24L01_OK) rc = write_reg(REG_STATUS, STATUS_TX_DS);
            if (rc == NRF24L01_OK) {
                s_radio.counters.sent++;
                rc = NRF24L01_SENT;
            }
            s_radio.in_flight = 0u;
            return rc;
        }
        if (status & STATUS_MAX_RT) {
            rc = count_retransmits();
            if (rc == NRF24L01_OK) rc = command(CMD_FLUSH_TX, NULL, NULL, 0u, NULL);   /* the packet given up */
            if (rc == NRF24L01_OK) rc = write_reg(REG_STATUS, STATUS_MAX_RT);
            if (rc == NRF24L01_OK) {
                s_radio.counters.lost++;
                rc = NRF24L01_LOST;
            }
            s_radio.in_flight = 0u;
            return rc;
        }
    }
    if ((uint32_t)(hal_cycles() - s_radio.sent_at) > s_radio.tx_bound) {   /* neither came: a stuck part */
        (void)command(CMD_FLUSH_TX, NULL, NULL, 0u, NULL);
        s_radio.in_flight = 0u;
        return NRF24L01_ERR_TIMEOUT;
    }
    return rc;
}

int8_t nrf24l01_receive(uint8_t buf[NRF24L01_PAYLOAD])
{
    uint8_t fifo = 0u, width = 0u;
    int8_t rc;
    if (!s_radio.ready) return NRF24L01_ERR_STATE;
    /* IRQ high and the FIFO found empty (or its payloads taken) before: nothing new, no SPI */
    if (s_radio.use_irq && !s_radio.rx_more && !robot_radio_irq()) return 0;
    /* RX_DR cleared first: a payload arriving after the FIFO check sets it (and IRQ) again.  The PRX
     * also clears TX_DS, which it gets when an ACK payload has gone out: nothing waits for it, and
     * left set it would hold the IRQ pin low. */
    rc = write_reg(REG_STATUS, s_radio.role == NRF24L01_PRX ? (uint8_t)(STATUS_RX_DR | STATUS_TX_DS) : STATUS_RX_DR);
    if (rc == NRF24L01_OK) rc = read_reg(REG_FIFO_STATUS, &fifo);
    if (rc != NRF24L01_OK) return rc;
    s_radio.rx_more = (fifo & FIFO_RX_EMPTY) == 0u;
    if (!s_radio.rx_more) return 0;
    rc = command(CMD_R_RX_PL_WID, NULL, &width, 1u, NULL);
    if (rc != NRF24L01_OK) return rc;
    if (width != NRF24L01_PAYLOAD) {                       /* not this link's (or corrupt: > 32) */
        rc = command(CMD_FLUSH_RX, NULL, NULL, 0u, NULL);
        if (rc != NRF24L01_OK) return rc;
        s_radio.counters.dropped++;
        return 0;
    }
    rc = command(CMD_R_RX_PAYLOAD, NULL, buf, NRF24L01_PAYLOAD, NULL);
    if (rc != NRF24L01_OK) return rc;
    s_radio.counters.received++;
    return 1;
}

int8_t nrf24l01_queue_ack(const uint8_t payload[NRF24L01_PAYLOAD])
{
    if (!s_radio.ready || s_radio.role != NRF24L01_PRX) return NRF24L01_ERR_STATE;
    return command((uint8_t)(CMD_W_ACK_PAYLOAD | 0u), payload, NULL, NRF24L01_PAYLOAD, NULL);
}

int8_t nrf24l01_flush_ack(void)
{
    if (!s_radio.ready || s_radio.role != NRF24L01_PRX) return NRF24L01_ERR_STATE;
    return command(CMD_FLUSH_TX, NULL, NULL, 0u, NULL);
}

const nrf24l01_counters_t *nrf24l01_counters(void)
{
    return &s_radio.counters;
}
