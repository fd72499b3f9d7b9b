/*
 * it3gen serial protocol: COBS framing, CRC-16/CCITT-FALSE, encoder, receiver.
 * See it3_protocol.h for the API and docs/protocol.md for the specification.
 *
 * Constraints kept here: C99, <stdint.h>/<stddef.h> only, no heap, no static
 * or const tables (on AVR a const table would live in RAM), every loop has a
 * compile-time or argument bound, and the receiver never writes outside
 * rx->buf whatever bytes arrive.
 */
#include "it3_protocol.h"

#define IT3P_COBS_BLOCK 254u   /* data bytes of a full (code 0xFF) COBS block */

/* ---- little-endian helpers --------------------------------------------- */

void it3p_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

void it3p_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}

uint16_t it3p_get_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}

uint32_t it3p_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

/* ---- CRC-16/CCITT-FALSE ------------------------------------------------- */

/* Table-free byte-wise form of the MSB-first CRC with polynomial 0x1021
 * (x^16 + x^12 + x^5 + 1): no RAM, a handful of shifts per byte. */
uint16_t it3p_crc16_update(uint16_t crc, const uint8_t *data, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++) {
        uint8_t x = (uint8_t)((uint8_t)(crc >> 8) ^ data[i]);
        x = (uint8_t)(x ^ (uint8_t)(x >> 4));
        crc = (uint16_t)((uint16_t)(crc << 8) ^ (uint16_t)((uint16_t)x << 12) ^ (uint16_t)((uint16_t)x << 5) ^ x);
    }
    return crc;
}

uint16_t it3p_crc16(const uint8_t *data, size_t n)
{
    return it3p_crc16_update(0xFFFFu, data, n);
}

/* ---- COBS encoder over up to three concatenated segments ---------------- */

typedef struct { const uint8_t *p[3]; size_t n[3]; } it3p_src_t;

static uint8_t src_at(const it3p_src_t *s, size_t i)
{
    if (i < s->n[0]) return s->p[0][i];
    i -= s->n[0];
    if (i < s->n[1]) return s->p[1][i];
    i -= s->n[1];
    return s->p[2][i];
}

/* Emits COBS(src) without delimiter; returns the number of bytes emitted.
 * Minimal form: a final full block (code 0xFF) is not followed by 0x01. */
static size_t cobs_core(const it3p_src_t *s, it3p_sink_fn sink, void *ctx)
{
    size_t total = s->n[0] + s->n[1] + s->n[2];
    size_t i = 0, emitted = 0, guard;
    /* Each pass consumes at least one input byte or ends: <= total + 1 passes. */
    for (guard = 0; guard <= total; guard++) {
        size_t run = 0, k;
        while (run < IT3P_COBS_BLOCK && i + run < total && src_at(s, i + run) != 0u) run++;
        sink(ctx, (uint8_t)(run + 1u));
        for (k = 0; k < run; k++) sink(ctx, src_at(s, i + k));
        emitted += run + 1u;
        i += run;
        if (i >= total) break;
        if (run < IT3P_COBS_BLOCK) {        /* src[i] is a zero: the code byte stands for it */
            i++;
            if (i >= total) {               /* data ended with a zero: an empty last block */
                sink(ctx, 1u);
                emitted++;
                break;
            }
        }
    }
    return emitted;
}

typedef struct { uint8_t *out; size_t cap; size_t n; } it3p_bufsink_t;

static void buf_sink(void *ctx, uint8_t byte)
{
    it3p_bufsink_t *bs = (it3p_bufsink_t *)ctx;
    if (bs->n < bs->cap) bs->out[bs->n] = byte;
    bs->n++;
}

size_t it3p_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap)
{
    it3p_src_t s;
    it3p_bufsink_t bs;
    s.p[0] = in; s.n[0] = n;
    s.p[1] = in; s.n[1] = 0;
    s.p[2] = in; s.n[2] = 0;
    bs.out = out; bs.cap = cap; bs.n = 0;
    (void)cobs_core(&s, buf_sink, &bs);
    return bs.n <= cap ? bs.n : 0u;
}

int it3p_cobs_decode(uint8_t *buf, size_t n, size_t *out_n)
{
    size_t r = 0, w = 0;
    /* The write index never passes the read index, so decoding in place is safe. */
    while (r < n) {                          /* r grows by >= 1 per pass */
        uint8_t code = buf[r++];
        size_t k;
        if (code == 0u) return -1;
        if ((size_t)(code - 1u) > n - r) return -1;
        for (k = 1u; k < code; k++) {
            uint8_t b = buf[r++];
            if (b == 0u) return -1;
            buf[w++] = b;
        }
        if (code != 0xFFu && r < n) buf[w++] = 0u;
    }
    *out_n = w;
    return 0;
}

/* ---- frames -------------------------------------------------------------- */

static int frame_src(const it3p_frame_t *f, uint8_t hdr[IT3P_HEADER_BYTES], uint8_t crc[IT3P_CRC_BYTES],
                     it3p_src_t *s)
{
    uint16_t c;
    if (f->len > IT3P_MAX_PAYLOAD) return -1;
    hdr[0] = (uint8_t)IT3P_VERSION;
    hdr[1] = f->type;
    it3p_put_u16(&hdr[2], f->seq);
    c = it3p_crc16_update(0xFFFFu, hdr, IT3P_HEADER_BYTES);
    c = it3p_crc16_update(c, f->payload, f->len);
    it3p_put_u16(crc, c);
    s->p[0] = hdr; s->n[0] = IT3P_HEADER_BYTES;
    s->p[1] = f->payload; s->n[1] = f->len;
    s->p[2] = crc; s->n[2] = IT3P_CRC_BYTES;
    return 0;
}

size_t it3p_encode_sink(const it3p_frame_t *f, it3p_sink_fn sink, void *ctx)
{
    uint8_t hdr[IT3P_HEADER_BYTES], crc[IT3P_CRC_BYTES];
    it3p_src_t s;
    size_t n;
    if (frame_src(f, hdr, crc, &s) != 0) return 0u;
    n = cobs_core(&s, sink, ctx);
    sink(ctx, 0u);
    return n + 1u;
}

size_t it3p_encode(const it3p_frame_t *f, uint8_t *out, size_t cap)
{
    it3p_bufsink_t bs;
    size_t n;
    bs.out = out; bs.cap = cap; bs.n = 0;
    n = it3p_encode_sink(f, buf_sink, &bs);
    return (n != 0u && bs.n <= cap) ? n : 0u;
}

/* ---- receiver ------------------------------------------------------------ */

static void sat_inc(uint16_t *c)
{
    if (*c != 0xFFFFu) (*c)++;
}

void it3p_rx_clear_counters(it3p_rx_t *rx)
{
    rx->frames_ok = 0;
    rx->crc_errors = 0;
    rx->framing_errors = 0;
    rx->truncated = 0;
    rx->oversize = 0;
    rx->version_errors = 0;
}

void it3p_rx_init(it3p_rx_t *rx)
{
    size_t i;
    for (i = 0; i < sizeof rx->buf; i++) rx->buf[i] = 0u;
    rx->n = 0;
    rx->discarding = 0;
    rx->synced = 0;
    it3p_rx_clear_counters(rx);
}

uint16_t it3p_rx_errors(const it3p_rx_t *rx)
{
    uint32_t sum = (uint32_t)rx->crc_errors + rx->framing_errors + rx->truncated + rx->oversize
                   + rx->version_errors;
    return sum > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)sum;
}

/* Decodes the n encoded bytes in rx->buf: the counter of the first check that fails, or NULL and *out. */
static uint16_t *check_frame(it3p_rx_t *rx, size_t n, it3p_frame_t *out)
{
    size_t dn, i;
    uint16_t len;
    if (it3p_cobs_decode(rx->buf, n, &dn) != 0) return &rx->framing_errors;
    if (dn > IT3P_MAX_DECODED) return &rx->oversize;
    if (dn < IT3P_HEADER_BYTES + IT3P_CRC_BYTES) return &rx->truncated;
    if (it3p_crc16(rx->buf, dn - IT3P_CRC_BYTES) != it3p_get_u16(&rx->buf[dn - IT3P_CRC_BYTES]))
        return &rx->crc_errors;
    if (rx->buf[0] != IT3P_VERSION) return &rx->version_errors;
    len = (uint16_t)(dn - IT3P_HEADER_BYTES - IT3P_CRC_BYTES);
    out->type = rx->buf[1];
    out->seq = it3p_get_u16(&rx->buf[2]);
    out->len = len;
    for (i = 0; i < len; i++) out->payload[i] = rx->buf[IT3P_HEADER_BYTES + i];
    return NULL;
}

int it3p_rx_byte(it3p_rx_t *rx, uint8_t byte, it3p_frame_t *out)
{
    size_t n;
    uint16_t *error;
    uint8_t synced;

    if (byte != 0u) {
        if (rx->discarding) return 0;
        if (rx->n >= sizeof rx->buf) {       /* encoded run exceeds the buffer */
            rx->n = 0;
            rx->discarding = 1u;             /* drop everything up to the next 0x00 */
            if (rx->synced) sat_inc(&rx->oversize);
            return 0;
        }
        rx->buf[rx->n] = byte;
        rx->n++;
        return 0;
    }

    /* 0x00: end of frame; the first one after init also ends what came before the receiver knew
     * where frames start (it may have joined one midway): dropped there, nothing is counted */
    n = rx->n;
    rx->n = 0;
    synced = rx->synced;
    rx->synced = 1u;
    if (rx->discarding) {                    /* already counted as oversize (if synced) */
        rx->discarding = 0;
        return 0;
    }
    if (n == 0u) return 0;                   /* idle / resync delimiter: not an error */
    if (n > sizeof rx->buf) n = sizeof rx->buf;   /* defensive: corrupted struct */
    error = check_frame(rx, n, out);
    if (error != NULL) {
        if (synced) sat_inc(error);
        return 0;
    }
    sat_inc(&rx->frames_ok);
    return 1;
}

uint8_t it3p_import_status(int import_result)
{
    if (import_result == 0) return IT3P_ACK_OK;  /* (no switch: avr-gcc would put its table in RAM) */
    if (import_result == -2) return IT3P_ACK_BAD_HEADER;
    if (import_result == -3) return IT3P_ACK_BAD_CRC;
    if (import_result == -4) return IT3P_ACK_OUT_OF_RANGE;
    return IT3P_ACK_IMPORT_FAILED;               /* -1, the length */
}
