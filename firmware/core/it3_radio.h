/*
 * it3gen radio payloads (NRF24L01, 32 bytes): the telemetry and command
 * messages between the robot and the laptop, encoding only (no radio).
 * C99, <stdint.h>/<stddef.h> only, no heap, no static state.
 *
 * Payload (docs/protocol.md, "Radio payloads (NRF24L01)", is the specification):
 *   version u8 (=1) | type u8 | seq u16 LE | body 26 bytes (unused tail zero) | crc u16 LE
 *   crc = it3p_crc16 (CRC-16/CCITT-FALSE) over bytes 0..29.
 * The radio's own CRC covers the air; this one covers the bridge and its
 * serial link end to end.  The type codes are the serial protocol's where
 * the message is the same (START 0x02 ... PARAM_DATA 0x85, TELEM 0x8A).
 */
#ifndef IT3_RADIO_H
#define IT3_RADIO_H

#include <stdint.h>
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define IT3RP_VERSION 1u
#define IT3RP_PAYLOAD_BYTES 32u            /* every payload, the NRF24L01's largest */
#define IT3RP_HEADER_BYTES 4u
#define IT3RP_BODY_BYTES 26u
#define IT3RP_CRC_OFFSET 30u               /* crc over bytes 0 .. 29 */
#define IT3RP_PARAM_CHUNK_MAX 22u          /* data bytes of a PARAM_WRITE / PARAM_DATA / PARAM_READ */
#define IT3RP_AMPLITUDE_MAX_Q16 0x40000u   /* SET_AMPLITUDE: 4.0 in Q16 */
#define IT3RP_TELEM_MISSES_MAX 0xFFu       /* TELEM.misses saturates here (u8 on the air) */
#define IT3RP_TELEM_FAULTS_MAX 0xFFu       /* TELEM.faults is u8: every ROBOT_FAULT_* bit is in the low byte */

enum { IT3RP_START = 0x02, IT3RP_STOP = 0x03, IT3RP_PARAM_READ = 0x05, IT3RP_PARAM_WRITE = 0x06,
       IT3RP_PARAM_COMMIT = 0x07, IT3RP_SET_AMPLITUDE = 0x09, IT3RP_ACK = 0x80, IT3RP_PARAM_DATA = 0x85,
       IT3RP_TELEM = 0x8A };

/* Results of it3rp_encode / it3rp_decode (0 = ok). */
#define IT3RP_OK 0
#define IT3RP_ERR_LENGTH (-1)    /* decode: not 32 bytes */
#define IT3RP_ERR_CRC (-2)       /* decode: crc mismatch */
#define IT3RP_ERR_VERSION (-3)   /* decode: version byte not 1 */
#define IT3RP_ERR_TYPE (-4)      /* unknown type */
#define IT3RP_ERR_BODY (-5)      /* a length field out of range, or a non-zero byte after the body */
#define IT3RP_ERR_VALUE (-6)     /* a value out of its range (amplitude > 4; encode: faults > 0xFF) */

/* TELEM as the robot holds it: the encoder saturates u_mN, e1hat_um, rate (to i16) and misses (to u8);
 * the decoder returns the values on the air.  The adaptive quantities travel as IEEE 754 binary16
 * (half-precision: 3 significant digits from 6e-8 to 65504, whatever the design's scale), made from
 * the controller's fixed-point numbers by it3rp_f16_of_fixed. */
typedef struct {
    uint32_t period;                  /* periods since the run started */
    int32_t r_um, y_um;               /* reference and measured output, micrometres */
    int32_t u_mN;                     /* the controller's force, mN */
    int32_t e1hat_um;                 /* the observer's tracking error estimate, micrometres */
    uint16_t theta_a_max_f16;         /* max |theta_a|, binary16, in the controller's units (y^(n)) */
    uint16_t ja_hat_f16, delta_hat_f16;   /* |Ja_hat| and |delta_hat|, binary16, same units */
    int32_t rate;                     /* commanded step rate, microsteps/s */
    uint16_t faults;                  /* ROBOT_FAULT_* bits (safety.h), <= 0xFF */
    uint16_t misses;                  /* deadline misses */
} it3rp_telem_t;

typedef struct { uint8_t acked_type; uint16_t acked_seq; uint8_t status; } it3rp_ack_t;

/* PARAM_READ (offset, len 1..22, no data), PARAM_WRITE and PARAM_DATA (offset, len 0..22 data bytes). */
typedef struct { uint16_t offset; uint8_t len; uint8_t data[IT3RP_PARAM_CHUNK_MAX]; } it3rp_param_t;

typedef struct {
    uint8_t type;
    uint16_t seq;
    union {
        it3rp_telem_t telem;          /* TELEM */
        it3rp_ack_t ack;              /* ACK */
        it3rp_param_t param;          /* PARAM_READ, PARAM_WRITE, PARAM_DATA */
        uint32_t amplitude_q16;       /* SET_AMPLITUDE: scale of the reference, Q16, 0 .. 0x40000 */
    } body;                           /* START, STOP, PARAM_COMMIT: no body */
} it3rp_msg_t;

/* |q| 2^-frac as IEEE 754 binary16 bits, rounded to nearest (ties to even), 65504 (0x7BFF) beyond. */
uint16_t it3rp_f16_of_fixed(int32_t q, int8_t frac);

/* Encodes m into out[0..32); returns IT3RP_OK or an IT3RP_ERR_* (then out may be partly written). */
int it3rp_encode(const it3rp_msg_t *m, uint8_t out[IT3RP_PAYLOAD_BYTES]);
/* Decodes n received bytes; returns IT3RP_OK and fills *m, or the first failed check
 * (length, crc, version, type, body, value; then *m may be partly written). */
int it3rp_decode(const uint8_t *p, size_t n, it3rp_msg_t *m);
/* The ACK status (it3_protocol.h IT3P_ACK_*) the robot answers a decode result with, or -1:
 * no answer (a payload that failed its length, crc or version is dropped; the laptop retries). */
int it3rp_ack_status(int decode_result);

/* The retransmission rule: the laptop sends one command at a time and repeats it, same seq, until
 * its ACK arrives.  The robot executes a command only when it3rp_seen() says it is new, and after
 * executing records it with it3rp_seen_done(); a repeat is answered with the recorded status. */
typedef struct { uint16_t seq; uint8_t type; uint8_t status; uint8_t valid; } it3rp_seen_t;

void it3rp_seen_init(it3rp_seen_t *s);    /* nothing seen: the first command is always new */
/* 1 when (type, seq) is the last command executed (a retransmission: answer ACK(s->status) again). */
int it3rp_seen(const it3rp_seen_t *s, uint8_t type, uint16_t seq);
void it3rp_seen_done(it3rp_seen_t *s, uint8_t type, uint16_t seq, uint8_t status);

#ifdef __cplusplus
}
#endif

#endif /* IT3_RADIO_H */
