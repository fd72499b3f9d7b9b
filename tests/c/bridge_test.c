/*
 * Host harness of the radio bridge's loop (firmware/apps/radio_bridge/bridge.c): bridge.c and the
 * real framing (core/it3_protocol.c) against fakes of what it calls:
 *   hal       a fake clock at 16 MHz that every call moves on; serial bytes from a script
 *   board     a 128-byte UART transmit ring drained at 500000 baud (or stalled), the watchdog
 *             (the longest gap between kicks is measured), the SPI (nothing)
 *   nrf24l01  a fake of the driver's API: init that fails a scripted number of times, a queue of
 *             received payloads (a width other than 32 counted as dropped, as the driver does),
 *             scripted receive / queue errors; every init, flush and queue is printed
 *
 * A script on stdin, one command a line (times in the fake clock's microseconds):
 *   fail N CODE     the next N inits (boot or retry) return CODE
 *   boot            bridge_boot()
 *   serial HEX      bytes for the serial receiver
 *   air HEX         a payload for nrf24l01_receive (its width: the bytes given)
 *   rxerr CODE      the next nrf24l01_receive returns CODE
 *   ackerr CODE     the next nrf24l01_queue_ack returns CODE
 *   stall 0|1       the UART transmitter stops / goes on
 *   run MS          bridge_poll() until MS milliseconds have passed
 *   dump            "tx HEX" (the bytes the UART sent since the last dump), "kick_gap_us N", "polls N"
 * Events as they happen: "init T boot|retry RC", "watchdog T", "flush T", "queue T HEX".
 * Run by tests/test_radio_bridge.py.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "it3_hal.h"
#include "robot_hal.h"
#include "nrf24l01.h"
#include "bridge.h"

#define CPU_HZ 16000000u
#define UART_BYTE_CYCLES 320u         /* 10 bits at 500000 baud */
#define TX_RING 128u
#define SERIAL_MAX 8192u
#define AIR_MAX 64u

static uint32_t s_now;                /* the fake clock, cycles */

/* ---- the UART: transmit ring and what went out ---- */
static uint8_t s_ring[TX_RING];
static uint16_t s_ring_n, s_ring_head;
static uint32_t s_next_byte_at;
static int s_stalled;
static uint8_t s_sent[SERIAL_MAX];
static size_t s_sent_n;

static void advance(uint32_t cycles)
{
    s_now += cycles;
    if (s_stalled) {
        s_next_byte_at = s_now + UART_BYTE_CYCLES;
        return;
    }
    while (s_ring_n != 0u && (int32_t)(s_now - s_next_byte_at) >= 0) {
        if (s_sent_n < SERIAL_MAX) s_sent[s_sent_n++] = s_ring[(uint16_t)(s_ring_head + TX_RING - s_ring_n) % TX_RING];
        s_ring_n--;
        s_next_byte_at += UART_BYTE_CYCLES;
    }
    if (s_ring_n == 0u) s_next_byte_at = s_now + UART_BYTE_CYCLES;
}

uint16_t robot_uart_free(void)
{
    advance(2u);
    return (uint16_t)(TX_RING - s_ring_n);
}

void robot_uart_put(uint8_t byte)
{
    advance(2u);
    if (s_ring_n == TX_RING) {
        printf("FAIL a byte put into the full ring\n");
        return;
    }
    s_ring[s_ring_head] = byte;
    s_ring_head = (uint16_t)((s_ring_head + 1u) % TX_RING);
    s_ring_n++;
}

/* ---- hal ---- */
static uint8_t s_serial[SERIAL_MAX];
static size_t s_serial_n, s_serial_at;

void hal_init(void) { advance(16u); }
uint32_t hal_cpu_hz(void) { return CPU_HZ; }

uint32_t hal_cycles(void)
{
    advance(16u);
    return s_now;
}

int hal_uart_getc(uint8_t *c)
{
    advance(8u);
    if (s_serial_at == s_serial_n) return 0;
    *c = s_serial[s_serial_at++];
    return 1;
}

/* ---- board: SPI, watchdog ---- */
static int s_watchdog;
static uint32_t s_last_kick, s_kick_gap;

static uint32_t now_us(void) { return s_now / (CPU_HZ / 1000000u); }

void robot_spi_init(void) { advance(16u); }

void robot_watchdog_start(void)
{
    s_watchdog = 1;
    s_last_kick = s_now;
    printf("watchdog %lu\n", (unsigned long)now_us());
}

void robot_watchdog_kick(void)
{
    if (s_watchdog && s_now - s_last_kick > s_kick_gap) s_kick_gap = s_now - s_last_kick;
    s_last_kick = s_now;
}

/* ---- the NRF24L01 driver's API ---- */
static struct {
    uint8_t data[AIR_MAX][NRF24L01_PAYLOAD];
    uint8_t width[AIR_MAX];
    unsigned n, at;
} s_air;
static int s_fails, s_fail_code, s_rx_error, s_ack_error, s_ready;
static nrf24l01_counters_t s_counters;

static int8_t fake_init(const nrf24l01_config_t *config, const char *how, uint32_t missing_cycles)
{
    int8_t rc = NRF24L01_OK;
    memset(&s_counters, 0, sizeof s_counters);
    s_ready = 0;
    if (config->role != NRF24L01_PRX) printf("FAIL the bridge's radio is not a PRX\n");
    if (s_fails > 0) {
        s_fails--;
        rc = (int8_t)s_fail_code;
        advance(missing_cycles);
    } else {
        advance(5u * (CPU_HZ / 1000u));           /* the power-up wait */
        s_ready = 1;
    }
    printf("init %lu %s %d\n", (unsigned long)now_us(), how, rc);
    return rc;
}

int8_t nrf24l01_init(const nrf24l01_config_t *config)
{
    return fake_init(config, "boot", CPU_HZ / 10u);      /* 100 ms of power-on wait */
}

int8_t nrf24l01_retry_init(const nrf24l01_config_t *config)
{
    return fake_init(config, "retry", 160u);             /* one look: a few SPI bytes */
}

int8_t nrf24l01_receive(uint8_t buf[NRF24L01_PAYLOAD])
{
    advance(200u);
    if (!s_ready) printf("FAIL receive on a radio not set up\n");
    if (s_rx_error) {
        int8_t rc = (int8_t)s_rx_error;
        s_rx_error = 0;
        s_ready = 0;
        return rc;
    }
    if (s_air.at == s_air.n) return 0;
    if (s_air.width[s_air.at] != NRF24L01_PAYLOAD) {
        s_air.at++;
        s_counters.dropped++;
        return 0;
    }
    memcpy(buf, s_air.data[s_air.at++], NRF24L01_PAYLOAD);
    s_counters.received++;
    return 1;
}

int8_t nrf24l01_flush_ack(void)
{
    advance(40u);
    if (!s_ready) return NRF24L01_ERR_STATE;
    printf("flush %lu\n", (unsigned long)now_us());
    return NRF24L01_OK;
}

int8_t nrf24l01_queue_ack(const uint8_t payload[NRF24L01_PAYLOAD])
{
    unsigned i;
    advance(400u);
    if (!s_ready) return NRF24L01_ERR_STATE;
    if (s_ack_error) {
        int8_t rc = (int8_t)s_ack_error;
        s_ack_error = 0;
        s_ready = 0;
        return rc;
    }
    printf("queue %lu ", (unsigned long)now_us());
    for (i = 0u; i < NRF24L01_PAYLOAD; i++) printf("%02x", payload[i]);
    printf("\n");
    return NRF24L01_OK;
}

const nrf24l01_counters_t *nrf24l01_counters(void)
{
    return &s_counters;
}

/* ---- the script ---- */
static size_t parse_hex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = 0u;
    unsigned v;
    while (n < cap && sscanf(hex + 2u * n, "%2x", &v) == 1) out[n++] = (uint8_t)v;
    return n;
}

int main(void)
{
    static char line[2u * SERIAL_MAX + 32u];
    unsigned long polls = 0u;
    while (fgets(line, sizeof line, stdin) != NULL) {
        char cmd[16], arg[2u * SERIAL_MAX + 1u] = "";
        int a = 0, b = 0;
        size_t i;
        if (sscanf(line, "%15s %16384s", cmd, arg) < 1) continue;
        if (strcmp(cmd, "fail") == 0 && sscanf(line, "fail %d %d", &a, &b) == 2) {
            s_fails = a;
            s_fail_code = b;
        } else if (strcmp(cmd, "boot") == 0) {
            bridge_boot();
        } else if (strcmp(cmd, "serial") == 0) {
            s_serial_n += parse_hex(arg, s_serial + s_serial_n, SERIAL_MAX - s_serial_n);
        } else if (strcmp(cmd, "air") == 0 && s_air.n < AIR_MAX) {
            uint8_t buf[64];
            size_t n = parse_hex(arg, buf, sizeof buf);
            memcpy(s_air.data[s_air.n], buf, n < NRF24L01_PAYLOAD ? n : NRF24L01_PAYLOAD);
            s_air.width[s_air.n++] = (uint8_t)n;
        } else if (strcmp(cmd, "rxerr") == 0) {
            s_rx_error = atoi(arg);
        } else if (strcmp(cmd, "ackerr") == 0) {
            s_ack_error = atoi(arg);
        } else if (strcmp(cmd, "stall") == 0) {
            s_stalled = atoi(arg);
            advance(0u);
        } else if (strcmp(cmd, "run") == 0) {
            uint32_t start = s_now, span = (uint32_t)atoi(arg) * (CPU_HZ / 1000u);
            while (s_now - start < span) {
                bridge_poll();
                polls++;
                advance(160u);                        /* the rest of a turn */
            }
        } else if (strcmp(cmd, "dump") == 0) {
            printf("tx ");
            for (i = 0u; i < s_sent_n; i++) printf("%02x", s_sent[i]);
            printf("\nkick_gap_us %lu\npolls %lu\n", (unsigned long)(s_kick_gap / (CPU_HZ / 1000000u)), polls);
            s_sent_n = 0u;
            s_kick_gap = 0u;
        } else {
            printf("FAIL bad command: %s", line);
            return 1;
        }
    }
    return 0;
}
