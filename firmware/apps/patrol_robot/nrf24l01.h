/*
 * NRF24L01(+) radio driver: Enhanced ShockBurst (auto-acknowledge, retransmits), 32-byte
 * payloads, over the board's SPI master (robot_hal.h: robot_spi_transfer, robot_radio_ce,
 * robot_radio_irq) and hal_cycles for its short timed waits.
 *
 * The link scheme: one radio is the PTX (the robot), the other the PRX (the radio bridge), and
 * they never swap roles.  The robot sends telemetry (nrf24l01_send, then nrf24l01_poll_tx each
 * period); the bridge listens with CE high and queues its commands as ACK payloads
 * (nrf24l01_queue_ack), which the NRF24L01 sends back inside the acknowledgement of the robot's
 * next packet; the robot reads them from its RX FIFO with nrf24l01_receive.  So the robot never
 * stops sending to listen, and a command is as reliable as the acknowledgement it rides on (a
 * lost ACK is retransmitted with its payload).  ACK payloads need dynamic payload lengths
 * (FEATURE EN_DPL | EN_ACK_PAY, DYNPD pipe 0); every payload of this link is still 32 bytes and a
 * received one of another length is dropped.
 *
 * Every wait is bounded (a missing or stuck part returns an error); integer only; no heap;
 * one radio per program (the driver's state is static).
 */
#ifndef NRF24L01_H
#define NRF24L01_H

#include <stdint.h>

#define NRF24L01_PAYLOAD 32u          /* bytes of every payload of the link */
#define NRF24L01_ADDRESS 5u           /* bytes of the pipe address (SETUP_AW) */

/* Results: >= 0 success or a state, < 0 errors. */
#define NRF24L01_OK           0
#define NRF24L01_BUSY         1       /* nrf24l01_poll_tx: still sending (or retransmitting) */
#define NRF24L01_SENT         2       /* nrf24l01_poll_tx: acknowledged (TX_DS) */
#define NRF24L01_LOST         3       /* nrf24l01_poll_tx: no ACK after every retransmit (MAX_RT), flushed */
#define NRF24L01_IDLE         4       /* nrf24l01_poll_tx: nothing was being sent */
#define NRF24L01_ERR_SPI     (-1)     /* the SPI transfer timed out (robot_spi_transfer < 0) */
#define NRF24L01_ERR_MISSING (-2)     /* no part answers, or a written register reads back otherwise */
#define NRF24L01_ERR_CONFIG  (-3)     /* a configuration value out of range */
#define NRF24L01_ERR_STATE   (-4)     /* not initialised, the wrong role, or a send still in flight */
#define NRF24L01_ERR_TIMEOUT (-5)     /* nrf24l01_poll_tx: neither TX_DS nor MAX_RT within the bound */

#define NRF24L01_PTX 0u               /* primary transmitter: the robot */
#define NRF24L01_PRX 1u               /* primary receiver: the radio bridge */

#define NRF24L01_250KBPS 0u           /* nRF24L01+ only (a plain nRF24L01 fails the read-back) */
#define NRF24L01_1MBPS   1u
#define NRF24L01_2MBPS   2u

typedef struct {
    uint8_t role;                     /* NRF24L01_PTX / NRF24L01_PRX */
    uint8_t channel;                  /* RF_CH 0..125: 2400 + channel MHz */
    uint8_t rate;                     /* NRF24L01_250KBPS / _1MBPS / _2MBPS */
    uint8_t power;                    /* RF_PWR 0 (-18 dBm) .. 3 (0 dBm) */
    uint8_t retransmits;              /* ARC 0..15 */
    uint8_t retry_delay;              /* ARD 0..15: (ARD + 1) * 250 us; >= 1500 us at 250 kbps, 500 us else
                                         (the ACK payload must fit: datasheet 7.4.2) */
    uint8_t use_irq;                  /* 1: poll_tx and receive read the IRQ pin first, no SPI while it is high */
    uint8_t address[NRF24L01_ADDRESS];   /* TX_ADDR = RX_ADDR_P0 (the ACKs come back on pipe 0) */
} nrf24l01_config_t;

typedef struct {
    uint32_t sent;                    /* packets acknowledged */
    uint32_t lost;                    /* packets given up after every retransmit */
    uint32_t retransmits;             /* retransmissions in all (OBSERVE_TX.ARC_CNT of each packet) */
    uint32_t received;                /* payloads read (ACK payloads on the PTX, packets on the PRX) */
    uint32_t dropped;                 /* received payloads of a length other than 32, flushed */
} nrf24l01_counters_t;

/* Wait (bounded, 100 ms) for the part after its power-on reset, configure and check every register,
 * flush both FIFOs, clear STATUS, power up (the PRX listens: CE high).  NRF24L01_OK or an error;
 * the counters start at zero.  Takes 5 ms, 100 ms with no part: call it (after robot_spi_init)
 * before the watchdog starts. */
int8_t nrf24l01_init(const nrf24l01_config_t *config);
/* nrf24l01_init again on a part powered long ago (a retry after a failed init, the watchdog
 * running): one look for the part instead of the 100 ms power-on wait, so a missing part costs a
 * few SPI bytes; 5 ms when it answers (the power-up wait). */
int8_t nrf24l01_retry_init(const nrf24l01_config_t *config);
/* PTX: queue one 32-byte payload and pulse CE (>= 10 us); the result comes from nrf24l01_poll_tx.
 * NRF24L01_ERR_STATE while a send is in flight. */
int8_t nrf24l01_send(const uint8_t payload[NRF24L01_PAYLOAD]);
/* PTX, non-blocking: NRF24L01_BUSY, then once NRF24L01_SENT / NRF24L01_LOST / an error; NRF24L01_IDLE
 * when nothing is in flight. */
int8_t nrf24l01_poll_tx(void);
/* 1 and the payload in buf when one was waiting (RX FIFO not empty), 0 none, < 0 an error.  A
 * payload whose width (R_RX_PL_WID) is not 32 is flushed and counted as dropped (0).  The PRX also
 * clears TX_DS (set when an ACK payload went out) here. */
int8_t nrf24l01_receive(uint8_t buf[NRF24L01_PAYLOAD]);
/* PRX: the payload sent back with the next acknowledgement on pipe 0 (W_ACK_PAYLOAD). */
int8_t nrf24l01_queue_ack(const uint8_t payload[NRF24L01_PAYLOAD]);
/* PRX: drop the ACK payloads still queued (FLUSH_TX), e.g. a command not yet picked up that a newer
 * one replaces.  The part holds up to 3; the next acknowledgement then carries no payload. */
int8_t nrf24l01_flush_ack(void);
const nrf24l01_counters_t *nrf24l01_counters(void);

#endif /* NRF24L01_H */
