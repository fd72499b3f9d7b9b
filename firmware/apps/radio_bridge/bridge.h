/*
 * The radio bridge (docs/protocol.md section 10): an NRF24L01 as the primary receiver (PRX) on a
 * USB serial link to the laptop, relaying 32-byte radio payloads (core/it3_radio.h) both ways in the
 * serial protocol's frames (core/it3_protocol.h):
 *
 *   laptop -> RADIO_SEND (32 bytes)  the payload replaces any ACK payload still queued (FLUSH_TX,
 *                                    W_ACK_PAYLOAD): it rides on the acknowledgement of the robot's
 *                                    next packet; answered by ACK(RADIO_SEND, status), the request's seq
 *   robot  -> radio payload          sent on as RADIO_RECV (the 32 bytes as received)
 *   every 500 ms                     BRIDGE_STATUS: radio_status, received, dropped, acks_queued,
 *                                    serial_rx_errors
 *
 * A radio that fails (nrf24l01_init at boot, or an SPI error later) is reported in radio_status and
 * set up again every second (nrf24l01_retry_init: no 100 ms power-on wait), never waited for.  The
 * frames to the laptop go into the board's UART transmit ring (robot_uart_put); a frame that does
 * not fit its free space is dropped whole and counted.  No wait in the loop is longer than a
 * radio's power-up (5 ms, when it comes back); the watchdog is kicked every turn.
 *
 * Split from bridge_app.c (main) so that the host tests can drive the loop turn by turn.
 */
#ifndef BRIDGE_H
#define BRIDGE_H

#include <stdint.h>

#define BRIDGE_STATUS_MS 500u         /* a BRIDGE_STATUS frame every 500 ms (and one after boot) */
#define BRIDGE_RETRY_MS  1000u        /* a failed radio set up again every second */
#define BRIDGE_RX_BURST  64u          /* serial bytes taken per turn at most: the radio is polled between */

/* hal_init, the SPI, the radio (nrf24l01_init: up to 100 ms with no part, before the watchdog
 * starts), the watchdog, the first BRIDGE_STATUS. */
void bridge_boot(void);
/* One turn of the main loop: the watchdog kicked, the serial bytes waiting, one radio payload,
 * the status and retry clocks.  Never blocks longer than a radio's power-up. */
void bridge_poll(void);

#endif /* BRIDGE_H */
