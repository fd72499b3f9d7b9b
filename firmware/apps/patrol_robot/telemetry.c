/* The TELEM frame: robot_status and the extras, little-endian, framed by it3_protocol (telemetry.h). */
#include "it3_protocol.h"
#include "robot_hal.h"
#include "telemetry.h"

#define DECODED_BYTES (IT3P_HEADER_BYTES + TELEM_PAYLOAD_BYTES + IT3P_CRC_BYTES)
/* header + payload + crc, COBS's code bytes (one per zero, a frame < 254 bytes) and the delimiter */
#define ENCODED_MAX (DECODED_BYTES + 2u)

static void put_i32(uint8_t *p, int32_t v) { it3p_put_u32(p, (uint32_t)v); }

/*
 * COBS of a frame shorter than 254 bytes (no 0xFF block) straight into the UART queue, then the
 * delimiter: the same bytes as it3p_encode, at a third of its cost on the AVR (its general encoder
 * reads each byte twice through a segment lookup and a sink call; a TELEM is sent every few
 * periods of a 2.5 ms budget).
 */
static void put_cobs(const uint8_t *data, uint8_t n)
{
    uint8_t start = 0u, i, k;
    for (i = 0u; i <= n; i++) {
        if (i == n || data[i] == 0u) {
            robot_uart_put((uint8_t)((uint8_t)(i - start) + 1u));
            for (k = start; k < i; k++) robot_uart_put(data[k]);
            start = (uint8_t)(i + 1u);
        }
    }
    robot_uart_put(0u);
}

uint8_t telemetry_send(uint16_t seq, const robot_status_t *s, const robot_extra_t *x)
{
    uint8_t frame[DECODED_BYTES];
    uint8_t *p = &frame[IT3P_HEADER_BYTES];
    if (robot_uart_free() < ENCODED_MAX) return 0u;
    frame[0] = IT3P_VERSION;
    frame[1] = IT3P_TELEM;
    it3p_put_u16(&frame[2], seq);
    it3p_put_u32(&p[0], s->period);
    put_i32(&p[4], s->r_um);
    put_i32(&p[8], s->y_um);
    put_i32(&p[12], s->u_mN);
    put_i32(&p[16], s->rate);
    it3p_put_u32(&p[20], s->work_cycles_max);
    it3p_put_u16(&p[24], s->faults);
    it3p_put_u16(&p[26], s->misses);
    p[28] = s->state;
    put_i32(&p[29], x->odometry_um);
    put_i32(&p[33], x->range_um);
    it3p_put_u16(&p[37], (uint16_t)x->accel_x);
    it3p_put_u16(&p[39], x->dropped);
    p[41] = 0u;                                   /* reserved */
    it3p_put_u16(&frame[IT3P_HEADER_BYTES + TELEM_PAYLOAD_BYTES],
                 it3p_crc16(frame, IT3P_HEADER_BYTES + TELEM_PAYLOAD_BYTES));
    put_cobs(frame, (uint8_t)DECODED_BYTES);
    return 1u;
}
