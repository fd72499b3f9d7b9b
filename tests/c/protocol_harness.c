/*
 * Host test driver for firmware/core/it3_protocol.c (used by tests/test_protocol.py).
 *
 * Reads commands from stdin, one per line, writes one or more lines per command:
 *   E <type> <seq> <payloadhex|->   -> "<encodedhex>" (it3p_encode; checked equal to it3p_encode_sink) or "ERR"
 *   D <hex|->                       -> a fresh receiver is fed the bytes: "F <type> <seq> <payloadhex|->" per
 *                                      frame, then "C <frames_ok> <crc> <framing> <truncated> <oversize> <version>"
 *   X <hex|->                       -> "<hex>" raw COBS encode (no delimiter)
 *   Y <hex|->                       -> "<hex|->" raw COBS decode, or "ERR"
 *   K <hex|->                       -> "<crc16 decimal>"
 *   S                               -> "S <sizeof it3p_rx_t> <sizeof it3p_frame_t>"
 *   T                               -> "T ok" after the built-in self-tests (aborts on failure)
 *   Z <seed> <n>                    -> fuzz: n pseudo-random bytes mixed with valid, corrupted, truncated,
 *                                      oversize (long runs, 207 decoded bytes with a good CRC), too short
 *                                      and wrong-version frames; aborts on any inconsistency,
 *                                      else "Z ok <bytes> <frames> C ..."
 * Any failed check prints a message to stderr and aborts (non-zero exit).
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "it3_protocol.h"

#include "c_hex.h"

#define LINE_MAX_CHARS (1u << 21)
#define DATA_MAX (LINE_MAX_CHARS / 2u)

static char line[LINE_MAX_CHARS];
static uint8_t data[DATA_MAX];
static uint8_t enc[DATA_MAX + DATA_MAX / 254u + 8u];

#define CHECK(cond)                                                                   \
    do {                                                                              \
        if (!(cond)) {                                                                \
            fprintf(stderr, "protocol_harness: check failed at line %d: %s\n", __LINE__, #cond); \
            abort();                                                                  \
        }                                                                             \
    } while (0)

/* Parses a hex token ("-" = empty) into data; returns the byte count. */
static size_t parse_hex(const char *tok)
{
    return c_hex_parse(tok, data, DATA_MAX, "protocol_harness");
}

static void print_counters(const it3p_rx_t *rx)
{
    printf("C %u %u %u %u %u %u\n", (unsigned)rx->frames_ok, (unsigned)rx->crc_errors,
           (unsigned)rx->framing_errors, (unsigned)rx->truncated, (unsigned)rx->oversize,
           (unsigned)rx->version_errors);
}

static uint32_t error_sum(const it3p_rx_t *rx)
{
    return (uint32_t)rx->crc_errors + rx->framing_errors + rx->truncated + rx->oversize + rx->version_errors;
}

/* ---- sink used to check it3p_encode_sink against it3p_encode ---------------- */

typedef struct { uint8_t buf[IT3P_MAX_ENCODED + 8u]; size_t n; } sinkbuf_t;

static void sink_collect(void *ctx, uint8_t b)
{
    sinkbuf_t *s = (sinkbuf_t *)ctx;
    CHECK(s->n < sizeof s->buf);
    s->buf[s->n++] = b;
}

static size_t encode_checked(const it3p_frame_t *f, uint8_t *out, size_t cap)
{
    sinkbuf_t s;
    size_t n = it3p_encode(f, out, cap), ns;
    s.n = 0;
    ns = it3p_encode_sink(f, sink_collect, &s);
    if (f->len > IT3P_MAX_PAYLOAD) {
        CHECK(n == 0u && ns == 0u && s.n == 0u);
        return 0;
    }
    CHECK(ns == s.n && ns >= 2u && ns <= IT3P_MAX_ENCODED);
    CHECK(s.buf[ns - 1u] == 0u);
    CHECK(memchr(s.buf, 0, ns - 1u) == NULL);
    if (cap >= ns) {
        CHECK(n == ns && memcmp(out, s.buf, n) == 0);
    } else {
        CHECK(n == 0u);
    }
    return n;
}

/* ---- commands ------------------------------------------------------------------ */

static void cmd_encode(void)
{
    char *t = strtok(NULL, " \t\r\n");
    char *s = strtok(NULL, " \t\r\n");
    char *p = strtok(NULL, " \t\r\n");
    it3p_frame_t f;
    size_t n, len;
    uint8_t out[IT3P_MAX_ENCODED];
    if (t == NULL || s == NULL) exit(2);
    len = parse_hex(p);
    f.type = (uint8_t)strtoul(t, NULL, 0);
    f.seq = (uint16_t)strtoul(s, NULL, 0);
    if (len > IT3P_MAX_PAYLOAD) {
        /* cannot hold it in it3p_frame_t: check the length guard with a forged len instead */
        f.len = (uint16_t)len;
        memset(f.payload, 0x55, sizeof f.payload);
        CHECK(encode_checked(&f, out, sizeof out) == 0u);
        puts("ERR");
        return;
    }
    f.len = (uint16_t)len;
    memcpy(f.payload, data, len);
    n = encode_checked(&f, out, sizeof out);
    CHECK(n != 0u);
    c_hex_print(out, n);
    putchar('\n');
}

static void cmd_decode(void)
{
    size_t n = parse_hex(strtok(NULL, " \t\r\n")), i;
    it3p_rx_t rx;
    it3p_frame_t f;
    it3p_rx_init(&rx);
    for (i = 0; i < n; i++) {
        if (it3p_rx_byte(&rx, data[i], &f)) {
            CHECK(f.len <= IT3P_MAX_PAYLOAD);
            printf("F %u %u ", (unsigned)f.type, (unsigned)f.seq);
            c_hex_print(f.payload, f.len);
            putchar('\n');
        }
        CHECK(rx.n <= sizeof rx.buf);
    }
    print_counters(&rx);
}

static void cmd_cobs_encode(void)
{
    size_t n = parse_hex(strtok(NULL, " \t\r\n"));
    size_t m = it3p_cobs_encode(data, n, enc, sizeof enc);
    CHECK(m != 0u && m <= n + n / 254u + 1u);
    if (n != 0u && 2u * m <= sizeof enc)      /* cap one short: refused */
        CHECK(it3p_cobs_encode(data, n, enc + m, m - 1u) == 0u);
    c_hex_print(enc, m);
    putchar('\n');
}

static void cmd_cobs_decode(void)
{
    size_t n = parse_hex(strtok(NULL, " \t\r\n")), m = 0;
    if (it3p_cobs_decode(data, n, &m) != 0) {
        puts("ERR");
        return;
    }
    CHECK(m <= n);
    c_hex_print(data, m);
    putchar('\n');
}

static void cmd_crc(void)
{
    size_t n = parse_hex(strtok(NULL, " \t\r\n"));
    printf("%u\n", (unsigned)it3p_crc16(data, n));
}

/* ---- self-tests ---------------------------------------------------------------- */

static void feed(it3p_rx_t *rx, const uint8_t *p, size_t n, int *got, it3p_frame_t *f)
{
    size_t i;
    *got = 0;
    for (i = 0; i < n; i++) {
        if (it3p_rx_byte(rx, p[i], f)) (*got)++;
        CHECK(rx->n <= sizeof rx->buf);
    }
}

static void cmd_selftest(void)
{
    static const uint8_t check[] = "123456789";
    uint8_t b[8];
    uint8_t out[IT3P_MAX_ENCODED];
    it3p_frame_t f, g;
    it3p_rx_t rx;
    size_t n, m, i;
    int got;
    uint32_t k;

    /* CRC-16/CCITT-FALSE check value and empty input */
    CHECK(it3p_crc16(check, 9) == 0x29B1u);
    CHECK(it3p_crc16(check, 0) == 0xFFFFu);

    /* little-endian helpers */
    it3p_put_u16(b, 0xBEEFu);
    CHECK(b[0] == 0xEFu && b[1] == 0xBEu && it3p_get_u16(b) == 0xBEEFu);
    it3p_put_u32(b, 0xDEADBEEFul);
    CHECK(b[0] == 0xEFu && b[1] == 0xBEu && b[2] == 0xADu && b[3] == 0xDEu);
    CHECK(it3p_get_u32(b) == 0xDEADBEEFul);

    /* length guard and cap */
    memset(&f, 0, sizeof f);
    f.type = IT3P_INFO;
    f.len = IT3P_MAX_PAYLOAD + 1u;
    CHECK(encode_checked(&f, out, sizeof out) == 0u);
    f.len = 0;
    n = it3p_encode(&f, out, sizeof out);
    CHECK(n == 8u);                         /* 6 decoded bytes, no zero: 1 code + 6 + delimiter */
    CHECK(it3p_encode(&f, out, n - 1u) == 0u);
    CHECK(it3p_encode(&f, out, 0u) == 0u);

    /* the longest frame fits IT3P_MAX_ENCODED exactly; find one that is a single 207-byte COBS block */
    f.type = IT3P_MEAS;
    for (k = 0; k < 65536ul; k++) {       /* find a seq whose frame has no zero byte at all */
        f.seq = (uint16_t)k;
        f.len = IT3P_MAX_PAYLOAD;
        memset(f.payload, 0xA5, IT3P_MAX_PAYLOAD);
        n = it3p_encode(&f, out, sizeof out);
        CHECK(n == IT3P_MAX_ENCODED);        /* < 254 decoded bytes: COBS adds exactly one byte */
        if (out[0] == IT3P_MAX_DECODED + 1u) break;
    }
    CHECK(n == IT3P_MAX_ENCODED);
    CHECK(out[0] == IT3P_MAX_DECODED + 1u);
    it3p_rx_init(&rx);
    feed(&rx, out, n, &got, &g);
    CHECK(got == 1 && g.len == IT3P_MAX_PAYLOAD && g.seq == f.seq && rx.frames_ok == 1u);

    /* cobs decode rejects a zero byte and a block running past the end */
    b[0] = 0x03; b[1] = 0x11; b[2] = 0x00;
    CHECK(it3p_cobs_decode(b, 3, &m) == -1);
    b[0] = 0x05; b[1] = 0x11; b[2] = 0x22;
    CHECK(it3p_cobs_decode(b, 3, &m) == -1);
    b[0] = 0x01;
    CHECK(it3p_cobs_decode(b, 1, &m) == 0 && m == 0u);

    /* counters saturate at 65535, and so does their sum */
    it3p_rx_init(&rx);
    b[0] = 0x01; b[1] = 0x00;             /* decodes to zero bytes: truncated */
    for (k = 0; k < 70000ul; k++) feed(&rx, b, 2, &got, &g);
    CHECK(rx.truncated == 0xFFFFu && it3p_rx_errors(&rx) == 0xFFFFu);
    b[0] = 0x09; b[1] = 0x00;             /* block past the end: framing */
    feed(&rx, b, 2, &got, &g);
    CHECK(rx.framing_errors == 1u && it3p_rx_errors(&rx) == 0xFFFFu);

    /* in sync, a run longer than the buffer is one oversize error, then resync */
    it3p_rx_init(&rx);
    b[0] = 0x00;
    feed(&rx, b, 1, &got, &g);
    memset(out, 0x42, sizeof out);
    for (i = 0; i < 3u; i++) feed(&rx, out, sizeof out, &got, &g);
    CHECK(rx.oversize == 1u && rx.discarding == 1u && rx.n == 0u);
    f.type = IT3P_STOP; f.seq = 7; f.len = 0;
    n = it3p_encode(&f, out, sizeof out);
    feed(&rx, out, n, &got, &g);          /* its delimiter only ends the discarded run */
    CHECK(got == 0 && rx.discarding == 0u);
    feed(&rx, out, n, &got, &g);
    CHECK(got == 1 && g.type == IT3P_STOP && g.seq == 7u && rx.frames_ok == 1u && rx.oversize == 1u);

    /* clearing the counters keeps the frame in progress */
    feed(&rx, out, n - 3u, &got, &g);
    it3p_rx_clear_counters(&rx);
    CHECK(rx.frames_ok == 0u && it3p_rx_errors(&rx) == 0u && rx.synced == 1u);
    feed(&rx, out + n - 3u, 3u, &got, &g);
    CHECK(got == 1 && g.type == IT3P_STOP && rx.frames_ok == 1u && it3p_rx_errors(&rx) == 0u);

    puts("T ok");
}

/* ---- fuzz ---------------------------------------------------------------------- */

static uint64_t lcg_state;

static uint32_t rnd(void)
{
    lcg_state = lcg_state * 6364136223846793005ull + 1442695040888963407ull;
    return (uint32_t)(lcg_state >> 33);
}

static uint32_t rnd_below(uint32_t n) { return n ? rnd() % n : 0u; }

static void random_frame(it3p_frame_t *f)
{
    uint16_t i;
    uint32_t style = rnd_below(3);
    f->type = (uint8_t)rnd();
    f->seq = (uint16_t)rnd();
    f->len = (uint16_t)rnd_below(IT3P_MAX_PAYLOAD + 1u);
    for (i = 0; i < f->len; i++) {
        uint8_t v = (uint8_t)rnd();
        if (style == 1u) v = (uint8_t)(v & 0x01u);   /* many zeros */
        if (style == 2u) v = (uint8_t)(v | 0x01u);   /* no zeros: long runs */
        f->payload[i] = v;
    }
}

typedef struct {
    it3p_rx_t rx;
    it3p_frame_t f;
    uint32_t fed, delimiters, frames;
} fuzz_t;

static int fuzz_byte(fuzz_t *z, uint8_t b)
{
    it3p_rx_t before = z->rx;
    int r = it3p_rx_byte(&z->rx, b, &z->f);
    z->fed++;
    if (b == 0u) z->delimiters++;
    CHECK(z->rx.n <= sizeof z->rx.buf);
    CHECK(r == 0 || r == 1);
    CHECK(z->rx.frames_ok >= before.frames_ok && error_sum(&z->rx) >= error_sum(&before));
    /* one byte changes at most one counter by one */
    CHECK((uint32_t)(z->rx.frames_ok - before.frames_ok) + (error_sum(&z->rx) - error_sum(&before)) <= 1u);
    if (r) {
        CHECK(b == 0u && z->f.len <= IT3P_MAX_PAYLOAD);
        CHECK(z->rx.frames_ok == (uint16_t)(before.frames_ok + 1u) || before.frames_ok == 0xFFFFu);
        z->frames++;
    }
    if (b == 0u) CHECK(z->rx.n == 0u && z->rx.discarding == 0u);
    return r;
}

static int fuzz_bytes(fuzz_t *z, const uint8_t *p, size_t n)
{
    size_t i;
    int got = 0;
    for (i = 0; i < n; i++) got += fuzz_byte(z, p[i]);
    return got;
}

/* raw (decoded) bytes COBS-encoded into out with the delimiter; returns the length */
static size_t cobs_frame(const uint8_t *raw, size_t len, uint8_t *out, size_t cap)
{
    size_t n = it3p_cobs_encode(raw, len, out, cap);
    CHECK(n != 0u && n < cap);
    out[n++] = 0;
    return n;
}

/* After a resync zero, the n bytes give no frame and add exactly one to *counter. */
static void expect_one_error(fuzz_t *z, const uint8_t *p, size_t n, const uint16_t *counter)
{
    uint16_t before;
    (void)fuzz_byte(z, 0);
    before = *counter;
    CHECK(fuzz_bytes(z, p, n) == 0);
    CHECK(*counter == (uint16_t)(before + 1u));
}

static void cmd_fuzz(void)
{
    char *s = strtok(NULL, " \t\r\n");
    char *c = strtok(NULL, " \t\r\n");
    uint32_t total, i;
    static fuzz_t z;
    it3p_frame_t f;
    uint8_t out[IT3P_MAX_ENCODED + 8u];
    uint8_t raw[IT3P_MAX_DECODED + 8u];
    size_t n;
    if (s == NULL || c == NULL) exit(2);
    lcg_state = strtoull(s, NULL, 0);
    total = (uint32_t)strtoul(c, NULL, 0);
    memset(&z, 0xA5, sizeof z);            /* init must not rely on a zeroed struct */
    it3p_rx_init(&z.rx);
    z.fed = z.delimiters = z.frames = 0;

    while (z.fed < total) {
        uint32_t kind = rnd_below(10);
        switch (kind) {
        case 0: /* uniform garbage */
        case 1: /* garbage with many zeros */
            n = rnd_below(300);
            for (i = 0; i < n; i++) {
                uint8_t b = (uint8_t)rnd();
                if (kind == 1u && rnd_below(4) == 0u) b = 0;
                (void)fuzz_byte(&z, b);
            }
            break;
        case 2: /* intact frame after a resync zero: must come out exactly */
        case 3: {
            it3p_frame_t g;
            uint16_t ok0;
            random_frame(&f);
            n = encode_checked(&f, out, sizeof out);
            CHECK(n >= 2u);
            (void)fuzz_byte(&z, 0);
            ok0 = z.rx.frames_ok;
            CHECK(fuzz_bytes(&z, out, n - 1u) == 0);
            CHECK(fuzz_byte(&z, 0) == 1);
            g = z.f;
            CHECK(g.type == f.type && g.seq == f.seq && g.len == f.len);
            CHECK(memcmp(g.payload, f.payload, f.len) == 0);
            CHECK(z.rx.frames_ok == (uint16_t)(ok0 + 1u) || ok0 == 0xFFFFu);
            break;
        }
        case 4: /* corrupted frame: one byte replaced, possibly by 0x00 */
            random_frame(&f);
            n = encode_checked(&f, out, sizeof out);
            out[rnd_below((uint32_t)n - 1u)] = (uint8_t)rnd();
            (void)fuzz_bytes(&z, out, n);
            break;
        case 5: /* truncated encoding: a prefix without delimiter, the stream goes on */
            random_frame(&f);
            n = encode_checked(&f, out, sizeof out);
            (void)fuzz_bytes(&z, out, rnd_below((uint32_t)n));
            break;
        case 6: { /* long non-zero run, then a delimiter: exactly one oversize */
            uint16_t ov0;
            uint32_t len = 209u + rnd_below(400);
            (void)fuzz_byte(&z, 0);
            ov0 = z.rx.oversize;
            for (i = 0; i < len; i++) (void)fuzz_byte(&z, (uint8_t)(1u + rnd_below(255)));
            (void)fuzz_byte(&z, 0);
            CHECK(z.rx.oversize == (uint16_t)(ov0 + 1u));
            break;
        }
        case 7: { /* wrong version with a good CRC: exactly one version error */
            random_frame(&f);
            raw[0] = (uint8_t)(2u + rnd_below(254));
            raw[1] = f.type;
            it3p_put_u16(&raw[2], f.seq);
            memcpy(&raw[4], f.payload, f.len);
            it3p_put_u16(&raw[4u + f.len], it3p_crc16(raw, 4u + f.len));
            n = cobs_frame(raw, 6u + f.len, out, sizeof out);
            expect_one_error(&z, out, n, &z.rx.version_errors);
            break;
        }
        case 8: /* 207 decoded bytes (payload 201) with a good CRC: exactly one oversize */
            raw[0] = (uint8_t)IT3P_VERSION;
            for (i = 1; i < IT3P_MAX_DECODED - 1u; i++) raw[i] = (uint8_t)rnd();
            it3p_put_u16(&raw[IT3P_MAX_DECODED - 1u], it3p_crc16(raw, IT3P_MAX_DECODED - 1u));
            n = cobs_frame(raw, IT3P_MAX_DECODED + 1u, out, sizeof out);
            CHECK(n == IT3P_MAX_ENCODED + 1u);   /* fills the receive buffer exactly, then the delimiter */
            expect_one_error(&z, out, n, &z.rx.oversize);
            break;
        default: { /* 1..5 decoded bytes: exactly one truncated */
            size_t len = 1u + rnd_below(5);
            for (i = 0; i < len; i++) raw[i] = (uint8_t)rnd();
            n = cobs_frame(raw, len, out, sizeof out);
            expect_one_error(&z, out, n, &z.rx.truncated);
            break;
        }
        }
    }
    /* every dropped or accepted frame ended at a delimiter, except an oversize run still in progress */
    CHECK((uint32_t)z.rx.frames_ok + error_sum(&z.rx) <= z.delimiters + 1u);
    CHECK(z.rx.frames_ok == (z.frames > 0xFFFFu ? 0xFFFFu : z.frames));
    CHECK(it3p_rx_errors(&z.rx) == (error_sum(&z.rx) > 0xFFFFu ? 0xFFFFu : error_sum(&z.rx)));
    printf("Z ok %lu %lu ", (unsigned long)z.fed, (unsigned long)z.frames);
    print_counters(&z.rx);
}

int main(void)
{
    while (fgets(line, sizeof line, stdin) != NULL) {
        char *cmd;
        if (strchr(line, '\n') == NULL && !feof(stdin)) {
            fprintf(stderr, "protocol_harness: line too long\n");
            return 2;
        }
        cmd = strtok(line, " \t\r\n");
        if (cmd == NULL) continue;
        switch (cmd[0]) {
        case 'E': cmd_encode(); break;
        case 'D': cmd_decode(); break;
        case 'X': cmd_cobs_encode(); break;
        case 'Y': cmd_cobs_decode(); break;
        case 'K': cmd_crc(); break;
        case 'S': printf("S %u %u\n", (unsigned)sizeof(it3p_rx_t), (unsigned)sizeof(it3p_frame_t)); break;
        case 'T': cmd_selftest(); break;
        case 'Z': cmd_fuzz(); break;
        default:
            fprintf(stderr, "protocol_harness: unknown command %s\n", cmd);
            return 2;
        }
        fflush(stdout);
    }
    return 0;
}
