/*
 * vradio_ptx: the robot's side of the virtual radio's tests (tests/test_vradio.py), an ATmega328P
 * program on the robot board's SPI and the NRF24L01 driver, PTX.  At boot "I <nrf24l01_init> <its cycles>";
 * then VRADIO_PACKETS packets (vradio_common.h), one every VRADIO_GAP_US after the last one's end:
 *   "S <k> <nrf24l01_poll_tx's result> <cycles from the send to it>"
 * and for each ACK payload read after it "A <its number> <1: its bytes right>"; at the end
 *   "C <sent> <lost> <retransmits> <received> <dropped>"   (the driver's counters)
 * and "D".  A failed init: "D" at once.  Keeps a robot_status (the virtual robot reads one).
 */
#include <stdint.h>

#include "robot_hal.h"
#include "telemetry.h"        /* robot_status_t */
#include "vradio_common.h"

#ifndef VRADIO_PACKETS
#define VRADIO_PACKETS 100u
#endif
#ifndef VRADIO_GAP_US
#define VRADIO_GAP_US 2000u
#endif

volatile robot_status_t robot_status;

static void ack_payloads(void)
{
    uint8_t buf[NRF24L01_PAYLOAD];
    uint16_t k;
    while (nrf24l01_receive(buf) == 1) {
        uint8_t ok = vradio_check(buf, &k, vradio_ack_byte);
        vradio_puts("A ");
        vradio_put_num(k, ' ');
        vradio_put_num(ok, '\n');
    }
}

int main(void)
{
    const int8_t rc = vradio_boot(NRF24L01_PTX);
    const nrf24l01_counters_t *c;
    uint8_t payload[NRF24L01_PAYLOAD];
    uint16_t k;
    for (k = 0u; rc == NRF24L01_OK && k < VRADIO_PACKETS; k++) {
        uint32_t sent_at, done_at;
        int8_t result;
        vradio_fill(payload, k, vradio_packet_byte);
        sent_at = hal_cycles();
        result = nrf24l01_send(payload);
        while (result == NRF24L01_OK || result == NRF24L01_BUSY) result = nrf24l01_poll_tx();
        done_at = hal_cycles();
        vradio_puts("S ");
        vradio_put_num(k, ' ');
        vradio_put_num(result, ' ');
        vradio_put_num((int32_t)(done_at - sent_at), '\n');
        ack_payloads();
        robot_status.period = k;
        while ((uint32_t)(hal_cycles() - done_at) < VRADIO_GAP_US * (hal_cpu_hz() / 1000000u)) {
        }
    }
    if (rc == NRF24L01_OK) {
        c = nrf24l01_counters();
        vradio_puts("C ");
        vradio_put_num((int32_t)c->sent, ' ');
        vradio_put_num((int32_t)c->lost, ' ');
        vradio_put_num((int32_t)c->retransmits, ' ');
        vradio_put_num((int32_t)c->received, ' ');
        vradio_put_num((int32_t)c->dropped, '\n');
    }
    vradio_puts("D\n");
    for (;;) {
    }
}
