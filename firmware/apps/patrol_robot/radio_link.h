/*
 * The robot's end of the radio link (docs/radio.md): telemetry out, commands in, over the
 * NRF24L01 (nrf24l01.h) in the 32-byte payloads of it3_radio.h.
 *
 * The robot is the link's PTX: it sends one payload per radio slot and the radio bridge answers
 * each with an acknowledgement that may carry a command (an ACK payload).  In each slot (every
 * other period, robot_app.c) radio_link_slot reads the commands that came back, executes the new
 * ones (robot_command, the application's) and sends the answer of the last, or else the TELEM it
 * was given (none: nothing to send).
 *
 * TELEM's seq counts the telemetry payloads (a gap at the laptop is that many lost); an answer
 * carries its command's seq (docs/protocol.md §9).  A repeated command (same type and seq: its
 * answer was lost) is answered again and not executed twice (it3rp_seen); a PARAM_READ, which
 * changes nothing, is simply read again.  Nothing here waits:
 * a slot whose previous payload is still being retransmitted sends nothing (counted as busy).
 */
#ifndef RADIO_LINK_H
#define RADIO_LINK_H

#include <stdint.h>

#include "it3_radio.h"

typedef struct {
    uint16_t telemetry;       /* TELEM payloads handed to the radio */
    uint16_t answers;         /* ACK / PARAM_DATA payloads handed to the radio */
    uint16_t busy;            /* slots skipped: the previous payload was still in flight */
    uint16_t commands;        /* commands executed (repeats not counted) */
    uint16_t bad;             /* command payloads dropped (length, crc or version) */
} radio_link_counters_t;

/* Configure the radio from radio_config.h (after robot_spi_init, before the watchdog starts:
 * up to 100 ms without a part).  NRF24L01_OK or the driver's error. */
int8_t radio_link_init(void);
/* One radio slot; telem NULL when this slot has no telemetry. */
void radio_link_slot(const it3rp_telem_t *telem);
const radio_link_counters_t *radio_link_counters(void);

/* The application's: execute a new command and fill its answer (an ACK, or PARAM_DATA for a
 * PARAM_READ), type and body; radio_link sets the answer's seq (the command's).  1: answered; 0: not
 * yet (nothing recorded: the laptop's repeat is executed again). */
uint8_t robot_command(const it3rp_msg_t *command, it3rp_msg_t *answer);

#endif /* RADIO_LINK_H */
