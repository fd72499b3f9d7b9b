/*
 * A virtual nRF24L01+ on an ATmega328P's SPI (the board's pins: CSN PB2, CE PB1, IRQ PD4 active
 * low), joined to another one through vrobot_air.h.  What the driver firmware/apps/patrol_robot/
 * nrf24l01.c uses, as the nRF24L01+ product specification v1.0 says:
 *
 * - SPI: a command byte per CSN frame, STATUS shifted out with it; R_REGISTER, W_REGISTER (the
 *   address registers 3..5 bytes LSByte first, the rest one byte, writable bits only),
 *   R_RX_PAYLOAD, R_RX_PL_WID, W_TX_PAYLOAD, W_TX_PAYLOAD_NOACK, W_ACK_PAYLOAD, FLUSH_TX,
 *   FLUSH_RX, NOP; ACTIVATE is ignored (the + has FEATURE and DYNPD unlocked); a payload is taken
 *   (or popped) when CSN rises.  TX and RX FIFOs 3 deep (on the PRX the TX FIFO holds the ACK
 *   payloads).  The part answers VROBOT_NRF_POR_US after power-on (MISO low before: a missing
 *   part to the driver); PWR_UP reaches standby after VROBOT_NRF_STANDBY_US.
 * - IRQ: low while an unmasked RX_DR, TX_DS or MAX_RT is set (CONFIG's MASK_* bits).
 * - Enhanced ShockBurst.  PTX (PRIM_RX 0): CE high for >= 10 us starts the TX FIFO's head after
 *   130 us of settling; each new payload gets the next PID (2 bits).  With auto-ACK (EN_AA pipe 0)
 *   it listens after the packet for an ACK addressed to RX_ADDR_P0 that starts within ARD of the
 *   packet's end; none: after ARD it retransmits (ARC times), then MAX_RT (PLOS_CNT counted, the
 *   payload kept).  An ACK: TX_DS, the payload taken out of the TX FIFO, an ACK payload into the RX
 *   FIFO with RX_DR; OBSERVE_TX.ARC_CNT = the retransmits.  CE still high: the next payload.
 *   PRX (PRIM_RX 1, CE high, 130 us after CE rose or standby): hears a packet on its channel and
 *   rate whose address is an enabled pipe's (EN_RXADDR), its length as the pipe is set (DYNPD
 *   with FEATURE.EN_DPL: any; else RX_PW_Px); a packet with the last one's PID and CRC is a
 *   duplicate: not stored, but acknowledged.  A new one goes to the RX FIFO (RX_DR, RX_P_NO);
 *   with the RX FIFO full it is dropped and not acknowledged (the PTX retries).  With EN_AA for
 *   the pipe (and no NO_ACK) the ACK leaves 130 us after the packet's end, with the TX FIFO's head
 *   as its payload when FEATURE has EN_DPL and EN_ACK_PAY; that payload stays queued (the next
 *   duplicate's ACK carries it again) until a new packet (new PID or CRC) arrives: then it is
 *   taken out and TX_DS set.
 * - Air times from the frame (vrobot_air_cycles) at RF_SETUP's rate; channel, rate, CRC length and
 *   address must match on both sides.
 *
 * Time is the AVR's cycle count; the radio's events run from simavr cycle timers on its AVR (an
 * MCU reset, which clears them, re-arms them: the radio has its own power).
 */
#ifndef VROBOT_NRF24L01_H
#define VROBOT_NRF24L01_H

#include <stdint.h>

#include <sim_avr.h>
#include <sim_io.h>
#include <sim_irq.h>

#include "vrobot_air.h"

#define VROBOT_NRF_FIFO 3u
#define VROBOT_NRF_POR_US 10000u      /* power-on reset (the datasheet allows up to 100 ms) */
#define VROBOT_NRF_STANDBY_US 1500u   /* Tpd2stby */
#define VROBOT_NRF_SETTLE_US 130u     /* TX and RX settling */
#define VROBOT_NRF_CE_PULSE_US 10u    /* the shortest CE pulse that sends */
#define VROBOT_NRF_HEARING 8u         /* frames on their way to this radio, at most */

/* What the radio waits for: standby after PWR_UP; PTX: the end of TX settling, of its packet, of the
 * ACK window (ARD), of the ACK heard; PRX: the end of a packet heard, of its ACK sent. */
typedef enum { VROBOT_NRF_EV_STANDBY, VROBOT_NRF_EV_TX_START, VROBOT_NRF_EV_TX_END, VROBOT_NRF_EV_ACK_DEADLINE,
               VROBOT_NRF_EV_ACK_END, VROBOT_NRF_EV_RX_END, VROBOT_NRF_EV_ACK_SENT,
               VROBOT_NRF_EVENTS } vrobot_nrf_event_t;

typedef enum { VROBOT_NRF_IDLE, VROBOT_NRF_TX_SETTLING, VROBOT_NRF_TX_SENDING, VROBOT_NRF_TX_WAIT_ACK,
               VROBOT_NRF_TX_RX_ACK, VROBOT_NRF_RX_RECEIVING, VROBOT_NRF_RX_ACKING } vrobot_nrf_mode_t;

typedef struct {
    uint8_t data[VROBOT_NRF_FIFO][VROBOT_AIR_PAYLOAD];
    uint8_t length[VROBOT_NRF_FIFO], pipe[VROBOT_NRF_FIFO], no_ack[VROBOT_NRF_FIFO];
    uint8_t n;
} vrobot_nrf_fifo_t;

typedef struct {
    uint64_t packets;             /* new packets put on air (PTX) */
    uint64_t retransmits;         /* their retransmissions */
    uint64_t max_rt;              /* packets given up (MAX_RT) */
    uint64_t acks_received;       /* PTX: acknowledgements heard (TX_DS) */
    uint64_t ack_payloads;        /* PTX: ACK payloads put in the RX FIFO */
    uint64_t received;            /* PRX: new packets put in the RX FIFO */
    uint64_t duplicates;          /* PRX: repeated packets acknowledged and dropped */
    uint64_t rx_full;             /* PRX: packets dropped, unacknowledged, on a full RX FIFO */
    uint64_t acks_sent;           /* PRX: acknowledgements sent (with or without payload) */
} vrobot_nrf_counters_t;

typedef struct vrobot_nrf24l01 {
    avr_io_t io;                  /* first: simavr's reset hook finds the radio from it */
    avr_t *avr;
    vrobot_air_t *air;
    int side;                     /* the air's side: 0 robot, 1 bridge */
    avr_irq_t *miso, *irq_pin;
    int absent;                   /* unplugged: never answers, IRQ released */
    /* the SPI frame under way */
    uint8_t selected, command, index;
    uint8_t in[VROBOT_AIR_PAYLOAD];
    /* registers */
    uint8_t reg[0x20];
    uint8_t rx_address[2][VROBOT_AIR_ADDRESS], tx_address[VROBOT_AIR_ADDRESS];
    uint8_t flags;                /* STATUS RX_DR TX_DS MAX_RT */
    uint8_t lost_count, retransmit_count;   /* OBSERVE_TX PLOS_CNT, ARC_CNT */
    vrobot_nrf_fifo_t tx, rx;
    /* state */
    uint8_t ce, powered;          /* powered: PWR_UP and standby reached */
    uint64_t ce_rise, listen_from;
    vrobot_nrf_mode_t mode;
    uint8_t pid;
    vrobot_air_frame_t sending, heard;     /* the PTX's packet / the frame being received */
    int heard_pipe;
    uint8_t last_pid, last_valid, ack_payload_sent;
    uint16_t last_crc;
    /* events: when each is due (UINT64_MAX: none), and the frames on their way here */
    uint64_t event_at[VROBOT_NRF_EVENTS];
    vrobot_air_frame_t hearing[VROBOT_NRF_HEARING];
    uint64_t hearing_at[VROBOT_NRF_HEARING];
    int in_tick;
    vrobot_nrf_counters_t counters;
    uint64_t hearing_overflows;
} vrobot_nrf24l01_t;

/* Attach to the AVR's SPI (after vrobot_spi_attach), CSN, CE and IRQ, powered on at cycle 0. */
void vrobot_nrf24l01_attach(vrobot_nrf24l01_t *r, avr_t *avr, vrobot_air_t *air, int side);
/* The part is gone from now on (a fault): MISO floats low, IRQ high, nothing sent or heard. */
void vrobot_nrf24l01_unplug(vrobot_nrf24l01_t *r);
/* The air: a frame starts reaching this radio at cycle `at` (vrobot_air_send). */
void vrobot_nrf24l01_hear(vrobot_nrf24l01_t *r, const vrobot_air_frame_t *frame, uint64_t at);

#endif /* VROBOT_NRF24L01_H */
