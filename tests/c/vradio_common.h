/*
 * What the virtual radio's test programs (vradio_ptx.c, vradio_prx.c; tests/test_vradio.py) share:
 * the link's configuration and the payloads they exchange, and text output on the UART.
 *   packet k (PTX -> PRX):      k u16 LE, then byte i = (uint8_t)(7 k + i)
 *   ACK payload k (PRX -> PTX): k u16 LE, then byte i = (uint8_t)(0xA5 ^ (k + i))
 */
#ifndef VRADIO_COMMON_H
#define VRADIO_COMMON_H

#include <stdint.h>

#include "it3_hal.h"
#include "nrf24l01.h"
#include "robot_hal.h"

#ifndef VRADIO_RETRANSMITS
#define VRADIO_RETRANSMITS 15u
#endif
#ifndef VRADIO_RETRY_DELAY
#define VRADIO_RETRY_DELAY 2u             /* ARD: (2 + 1) * 250 us */
#endif
#ifndef VRADIO_USE_IRQ
#define VRADIO_USE_IRQ 1u
#endif

static inline nrf24l01_config_t vradio_config(uint8_t role)
{
    nrf24l01_config_t c = {NRF24L01_PTX, 76u, NRF24L01_1MBPS, 3u, VRADIO_RETRANSMITS, VRADIO_RETRY_DELAY,
                           VRADIO_USE_IRQ, {0xC2u, 0x11u, 0x5Au, 0x3Du, 0x91u}};
    c.role = role;
    return c;
}

static inline uint8_t vradio_packet_byte(uint16_t k, uint8_t i)
{
    return (uint8_t)(7u * k + i);
}

static inline uint8_t vradio_ack_byte(uint16_t k, uint8_t i)
{
    return (uint8_t)(0xA5u ^ (uint8_t)(k + i));
}

/* buf := payload k of the kind byte(k, i) makes */
static inline void vradio_fill(uint8_t *buf, uint16_t k, uint8_t (*byte)(uint16_t, uint8_t))
{
    uint8_t i;
    buf[0] = (uint8_t)k;
    buf[1] = (uint8_t)(k >> 8);
    for (i = 2u; i < NRF24L01_PAYLOAD; i++) buf[i] = byte(k, i);
}

/* 1 when buf is a payload of the kind byte(k, i) makes; its number in *k */
static inline uint8_t vradio_check(const uint8_t *buf, uint16_t *k, uint8_t (*byte)(uint16_t, uint8_t))
{
    uint8_t i;
    *k = (uint16_t)(buf[0] | buf[1] << 8);
    for (i = 2u; i < NRF24L01_PAYLOAD; i++) {
        if (buf[i] != byte(*k, i)) return 0u;
    }
    return 1u;
}

static inline void vradio_puts(const char *s)
{
    while (*s) hal_uart_putc((uint8_t)*s++);
}

/* v in decimal, then the separator c */
static inline void vradio_put_num(int32_t v, char c)
{
    char digits[12];
    uint8_t n = 0u;
    uint32_t u = v < 0 ? (uint32_t)-(v + 1) + 1u : (uint32_t)v;
    if (v < 0) hal_uart_putc('-');
    do {
        digits[n++] = (char)('0' + u % 10u);
        u /= 10u;
    } while (u);
    while (n) hal_uart_putc((uint8_t)digits[--n]);
    hal_uart_putc((uint8_t)c);
}

/* The boot of both programs: the HAL, the SPI, the radio in this role; "I <nrf24l01_init> <its cycles>". */
static inline int8_t vradio_boot(uint8_t role)
{
    const nrf24l01_config_t config = vradio_config(role);
    uint32_t started;
    int8_t rc;
    hal_init();
    robot_spi_init();
    started = hal_cycles();
    rc = nrf24l01_init(&config);
    vradio_puts("I ");
    vradio_put_num(rc, ' ');
    vradio_put_num((int32_t)(hal_cycles() - started), '\n');
    return rc;
}

#endif /* VRADIO_COMMON_H */
