/*
 * it3gen radio payloads: encoder, decoder and the retransmission rule.
 * See it3_radio.h for the API and docs/protocol.md ("Radio payloads") for
 * the specification.  C99, no heap, no static or const tables, every index
 * bounded by IT3RP_PAYLOAD_BYTES; the CRC is it3_protocol's.
 */
#include "it3_radio.h"
#include "it3_protocol.h"

/* Body offsets of TELEM (26 bytes, all used). */
enum { TELEM_PERIOD = 0, TELEM_R = 4, TELEM_Y = 8, TELEM_U = 12, TELEM_E1HAT = 14, TELEM_THETA = 16,
       TELEM_JA = 18, TELEM_DELTA = 20, TELEM_RATE = 22, TELEM_FAULTS = 24, TELEM_MISSES = 25 };

#define BODY(p) ((p) + IT3RP_HEADER_BYTES)

static uint16_t sat_i16(int32_t v)     /* saturated to int16, as its two's complement bits */
{
    if (v > 32767) v = 32767;
    if (v < -32768) v = -32768;
    return (uint16_t)(v & 0xFFFF);
}

#define F16_MAX 0x7BFFu               /* 65504, the largest finite binary16 */

uint16_t it3rp_f16_of_fixed(int32_t q, int8_t frac)
{
    uint32_t m = q < 0 ? 0u - (uint32_t)q : (uint32_t)q;
    uint32_t kept, rest, sticky = 0u, h;
    int16_t e = (int16_t)(31 - frac);         /* value = (m 2^-31) 2^e once m's top bit is bit 31 */
    if (m == 0u) return 0u;
    while ((m & 0x80000000u) == 0u) {         /* at most 31 shifts */
        m <<= 1;
        e--;
    }
    if (e > 15) return F16_MAX;
    if (e < -25) return 0u;                   /* below 2^-25, half the smallest subnormal: 0 */
    while (e < -14) {                         /* a subnormal: the exponent stays -14, the bits move right */
        sticky |= m & 1u;                     /* at most 11 shifts */
        m >>= 1;
        e++;
    }
    kept = m >> 21;                           /* the hidden bit (0 for a subnormal) and 10 mantissa bits */
    rest = (m & 0x1FFFFFu) | sticky;          /* the bits shifted out; 0x100000 is exactly half */
    /* exponent field e + 15, plus the hidden bit counted into it; rounded to nearest, ties to even
     * (a carry out of the mantissa goes into the exponent, as binary16 wants) */
    h = ((uint32_t)(e + 14) << 10) + kept + (uint32_t)(rest > 0x100000u || (rest == 0x100000u && (kept & 1u)));
    return (uint16_t)(h > F16_MAX ? F16_MAX : h);
}

/* Body bytes each type uses (PARAM_WRITE/PARAM_DATA: 3 + len); -1 for an unknown type. */
static int body_bytes(uint8_t type, uint8_t param_len)
{
    switch (type) {
    case IT3RP_START: case IT3RP_STOP: case IT3RP_PARAM_COMMIT: return 0;
    case IT3RP_SET_AMPLITUDE: return 4;
    case IT3RP_PARAM_READ: return 3;
    case IT3RP_ACK: return 4;
    case IT3RP_PARAM_WRITE: case IT3RP_PARAM_DATA: return 3 + (int)param_len;
    case IT3RP_TELEM: return (int)IT3RP_BODY_BYTES;
    default: return -1;
    }
}

static void encode_telem(const it3rp_telem_t *t, uint8_t *b)
{
    it3p_put_u32(&b[TELEM_PERIOD], t->period);
    it3p_put_u32(&b[TELEM_R], (uint32_t)t->r_um);
    it3p_put_u32(&b[TELEM_Y], (uint32_t)t->y_um);
    it3p_put_u16(&b[TELEM_U], sat_i16(t->u_mN));
    it3p_put_u16(&b[TELEM_E1HAT], sat_i16(t->e1hat_um));
    it3p_put_u16(&b[TELEM_THETA], t->theta_a_max_f16);
    it3p_put_u16(&b[TELEM_JA], t->ja_hat_f16);
    it3p_put_u16(&b[TELEM_DELTA], t->delta_hat_f16);
    it3p_put_u16(&b[TELEM_RATE], sat_i16(t->rate));
    b[TELEM_FAULTS] = (uint8_t)t->faults;
    b[TELEM_MISSES] = (uint8_t)(t->misses > IT3RP_TELEM_MISSES_MAX ? IT3RP_TELEM_MISSES_MAX : t->misses);
}

#ifndef IT3RP_ROBOT_SIDE
static int32_t get_i16(const uint8_t *p)
{
    uint16_t u = it3p_get_u16(p);
    return u >= 0x8000u ? (int32_t)u - 65536 : (int32_t)u;
}

static int32_t get_i32(const uint8_t *p)
{
    uint32_t u = it3p_get_u32(p);
    /* two's complement back to int32 without an implementation-defined conversion */
    return u >= 0x80000000u ? -(int32_t)(~u) - 1 : (int32_t)u;
}

static void decode_telem(const uint8_t *b, it3rp_telem_t *t)
{
    t->period = it3p_get_u32(&b[TELEM_PERIOD]);
    t->r_um = get_i32(&b[TELEM_R]);
    t->y_um = get_i32(&b[TELEM_Y]);
    t->u_mN = get_i16(&b[TELEM_U]);
    t->e1hat_um = get_i16(&b[TELEM_E1HAT]);
    t->theta_a_max_f16 = it3p_get_u16(&b[TELEM_THETA]);
    t->ja_hat_f16 = it3p_get_u16(&b[TELEM_JA]);
    t->delta_hat_f16 = it3p_get_u16(&b[TELEM_DELTA]);
    t->rate = get_i16(&b[TELEM_RATE]);
    t->faults = b[TELEM_FAULTS];
    t->misses = b[TELEM_MISSES];
}
#endif

/* A robot-side build (IT3RP_ROBOT_SIDE, the robot's flash) encodes only what the robot sends (TELEM,
 * ACK, PARAM_DATA) and decodes only the commands; the others are IT3RP_ERR_TYPE there. */
#ifdef IT3RP_ROBOT_SIDE
#define ROBOT_SENDS(type) ((type) == IT3RP_TELEM || (type) == IT3RP_ACK || (type) == IT3RP_PARAM_DATA)
#define SIDE_ENCODES(type) ROBOT_SENDS(type)
#define SIDE_DECODES(type) (!ROBOT_SENDS(type))
#else
#define SIDE_ENCODES(type) 1
#define SIDE_DECODES(type) 1
#endif

int it3rp_encode(const it3rp_msg_t *m, uint8_t out[IT3RP_PAYLOAD_BYTES])
{
    uint8_t *b = BODY(out);
    uint8_t i;
    int used = body_bytes(m->type, 0u);
    if (used < 0 || !SIDE_ENCODES(m->type)) return IT3RP_ERR_TYPE;
    for (i = 0; i < IT3RP_PAYLOAD_BYTES; i++) out[i] = 0u;
    out[0] = (uint8_t)IT3RP_VERSION;
    out[1] = m->type;
    it3p_put_u16(&out[2], m->seq);
    switch (m->type) {
#ifndef IT3RP_ROBOT_SIDE
    case IT3RP_SET_AMPLITUDE:
        if (m->body.amplitude_q16 > IT3RP_AMPLITUDE_MAX_Q16) return IT3RP_ERR_VALUE;
        it3p_put_u32(b, m->body.amplitude_q16);
        break;
    case IT3RP_PARAM_READ:
        if (m->body.param.len == 0u || m->body.param.len > IT3RP_PARAM_CHUNK_MAX) return IT3RP_ERR_BODY;
        it3p_put_u16(b, m->body.param.offset);
        b[2] = m->body.param.len;
        break;
#endif
    case IT3RP_PARAM_WRITE: case IT3RP_PARAM_DATA:
        if (m->body.param.len > IT3RP_PARAM_CHUNK_MAX) return IT3RP_ERR_BODY;
        it3p_put_u16(b, m->body.param.offset);
        b[2] = m->body.param.len;
        for (i = 0; i < m->body.param.len; i++) b[3u + i] = m->body.param.data[i];
        break;
    case IT3RP_ACK:
        b[0] = m->body.ack.acked_type;
        it3p_put_u16(&b[1], m->body.ack.acked_seq);
        b[3] = m->body.ack.status;
        break;
    case IT3RP_TELEM:
        if (m->body.telem.faults > IT3RP_TELEM_FAULTS_MAX) return IT3RP_ERR_VALUE;
        encode_telem(&m->body.telem, b);
        break;
    default:                                  /* START, STOP, PARAM_COMMIT: no body */
        break;
    }
    it3p_put_u16(&out[IT3RP_CRC_OFFSET], it3p_crc16(out, IT3RP_CRC_OFFSET));
    return IT3RP_OK;
}

int it3rp_decode(const uint8_t *p, size_t n, it3rp_msg_t *m)
{
    const uint8_t *b = BODY(p);
    uint8_t i, len = 0u;
    int used;
    if (n != IT3RP_PAYLOAD_BYTES) return IT3RP_ERR_LENGTH;
    if (it3p_crc16(p, IT3RP_CRC_OFFSET) != it3p_get_u16(&p[IT3RP_CRC_OFFSET])) return IT3RP_ERR_CRC;
    if (p[0] != IT3RP_VERSION) return IT3RP_ERR_VERSION;
    if (p[1] == IT3RP_PARAM_READ || p[1] == IT3RP_PARAM_WRITE || p[1] == IT3RP_PARAM_DATA) {
        len = b[2];
        if (len > IT3RP_PARAM_CHUNK_MAX) return IT3RP_ERR_BODY;
        if (p[1] == IT3RP_PARAM_READ && len == 0u) return IT3RP_ERR_BODY;
    }
    used = body_bytes(p[1], p[1] == IT3RP_PARAM_READ ? 0u : len);
    if (used < 0 || !SIDE_DECODES(p[1])) return IT3RP_ERR_TYPE;
    for (i = (uint8_t)used; i < IT3RP_BODY_BYTES; i++)       /* one encoding per message */
        if (b[i] != 0u) return IT3RP_ERR_BODY;
    m->type = p[1];
    m->seq = it3p_get_u16(&p[2]);
    switch (m->type) {
    case IT3RP_SET_AMPLITUDE:
        m->body.amplitude_q16 = it3p_get_u32(b);
        if (m->body.amplitude_q16 > IT3RP_AMPLITUDE_MAX_Q16) return IT3RP_ERR_VALUE;
        break;
    case IT3RP_PARAM_READ: case IT3RP_PARAM_WRITE: case IT3RP_PARAM_DATA:
        m->body.param.offset = it3p_get_u16(b);
        m->body.param.len = len;
        for (i = 0; i < IT3RP_PARAM_CHUNK_MAX; i++)
            m->body.param.data[i] = (m->type != IT3RP_PARAM_READ && i < len) ? b[3u + i] : 0u;
        break;
#ifndef IT3RP_ROBOT_SIDE
    case IT3RP_ACK:
        m->body.ack.acked_type = b[0];
        m->body.ack.acked_seq = it3p_get_u16(&b[1]);
        m->body.ack.status = b[3];
        break;
    case IT3RP_TELEM:
        decode_telem(b, &m->body.telem);
        break;
#endif
    default:
        break;
    }
    return IT3RP_OK;
}

int it3rp_ack_status(int decode_result)
{
    switch (decode_result) {
    case IT3RP_OK: return (int)IT3P_ACK_OK;
    case IT3RP_ERR_TYPE: return (int)IT3P_ACK_UNKNOWN_TYPE;
    case IT3RP_ERR_BODY: return (int)IT3P_ACK_BAD_LENGTH;
    case IT3RP_ERR_VALUE: return (int)IT3P_ACK_OUT_OF_RANGE;
    default: return -1;                       /* length, crc, version: dropped, no answer */
    }
}

void it3rp_seen_init(it3rp_seen_t *s)
{
    s->seq = 0u;
    s->type = 0u;
    s->status = 0u;
    s->valid = 0u;
}

int it3rp_seen(const it3rp_seen_t *s, uint8_t type, uint16_t seq)
{
    return (s->valid && s->type == type && s->seq == seq) ? 1 : 0;
}

void it3rp_seen_done(it3rp_seen_t *s, uint8_t type, uint16_t seq, uint8_t status)
{
    s->seq = seq;
    s->type = type;
    s->status = status;
    s->valid = 1u;
}
