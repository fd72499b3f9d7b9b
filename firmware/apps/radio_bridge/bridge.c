/*
 * The radio bridge's loop (bridge.h has the scheme, docs/protocol.md section 10 the messages).
 */
#include <stddef.h>
#include <stdint.h>

#include "it3_hal.h"
#include "it3_protocol.h"
#include "robot_hal.h"
#include "nrf24l01.h"
#include "radio_config.h"
#include "bridge.h"

/* The longest frame the bridge sends: a RADIO_RECV (32 bytes), COBS-encoded with its delimiter. */
#define BRIDGE_WIRE_MAX (IT3P_HEADER_BYTES + NRF24L01_PAYLOAD + IT3P_CRC_BYTES + 2u)

static const nrf24l01_config_t k_radio = {
    NRF24L01_PRX, RADIO_CHANNEL, RADIO_RATE, RADIO_POWER, RADIO_RETRANSMITS, RADIO_RETRY_DELAY, RADIO_USE_IRQ,
    RADIO_ADDRESS_INIT,
};

typedef struct {
    it3p_rx_t rx;                     /* the serial receiver */
    it3p_frame_t in;                  /* the frame it delivered */
    it3p_frame_t out;                 /* the frame being sent */
    int8_t radio_status;              /* NRF24L01_OK, or the radio's last error (then retried) */
    uint16_t seq;                     /* the bridge's own frames (RADIO_RECV, BRIDGE_STATUS), dropped ones too */
    uint32_t received;                /* radio payloads received */
    uint32_t dropped;                 /* radio payloads of a wrong length + frames the UART ring had no room for */
    uint32_t acks_queued;             /* RADIO_SEND payloads queued as ACK payloads */
    uint32_t driver_dropped;          /* the driver's dropped counter when last looked at (zeroed by init) */
    hal_sched_t status_clock, retry_clock;
} bridge_t;

static bridge_t s_bridge;

static uint32_t ms_cycles(uint32_t ms)
{
    return ms * (hal_cpu_hz() / 1000u);
}

/* Encode s_bridge.out and queue it whole, or drop it (counted) when the UART ring has no room. */
static void send_out(void)
{
    uint8_t wire[BRIDGE_WIRE_MAX];
    size_t n = it3p_encode(&s_bridge.out, wire, sizeof wire), i;
    if (n == 0u || n > robot_uart_free()) {
        s_bridge.dropped++;
        return;
    }
    for (i = 0u; i < n; i++) robot_uart_put(wire[i]);
}

/* One of the bridge's own frames: the next seq, whether it fits or not (a gap is a dropped frame). */
static void send_own(uint8_t type, uint16_t len)
{
    s_bridge.out.type = type;
    s_bridge.out.seq = s_bridge.seq++;
    s_bridge.out.len = len;
    send_out();
}

static void send_ack(uint8_t acked_type, uint16_t seq, uint8_t status)
{
    s_bridge.out.type = IT3P_ACK;
    s_bridge.out.seq = seq;                       /* a reply carries its request's seq */
    s_bridge.out.len = IT3P_ACK_BYTES;
    s_bridge.out.payload[0] = acked_type;
    s_bridge.out.payload[1] = status;
    send_out();
}

static void send_status(void)
{
    uint8_t *p = s_bridge.out.payload;
    uint16_t rx_errors = it3p_rx_errors(&s_bridge.rx);
    p[0] = (uint8_t)s_bridge.radio_status;        /* i8 on the wire */
    it3p_put_u32(&p[1], s_bridge.received);
    it3p_put_u32(&p[5], s_bridge.dropped);
    it3p_put_u32(&p[9], s_bridge.acks_queued);
    it3p_put_u16(&p[13], rx_errors);
    send_own(IT3P_BRIDGE_STATUS, IT3P_BRIDGE_STATUS_BYTES);
}

/* The radio set up: at boot with the power-on wait, later with a single look for the part. */
static void radio_start(uint8_t at_boot)
{
    s_bridge.radio_status = at_boot ? nrf24l01_init(&k_radio) : nrf24l01_retry_init(&k_radio);
    s_bridge.driver_dropped = 0u;                 /* init zeroes the driver's counters */
}

/* The driver's wrong-length payloads since the last look, into dropped. */
static void count_driver_drops(void)
{
    uint32_t now = nrf24l01_counters()->dropped;
    s_bridge.dropped += now - s_bridge.driver_dropped;
    s_bridge.driver_dropped = now;
}

static void handle_radio_send(void)
{
    uint8_t status = IT3P_ACK_OK;
    int8_t rc;
    if (s_bridge.in.len != NRF24L01_PAYLOAD) {
        status = IT3P_ACK_BAD_LENGTH;
    } else if (s_bridge.radio_status != NRF24L01_OK) {
        status = IT3P_ACK_BAD_STATE;
    } else {
        rc = nrf24l01_flush_ack();                /* a command not picked up yet: this one replaces it */
        if (rc == NRF24L01_OK) rc = nrf24l01_queue_ack(s_bridge.in.payload);
        if (rc == NRF24L01_OK) {
            s_bridge.acks_queued++;
        } else {
            s_bridge.radio_status = rc;           /* retried by the retry clock */
            status = IT3P_ACK_BAD_STATE;
        }
    }
    send_ack(IT3P_RADIO_SEND, s_bridge.in.seq, status);
}

static void handle_frame(void)
{
    if (s_bridge.in.type == IT3P_RADIO_SEND) handle_radio_send();
    else send_ack(s_bridge.in.type, s_bridge.in.seq, IT3P_ACK_UNKNOWN_TYPE);
}

/* One payload from the robot, if one is waiting, on to the laptop as RADIO_RECV. */
static void poll_radio(void)
{
    int8_t rc = nrf24l01_receive(s_bridge.out.payload);
    if (rc < 0) {
        s_bridge.radio_status = rc;
        return;
    }
    count_driver_drops();
    if (rc == 1) {
        s_bridge.received++;
        send_own(IT3P_RADIO_RECV, NRF24L01_PAYLOAD);
    }
}

void bridge_boot(void)
{
    uint32_t now;
    hal_init();
    robot_spi_init();
    it3p_rx_init(&s_bridge.rx);
    radio_start(1u);                              /* before the watchdog: 100 ms with no part */
    robot_watchdog_start();
    now = hal_cycles();
    hal_sched_start(&s_bridge.status_clock, now, ms_cycles(BRIDGE_STATUS_MS));
    hal_sched_start(&s_bridge.retry_clock, now, ms_cycles(BRIDGE_RETRY_MS));
    send_status();
}

void bridge_poll(void)
{
    uint8_t byte, n;
    uint32_t now;
    robot_watchdog_kick();
    for (n = 0u; n < BRIDGE_RX_BURST && hal_uart_getc(&byte); n++) {
        if (it3p_rx_byte(&s_bridge.rx, byte, &s_bridge.in)) handle_frame();
    }
    if (s_bridge.radio_status == NRF24L01_OK) poll_radio();
    now = hal_cycles();
    if (hal_sched_poll(&s_bridge.retry_clock, now) && s_bridge.radio_status != NRF24L01_OK) radio_start(0u);
    if (hal_sched_poll(&s_bridge.status_clock, now)) send_status();
}
