/*
 * vradio_prx: the bridge's side of the virtual radio's tests (tests/test_vradio.py), an ATmega328P
 * program on the robot board's SPI and the NRF24L01 driver, PRX (listening).  At boot
 * "I <nrf24l01_init> <its cycles>" and ACK payload 0 queued (vradio_common.h); for each packet received
 * "R <its number> <1: its bytes right>" and the next ACK payload queued; each byte received on the
 * UART is echoed as "E <byte>" (decimal).
 */
#include <stdint.h>

#include "robot_hal.h"
#include "vradio_common.h"

int main(void)
{
    const int8_t rc = vradio_boot(NRF24L01_PRX);
    uint8_t buf[NRF24L01_PAYLOAD];
    uint16_t k, next_ack = 0u;
    uint8_t byte;
    vradio_fill(buf, next_ack++, vradio_ack_byte);
    if (rc == NRF24L01_OK) (void)nrf24l01_queue_ack(buf);
    for (;;) {
        if (rc == NRF24L01_OK && nrf24l01_receive(buf) == 1) {
            uint8_t ok = vradio_check(buf, &k, vradio_packet_byte);
            vradio_fill(buf, next_ack++, vradio_ack_byte);
            (void)nrf24l01_queue_ack(buf);
            vradio_puts("R ");
            vradio_put_num(k, ' ');
            vradio_put_num(ok, '\n');
        }
        while (hal_uart_getc(&byte)) {
            vradio_puts("E ");
            vradio_put_num(byte, '\n');
        }
    }
}
