/*
 * The air between the virtual robot's NRF24L01 and the bridge's (vrobot_nrf24l01.h): every
 * transmission, a packet or an acknowledgement (with or without its payload), is lost with
 * probability `loss`, each independently (its own seeded stream of vrobot_noise), and reaches the
 * other radio `delay` cycles after it left (the start of the frame; the receiver hears it for its
 * air time from then).  A radio with no other one (no bridge) sends into the void: counted, never
 * heard.  Time is the AVRs' cycle count: both run at 16 MHz in lockstep from cycle 0.
 */
#ifndef VROBOT_AIR_H
#define VROBOT_AIR_H

#include <stdint.h>

#include "vrobot_noise.h"

#define VROBOT_AIR_PAYLOAD 32u
#define VROBOT_AIR_ADDRESS 5u

typedef enum { VROBOT_AIR_PACKET, VROBOT_AIR_ACK, VROBOT_AIR_KINDS } vrobot_air_kind_t;

/* One Enhanced ShockBurst frame as it goes on air. */
typedef struct {
    vrobot_air_kind_t kind;
    uint8_t channel;              /* RF_CH */
    uint8_t rate;                 /* 0 250 kbps, 1 1 Mbps, 2 2 Mbps */
    uint8_t crc_bytes;            /* 1 or 2 */
    uint8_t address_bytes;        /* SETUP_AW: 3..5 */
    uint8_t address[VROBOT_AIR_ADDRESS];   /* LSByte first */
    uint8_t pid;                  /* the packet identity, 0..3 (an ACK carries its packet's) */
    uint8_t no_ack;               /* the PTX asks for no acknowledgement */
    uint8_t dynamic;              /* the length in the packet control field (dynamic payloads) */
    uint8_t length;               /* payload bytes, 0..32 */
    uint8_t payload[VROBOT_AIR_PAYLOAD];
    uint16_t crc;                 /* over the address and payload: a duplicate has the same PID and CRC */
    uint64_t air_cycles;          /* its air time */
} vrobot_air_frame_t;

struct vrobot_nrf24l01;

/* sent/lost per side (0 the robot's radio, 1 the bridge's) and kind of frame. */
typedef struct {
    double loss;                  /* 0 .. 1 */
    uint64_t delay_cycles;
    vrobot_noise_t rng;
    struct vrobot_nrf24l01 *radio[2];
    uint64_t sent[2][VROBOT_AIR_KINDS], lost[2][VROBOT_AIR_KINDS];
} vrobot_air_t;

void vrobot_air_init(vrobot_air_t *air, double loss, uint64_t delay_cycles, uint64_t seed);
/* The radio on side 0 (the robot) or 1 (the bridge). */
void vrobot_air_join(vrobot_air_t *air, int side, struct vrobot_nrf24l01 *radio);
/* A frame leaves side `from` at cycle start: lost, or heard by the other radio from start + delay. */
void vrobot_air_send(vrobot_air_t *air, int from, const vrobot_air_frame_t *frame, uint64_t start);
/* Air time in CPU cycles at 16 MHz of a frame of this many payload bytes: preamble (1 byte), address,
 * the 9-bit packet control field, payload, CRC, at the frame's data rate. */
uint64_t vrobot_air_cycles(uint8_t rate, uint8_t address_bytes, uint8_t length, uint8_t crc_bytes);
/* The frame's CRC-16-CCITT over its address and payload. */
uint16_t vrobot_air_crc(const vrobot_air_frame_t *frame);

#endif /* VROBOT_AIR_H */
