/* The TELEM frame: robot_status and the extras, little-endian, framed by it3_protocol (telemetry.h). */
#include <stddef.h>

#include "it3_protocol.h"
#include "robot_hal.h"
#include "telemetry.h"

static it3p_frame_t s_frame;

static void put_i32(uint8_t *p, int32_t v) { it3p_put_u32(p, (uint32_t)v); }

static void uart_sink(void *ctx, uint8_t byte)
{
    (void)ctx;
    robot_uart_put(byte);
}

uint8_t telemetry_send(uint16_t seq, const robot_status_t *s, const robot_extra_t *x)
{
    uint8_t *p = s_frame.payload;
    /* header 4 + payload + crc 2, one COBS overhead byte per 254 and the delimiter */
    const uint16_t encoded = (uint16_t)(IT3P_HEADER_BYTES + TELEM_PAYLOAD_BYTES + IT3P_CRC_BYTES + 2u);
    if (robot_uart_free() < encoded) return 0u;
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
    s_frame.type = TELEM_TYPE;
    s_frame.seq = seq;
    s_frame.len = TELEM_PAYLOAD_BYTES;
    (void)it3p_encode_sink(&s_frame, uart_sink, NULL);
    return 1u;
}
