/* The robot's end of the radio link (radio_link.h). */
#include "radio_link.h"

#include "it3_protocol.h"
#include "nrf24l01.h"
#include "radio_config.h"

#define COMMANDS_PER_SLOT 3u          /* the RX FIFO's depth */

static radio_link_counters_t s_count;
static it3rp_seen_t s_seen;
static it3rp_msg_t s_answer;          /* the answer waiting for a slot */
static uint8_t s_answer_pending;
static uint16_t s_telem_seq;          /* of the next TELEM (an answer carries its command's seq) */

int8_t radio_link_init(void)
{
    static const nrf24l01_config_t config = {
        NRF24L01_PTX, RADIO_CHANNEL, RADIO_RATE, RADIO_POWER, RADIO_RETRANSMITS, RADIO_RETRY_DELAY,
        RADIO_USE_IRQ, RADIO_ADDRESS_INIT,
    };
    it3rp_seen_init(&s_seen);
    return nrf24l01_init(&config);
}

/* 1 when the radio can take a payload: the previous one was acknowledged or given up. */
static uint8_t radio_free(void)
{
    int8_t state = nrf24l01_poll_tx();
    if (state == NRF24L01_BUSY) {
        s_count.busy++;
        return 0u;
    }
    return 1u;                        /* SENT, LOST, IDLE, or an error (the send reports it again) */
}

/* 1 when the radio took the payload. */
static uint8_t send(const it3rp_msg_t *m)
{
    uint8_t payload[IT3RP_PAYLOAD_BYTES];
    return it3rp_encode(m, payload) == IT3RP_OK && nrf24l01_send(payload) == NRF24L01_OK;
}

static void ack(uint8_t type, uint16_t seq, uint8_t status)
{
    s_answer.type = IT3RP_ACK;
    s_answer.seq = seq;
    s_answer.body.ack.acked_type = type;
    s_answer.body.ack.acked_seq = seq;
    s_answer.body.ack.status = status;
    s_answer_pending = 1u;
}

/* One received payload: decoded, deduplicated, executed, answered. */
static void command(const uint8_t payload[IT3RP_PAYLOAD_BYTES])
{
    it3rp_msg_t m;
    const int rc = it3rp_decode(payload, IT3RP_PAYLOAD_BYTES, &m);
    const int status = it3rp_ack_status(rc);
    const uint8_t type = payload[1];
    const uint16_t seq = it3p_get_u16(&payload[2]);
    if (status < 0) {                 /* not a payload of this link: no answer, the laptop retries */
        s_count.bad++;
        return;
    }
    if (rc != IT3RP_OK) {
        ack(type, seq, (uint8_t)status);
        return;
    }
    if (m.type != IT3RP_PARAM_READ && it3rp_seen(&s_seen, m.type, m.seq)) {
        ack(m.type, m.seq, s_seen.status);      /* a repeat: its answer was lost */
        return;
    }
    if (!robot_command(&m, &s_answer)) return;  /* not yet: the laptop repeats it */
    s_answer.seq = m.seq;
    s_answer_pending = 1u;
    s_count.commands++;
    if (s_answer.type == IT3RP_ACK) it3rp_seen_done(&s_seen, m.type, m.seq, s_answer.body.ack.status);
}

void radio_link_slot(const it3rp_telem_t *telem)
{
    uint8_t payload[IT3RP_PAYLOAD_BYTES];
    uint8_t i;
    const uint8_t free_now = radio_free();
    for (i = 0u; i < COMMANDS_PER_SLOT && nrf24l01_receive(payload) == 1; i++) command(payload);
    if (!free_now) return;
    if (s_answer_pending) {
        s_answer_pending = 0u;                  /* not taken: the laptop repeats the command */
        if (send(&s_answer)) s_count.answers++;
    } else if (telem != 0) {
        it3rp_msg_t m;
        m.type = IT3RP_TELEM;
        m.seq = s_telem_seq;
        m.body.telem = *telem;
        if (send(&m)) {
            s_telem_seq++;
            s_count.telemetry++;
        }
    }
}

const radio_link_counters_t *radio_link_counters(void)
{
    return &s_count;
}
