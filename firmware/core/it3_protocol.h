/*
 * it3gen serial protocol (board side): COBS framing, CRC-16/CCITT-FALSE,
 * frame encoder and byte-at-a-time receiver.  C99, <stdint.h>/<stddef.h>
 * only, no heap, no static state: every function works on the objects
 * it is given, so it is safe to use from one ISR plus one main loop as
 * long as each object is touched by one of them only.
 *
 * Wire format (docs/protocol.md is the full specification):
 *   COBS( version u8 | type u8 | seq u16 LE | payload 0..200 | crc u16 LE ) 0x00
 *   crc = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over version..payload.
 *
 * RAM (ATmega328P, avr-gcc, no padding): sizeof(it3p_rx_t) = 224,
 * sizeof(it3p_frame_t) = 205.  it3p_encode_sink() sends a frame without a
 * TX buffer; it3p_encode() needs IT3P_MAX_ENCODED (208) bytes.
 */
#ifndef IT3_PROTOCOL_H
#define IT3_PROTOCOL_H

#include <stdint.h>
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define IT3P_VERSION 1u           /* the frame format (every frame's first byte) */
#define IT3P_REVISION 2u          /* the messages' meaning (INFO_REPLY.protocol_version), docs/protocol.md */
#ifndef IT3P_MAX_PAYLOAD          /* a build may lower it to save RAM (it3gen does on the ATmega328P) */
#define IT3P_MAX_PAYLOAD 200u
#endif
#define IT3P_HEADER_BYTES 4u
#define IT3P_CRC_BYTES 2u
#define IT3P_MAX_DECODED (IT3P_HEADER_BYTES + IT3P_MAX_PAYLOAD + IT3P_CRC_BYTES)
#define IT3P_MAX_ENCODED (IT3P_MAX_DECODED + IT3P_MAX_DECODED / 254u + 2u)   /* incl. delimiter */

enum { IT3P_MEAS = 0x01, IT3P_START = 0x02, IT3P_STOP = 0x03, IT3P_RESET = 0x04, IT3P_PARAM_READ = 0x05,
       IT3P_PARAM_WRITE = 0x06, IT3P_PARAM_COMMIT = 0x07, IT3P_INFO = 0x08, IT3P_ACK = 0x80, IT3P_CTRL = 0x81,
       IT3P_PARAM_DATA = 0x85, IT3P_INFO_REPLY = 0x88, IT3P_LOG = 0x89,
       IT3P_TELEM = 0x8A /* the robot application's telemetry (firmware/apps/patrol_robot/telemetry.h) */,
       /* the radio bridge's link (firmware/apps/radio_bridge/, docs/protocol.md section 10) */
       IT3P_RADIO_SEND = 0x0A, IT3P_RADIO_RECV = 0x8B, IT3P_BRIDGE_STATUS = 0x8C };

/* --- payload constants (additions; mirrored in hil/protocol.py) --------- */

/* START.mode */
#define IT3P_MODE_LOCKSTEP 0u
#define IT3P_MODE_REALTIME 1u
#define IT3P_MODE_STANDALONE 2u   /* measurements from the board's own I/O layer (hal_read_inputs) */
/* INFO_REPLY.numeric */
#define IT3P_NUMERIC_FIXED 0u
#define IT3P_NUMERIC_FLOAT 1u
/* CTRL diagnostics: faults bit flags */
#define IT3P_FAULT_DEADLINE_MISS        0x0001u
#define IT3P_FAULT_WATCHDOG_SAFE_OUTPUT 0x0002u
#define IT3P_FAULT_BAD_INPUT_LENGTH     0x0004u
                                  /* 0x0008: revision 1's PARAM_IMPORT_FAILED, no longer sent */
#define IT3P_FAULT_STALE_MEAS           0x0010u
/* ACK.status */
#define IT3P_ACK_OK           0u
#define IT3P_ACK_BAD_LENGTH   1u
#define IT3P_ACK_BAD_OFFSET   2u
#define IT3P_ACK_IMPORT_FAILED 3u
#define IT3P_ACK_UNKNOWN_TYPE 4u
#define IT3P_ACK_BAD_STATE    5u
#define IT3P_ACK_BAD_HEADER   6u    /* PARAM_COMMIT: the staged image is not this design's */
#define IT3P_ACK_BAD_CRC      7u    /* PARAM_COMMIT: its checksum is wrong */
#define IT3P_ACK_OUT_OF_RANGE 8u    /* PARAM_COMMIT: a parameter is outside its box */
#define IT3P_ACK_PARAMS_PENDING 9u  /* START: staged bytes not committed, or the last commit refused */
/* payload sizes */
#define IT3P_START_BYTES      3u    /* mode u8, timeout_periods u16 */
#define IT3P_ACK_BYTES        2u    /* acked_type u8, status u8 */
#define IT3P_DIAG_BYTES       12u   /* overflow_count u32, step_cycles u32, faults u16, rx_errors u16 */
#define IT3P_PARAM_READ_BYTES 3u    /* offset u16, length u8 */
#define IT3P_PARAM_DATA_MAX   (IT3P_MAX_PAYLOAD - 2u)   /* 198: data bytes after the u16 offset */
#define IT3P_INFO_FIXED_BYTES 14u   /* INFO_REPLY up to (excluding) prefix */
#define IT3P_INFO_PREFIX_MAX  32u
#define IT3P_BRIDGE_STATUS_BYTES 15u  /* radio_status i8, received u32, dropped u32, acks_queued u32, serial_rx_errors u16 */

typedef struct { uint8_t type; uint16_t seq; uint16_t len; uint8_t payload[IT3P_MAX_PAYLOAD]; } it3p_frame_t;

typedef struct {
    uint8_t buf[IT3P_MAX_ENCODED]; uint16_t n; uint8_t discarding;
    uint8_t synced;               /* a 0x00 came since init: before it the receiver may have joined a frame midway */
    uint16_t frames_ok, crc_errors, framing_errors, truncated, oversize, version_errors;   /* saturating counters */
} it3p_rx_t;

void it3p_rx_init(it3p_rx_t *rx);
/* Feed one received byte; returns 1 and fills *out when a valid frame completes, else 0. Never blocks.
 * *out is written only when 1 is returned.  The encoded bytes of one frame are collected in rx->buf
 * (at most sizeof rx->buf = IT3P_MAX_ENCODED bytes, else "oversize") and decoded in place there.
 * Until the first 0x00 after init the receiver cannot know where a frame starts: a valid frame there
 * is delivered, anything else is dropped without being counted. */
int it3p_rx_byte(it3p_rx_t *rx, uint8_t byte, it3p_frame_t *out);
uint16_t it3p_rx_errors(const it3p_rx_t *rx);   /* sum of the error counters, saturating */
/* Zero the six counters (a new session: the board's RESET); the frame in progress goes on. */
void it3p_rx_clear_counters(it3p_rx_t *rx);

/* Encode a frame (COBS + trailing 0x00) into out; returns bytes written, 0 if cap too small or len > max.
 * (If cap is too small, out[0..cap) may have been written.) At most IT3P_MAX_ENCODED bytes. */
size_t it3p_encode(const it3p_frame_t *f, uint8_t *out, size_t cap);

/* Byte-sink variant: no TX buffer needed (e.g. the sink writes the UART data register).  Emits exactly
 * the bytes it3p_encode would write and returns their count, or 0 (nothing emitted) if len > max. */
typedef void (*it3p_sink_fn)(void *ctx, uint8_t byte);
size_t it3p_encode_sink(const it3p_frame_t *f, it3p_sink_fn sink, void *ctx);

/* Raw COBS of n bytes (no delimiter) and in-place decode; used by the above, exposed for tests.
 * it3p_cobs_encode returns the encoded length (<= n + n/254 + 1) or 0 if cap is too small.
 * it3p_cobs_decode decodes buf[0..n) in place; returns 0 and the decoded length in *out_n, or -1 if
 * the data is not valid COBS (a zero byte, or a block running past n). */
size_t it3p_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);
int it3p_cobs_decode(uint8_t *buf, size_t n, size_t *out_n);

/* The ACK status (IT3P_ACK_*) of a learned-parameter import's return code (<prefix>_import: 0, -1 length,
 * -2 header, -3 checksum, -4 range): which check refused the image. */
uint8_t it3p_import_status(int import_result);

uint16_t it3p_crc16(const uint8_t *data, size_t n);
/* The same CRC continued over n more bytes (it3p_crc16(d, n) = it3p_crc16_update(0xFFFF, d, n)). */
uint16_t it3p_crc16_update(uint16_t crc, const uint8_t *data, size_t n);
void it3p_put_u16(uint8_t *p, uint16_t v); void it3p_put_u32(uint8_t *p, uint32_t v);
uint16_t it3p_get_u16(const uint8_t *p); uint32_t it3p_get_u32(const uint8_t *p);

#ifdef __cplusplus
}
#endif

#endif /* IT3_PROTOCOL_H */
