/* Stub controller: see stub_controller.h. */
#include "stub_controller.h"
#include "it3_protocol.h"   /* it3p_crc16 */

#define THETA_END (STUB_EXPORT_HEADER + 4u * STUB_N_THETA)   /* first CRC byte */

static int32_t sat32(int64_t v, int32_t lim, uint32_t *overflows)
{
    if (v > lim) { (*overflows)++; return lim; }
    if (v < -(int64_t)lim) { (*overflows)++; return -lim; }
    return (int32_t)v;
}

void stub_init(stub_state_t *s)
{
    uint8_t i;
    for (i = 0; i < STUB_N_THETA; i++) s->theta[i] = 0;
    s->steps = 0;
    s->overflows = 0;
}

void stub_safe_output(stub_outputs_t *out)
{
    uint8_t c;
    for (c = 0; c < STUB_N_CHANNELS; c++) out->u[c] = 0;
}

void stub_step(stub_state_t *s, const stub_inputs_t *in, stub_outputs_t *out)
{
    int64_t e64 = (int64_t)in->y[0] - (int64_t)in->ref[0];
    int32_t e = sat32(e64, INT32_MAX, &s->overflows);
    int64_t p = -((int64_t)STUB_K_Q16 * (int64_t)e);
    uint8_t j = (uint8_t)(s->steps & (STUB_N_THETA - 1u));
    int64_t t = (int64_t)s->theta[j] + (int64_t)(e / 16) + 1;   /* e >> 4, rounded toward 0 */

    out->u[0] = sat32(p / 65536, STUB_U_MAX_Q16, &s->overflows);  /* (-(K e)) >> 16, toward 0 */
    s->theta[j] = sat32(t, STUB_THETA_MAX_Q16, &s->overflows);
    s->steps++;
}

uint32_t stub_overflow_count(const stub_state_t *s)
{
    return s->overflows;
}

/* Image bytes 0 .. THETA_END-1 of the live state (no CRC). */
static uint8_t image_byte(const uint8_t hdr[STUB_EXPORT_HEADER], const stub_state_t *s, uint16_t k)
{
    if (k < STUB_EXPORT_HEADER) return hdr[k];
    k = (uint16_t)(k - STUB_EXPORT_HEADER);
    return (uint8_t)(((uint32_t)s->theta[k >> 2] >> (8u * (k & 3u))) & 0xFFu);
}

static uint16_t image_crc(const uint8_t hdr[STUB_EXPORT_HEADER], const stub_state_t *s)
{
    uint8_t buf[THETA_END];
    uint16_t k;
    for (k = 0; k < THETA_END; k++) buf[k] = image_byte(hdr, s, k);
    return it3p_crc16(buf, THETA_END);
}

static void export_header(uint8_t hdr[STUB_EXPORT_HEADER])
{
    hdr[0] = (uint8_t)(STUB_MAGIC & 0xFFu);
    hdr[1] = (uint8_t)(STUB_MAGIC >> 8);
    hdr[2] = (uint8_t)STUB_IMAGE_VERSION;
    hdr[3] = (uint8_t)STUB_N_THETA;
}

uint8_t stub_export_byte(const stub_state_t *s, uint16_t k)
{
    uint8_t hdr[STUB_EXPORT_HEADER];
    uint16_t crc;
    if (k >= STUB_EXPORT_BYTES) return 0;
    export_header(hdr);
    if (k < THETA_END) return image_byte(hdr, s, k);
    crc = image_crc(hdr, s);
    if (k == THETA_END) return (uint8_t)(crc & 0xFFu);
    return (uint8_t)(crc >> 8);
}

static int32_t get_i32(const uint8_t *p)
{
    return (int32_t)((uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24));
}

int stub_import(stub_state_t *s, const uint8_t *buf, uint16_t len)
{
    uint8_t hdr[STUB_EXPORT_HEADER];
    uint16_t crc;
    uint8_t i;
    if (len != STUB_EXPORT_BYTES) return -1;
    export_header(hdr);
    for (i = 0; i < STUB_EXPORT_HEADER; i++)
        if (buf[i] != hdr[i]) return -2;
    crc = (uint16_t)(buf[THETA_END] | ((uint16_t)buf[THETA_END + 1u] << 8));
    if (it3p_crc16(buf, THETA_END) != crc) return -3;
    for (i = 0; i < STUB_N_THETA; i++) {
        int32_t t = get_i32(&buf[STUB_EXPORT_HEADER + 4u * i]);   /* two's complement targets only */
        if (t > STUB_THETA_MAX_Q16 || t < -STUB_THETA_MAX_Q16) return -4;
    }
    for (i = 0; i < STUB_N_THETA; i++) s->theta[i] = get_i32(&buf[STUB_EXPORT_HEADER + 4u * i]);
    return 0;
}
