/*
 * runtime_fixed_test.c - unit test of the fixed-point runtime, templates/runtime/it3r_fixed.h.
 *
 * Every function is checked against an exact reference in 64-bit integers (tanh: long double)
 * at the edges, over sweeps and at values of a fixed-seed PRNG. tests/test_runtime.py builds it
 * with the runtime's contract (codegen/c_runtime.py) as -D defines and runs it on the host,
 * with and without __AVR__ (the AVR forms of the products), and in simavr.
 *
 * Output: "FAIL <function>: <check> a=.. b=.. got=.. want=.." per failed check (at most
 * MAX_FAIL_LINES per function), "sum <function> <hex>" per function (a hash of its results: the
 * same in every build), "worst <what>: <value>" lines, then "checks N failures M"; exit status 1
 * on a failure.
 * THIN=n makes every sweep 2^n times sparser (for simavr); PART=1, 2 or 3 runs one part of the
 * functions (the ATmega328P's flash holds one at a time; 3: the sparse FLS's kernels), the others not
 * compiled in.
 */
#include <float.h>
#include <stddef.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>

#if !defined(TANH_X_FRAC) || !defined(UNIT_FRAC) || !defined(EXT_BITS) || !defined(TANH_MAX) \
    || !defined(TANH_ERROR_BOUND) || !defined(RECIP_REL_ERROR)
#error "define the runtime's contract (codegen/c_runtime.py), as tests/test_runtime.py does"
#endif
#ifndef THIN
#define THIN 0
#endif
#define MAX_FAIL_LINES 5000u                /* per function */
#if defined(PART)
#pragma GCC diagnostic ignored "-Wunused-function"   /* the other parts' cases */
#define IN_PART(n) (PART == (n))
#else
#define IN_PART(n) 1
#endif

typedef struct {
    uint32_t overflow_count;
} it3r_state_t;

#if defined(__AVR_ARCH__)          /* avr-gcc itself (the host build with -D__AVR__ is not): tables in flash */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#define IT3R_ROM const PROGMEM
#define IT3R_ROM_U16(ptr) pgm_read_word(ptr)
#define IT3R_ROM_I32(ptr) ((int32_t)pgm_read_dword(ptr))
#endif
#include "it3r_fixed.h"
#if defined(__AVR_ARCH__) && defined(PART) && PART == 3 && !defined(IT3R_SMALL_CODE) \
    && !(defined(IT3R_ZETA4) && defined(IT3R_THETA_ASM))
#error "the sparse FLS's kernels are not in the AVR image"
#endif

#define STEP(s) ((uint32_t)(s) << THIN)     /* stride of a sweep */
#define COUNT(n) ((uint32_t)(n) >> THIN)    /* number of cases of a sweep */
#define ONE ((int32_t)1 << UNIT_FRAC)
#define TWO63 ((uint64_t)1 << 63)

/* ---- reporting ---------------------------------------------------------------------------- */

static const char *section;
static uint32_t hash, n_checks, n_failures, section_failures, rng;

static void put_i64(int64_t v)
{
    char buf[21];
    uint8_t i = sizeof buf - 1u;
    uint64_t u = v < 0 ? 0u - (uint64_t)v : (uint64_t)v;
    buf[i] = '\0';
    do {
        buf[--i] = (char)('0' + (int)(u % 10u));
        u /= 10u;
    } while (u);
    if (v < 0) {
        buf[--i] = '-';
    }
    fputs(&buf[i], stdout);
}

static void begin(const char *name)
{
    section = name;
    section_failures = 0;
    hash = 2166136261u;
    rng = 2463534242u;                      /* each function's inputs independent of the others */
}

static void end(void)
{
    printf("sum %s %08lx\n", section, (unsigned long)hash);
}

/* FNV-1a over 32-bit words */
static void mix(uint32_t w)
{
    hash = (hash ^ w) * 16777619u;
}

static void mix64(int64_t v)
{
    mix((uint32_t)(uint64_t)v);
    mix((uint32_t)((uint64_t)v >> 32));
}

static void check(int ok, const char *what, int64_t a, int64_t b, int64_t got, int64_t want)
{
    n_checks++;
    if (ok) {
        return;
    }
    n_failures++;
    if (++section_failures <= MAX_FAIL_LINES) {
        printf("FAIL %s: %s a=", section, what);
        put_i64(a);
        fputs(" b=", stdout);
        put_i64(b);
        fputs(" got=", stdout);
        put_i64(got);
        fputs(" want=", stdout);
        put_i64(want);
        putchar('\n');
    }
}

static void worst(const char *what, int64_t v)
{
    printf("worst %s: ", what);
    put_i64(v);
    putchar('\n');
}

/* ---- inputs ------------------------------------------------------------------------------- */

static uint32_t rnd(void)                   /* xorshift32 */
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

/* (the draws of one value are sequenced: the same inputs from every compiler) */
static uint32_t rnd_mag(void)               /* every magnitude, either sign when read signed */
{
    uint32_t m = rnd();
    m >>= rnd() & 31u;
    return rnd() & 1u ? ~m : m;
}

static int64_t rnd64(void)                  /* every magnitude of int64 */
{
    uint64_t v = (uint64_t)rnd() << 32;
    v |= rnd();
    return (int64_t)v >> (rnd() & 63u);
}

static const uint32_t edges32[] = {
    0u, 1u, 2u, 3u, 0x7FFFu, 0x8000u, 0x8001u, 0xFFFFu, 0x10000u, 0x10001u, 0x12345678u,
    0x7FFFFFFEu, 0x7FFFFFFFu, 0x80000000u, 0x80000001u, 0x9ABCDEF0u, 0xFFFF0000u,
    0xFFFF7FFFu, 0xFFFF8000u, 0xFFFF8001u, 0xFFFFFFFEu, 0xFFFFFFFFu,
};
static const uint16_t edges16[] = {
    0u, 1u, 2u, 0x1234u, 0x7FFEu, 0x7FFFu, 0x8000u, 0x8001u, 0xABCDu, 0xFFFEu, 0xFFFFu,
};
#define N_EDGES32 (uint32_t)(sizeof edges32 / sizeof edges32[0])
#define N_EDGES16 (uint32_t)(sizeof edges16 / sizeof edges16[0])
#define N_SMALL16 (N_EDGES16 + 16u)

static uint32_t small16(uint32_t i)         /* the edges, then 16 spread values */
{
    return i < N_EDGES16 ? edges16[i] : ((i - N_EDGES16) * 4099u) & 0xFFFFu;
}

typedef void (*case_fn)(uint32_t a, uint32_t b);

/* every 16-bit a with each of small16 as b and the other way round; random pairs */
static void sweep16x16(case_fn f)
{
    uint32_t a, i;
    for (a = 0; a < 0x10000u; a += STEP(1)) {
        for (i = 0; i < N_SMALL16; i++) {
            f(a, small16(i));
            f(small16(i), a);
        }
    }
    for (i = 0; i < COUNT(1ul << 20); i++) {
        uint32_t x = rnd() & 0xFFFFu;
        f(x, rnd() & 0xFFFFu);
    }
}

/* a strided over 32 bits and the edges, b over small16 and every 16-bit value; random pairs */
static void sweep32x16(case_fn f)
{
    uint32_t k, i;
    for (k = 0; k < COUNT(0x10000ul); k++) {
        for (i = 0; i < N_SMALL16; i++) {
            f(k * STEP(65521u), small16(i));
        }
    }
    for (k = 0; k < 0x10000u; k += STEP(1)) {
        for (i = 0; i < N_EDGES32; i++) {
            f(edges32[i], k);
        }
    }
    for (i = 0; i < COUNT(1ul << 20); i++) {
        uint32_t a = rnd_mag();
        f(a, rnd() & 0xFFFFu);
    }
}

/* edges x edges, a strided with the edges as b and the other way round; random pairs */
static void sweep32x32(case_fn f)
{
    uint32_t k, i;
    for (k = 0; k < N_EDGES32 * N_EDGES32; k++) {
        f(edges32[k / N_EDGES32], edges32[k % N_EDGES32]);
    }
    for (k = 0; k < COUNT(0x10000ul); k++) {
        for (i = 0; i < N_EDGES32; i++) {
            f(k * STEP(65521u), edges32[i]);
            f(edges32[i], k * STEP(65521u));
        }
    }
    for (i = 0; i < COUNT(1ul << 21); i++) {
        uint32_t a = rnd_mag();
        f(a, rnd_mag());
    }
}

/* ---- saturation, |v|, clamp ----------------------------------------------------------------- */

static void case_sat(int64_t v)
{
    it3r_state_t s = {0};
    int32_t got = it3r_sat(v, &s);
    int64_t want = v > INT32_MAX ? INT32_MAX : (v < INT32_MIN ? INT32_MIN : v);
    mix((uint32_t)got);
    check(got == want, "saturated", v, 0, got, want);
    check(s.overflow_count == (uint32_t)(want != v), "counted", v, 0, s.overflow_count, want != v);
}

static void test_sat(void)
{
    static const int64_t edges[] = {
        INT64_MIN, INT64_MIN + 1, -((int64_t)1 << 32), (int64_t)INT32_MIN - 1, INT32_MIN, (int64_t)INT32_MIN + 1,
        -1, 0, 1, (int64_t)INT32_MAX - 1, INT32_MAX, (int64_t)INT32_MAX + 1, (int64_t)1 << 32, INT64_MAX - 1, INT64_MAX,
    };
    uint32_t i;
    begin("sat");
    for (i = 0; i < sizeof edges / sizeof edges[0]; i++) {
        case_sat(edges[i]);
    }
    for (i = 0; i < COUNT(1ul << 20); i++) {
        case_sat(rnd64());
    }
    end();
}

static void case_abs(int32_t v)
{
    it3r_state_t s = {0};
    int32_t got = it3r_abs(v, &s);
    int64_t want = v < 0 ? -(int64_t)v : v;
    mix((uint32_t)got);
    if (v == INT32_MIN) {
        check(got == INT32_MAX && s.overflow_count == 1u, "INT32_MIN: saturated, counted", v, s.overflow_count, got,
              INT32_MAX);
    } else {
        check(got == want && s.overflow_count == 0u, "exact, not counted", v, s.overflow_count, got, want);
    }
}

static void test_abs(void)
{
    uint32_t k;
    begin("abs");
    for (k = 0; k < N_EDGES32; k++) {
        case_abs((int32_t)edges32[k]);
    }
    for (k = 0; k < COUNT(0x10000ul); k++) {
        case_abs((int32_t)(k * STEP(65521u)));
    }
    for (k = 0; k < COUNT(1ul << 20); k++) {
        case_abs((int32_t)rnd_mag());
    }
    end();
}

static void test_clamp64(void)
{
    uint32_t i, j;
    begin("clamp64");
    for (i = 0; i < COUNT(1ul << 18); i++) {
        int64_t a = rnd64() / 2, b = rnd64() / 2;          /* no overflow at lo - 1, hi + 1 */
        int64_t lo = a < b ? a : b, hi = a < b ? b : a;
        int64_t vs[9] = { INT64_MIN, lo - 1, lo, lo + 1, rnd64(), hi - 1, hi, hi + 1, INT64_MAX };
        for (j = 0; j < 9u; j++) {
            int64_t got = it3r_clamp64(vs[j], lo, hi);
            int64_t want = vs[j] < lo ? lo : (vs[j] > hi ? hi : vs[j]);
            mix64(got);
            check(got == want, "clamped", vs[j], lo, got, want);
        }
    }
    end();
}

/* ---- products ------------------------------------------------------------------------------- */

/* a 2^-n rounded half up, n = 1 .. 31 (b picks n; shr and shl are in it and in sat_shl) */
static void case_shr_round(uint32_t a, uint32_t b)
{
    uint8_t n = (uint8_t)(1u + b % 31u);
    int32_t got = it3r_shr_round((int32_t)a, n), want = ((int32_t)a >> n) + (((int32_t)a >> (n - 1u)) & 1);
    mix((uint32_t)got);
    check(got == want, "rounded", (int32_t)a, n, got, want);
}

/* v 2^m saturated and counted, m = 1 .. 31 (b picks m) */
static void case_sat_shl(uint32_t a, uint32_t b)
{
    it3r_state_t st = {0};
    uint8_t m = (uint8_t)(1u + b % 31u);
    int64_t v = (int64_t)(int32_t)a * ((int64_t)1 << m);
    int32_t want = v > INT32_MAX ? INT32_MAX : (v < INT32_MIN ? INT32_MIN : (int32_t)v);
    int32_t got = it3r_sat_shl((int32_t)a, m, &st);
    mix((uint32_t)got);
    check(got == want && st.overflow_count == (uint32_t)(want != v), "saturated, counted", (int32_t)a, m, got, want);
}

/* (a + b) 2^m or (a - b) 2^m saturated and counted (b picks sub and m = 0 .. 31) */
static void case_add_sat(uint32_t a, uint32_t b)
{
    it3r_state_t st = {0};
    uint8_t sub = (uint8_t)(b & 1u), m = (uint8_t)((b >> 1) % 32u);
    int64_t v = ((int64_t)(int32_t)a + (sub ? -(int64_t)(int32_t)b : (int64_t)(int32_t)b)) * ((int64_t)1 << m);
    int32_t want = v > INT32_MAX ? INT32_MAX : (v < INT32_MIN ? INT32_MIN : (int32_t)v);
    int32_t got = it3r_add_sat((int32_t)a, (int32_t)b, sub, m, &st);
    mix((uint32_t)got);
    check(got == want && st.overflow_count == (uint32_t)(want != v), "saturated, counted", (int32_t)a, (int32_t)b,
          got, want);
}

static void case_umul16(uint32_t a, uint32_t b)
{
    uint32_t got = it3r_umul16((uint16_t)a, (uint16_t)b);
    uint64_t want = (uint64_t)(uint16_t)a * (uint16_t)b;
    mix(got);
    check(got == want, "exact", (uint16_t)a, (uint16_t)b, got, (int64_t)want);
}

static void case_mul_su(uint32_t a, uint32_t b)
{
    int32_t got = it3r_mul_su((int16_t)(uint16_t)a, (uint16_t)b);
    int64_t want = (int64_t)(int16_t)(uint16_t)a * (int64_t)b;
    mix((uint32_t)got);
    check(got == want, "exact", (int16_t)(uint16_t)a, b, got, want);
}

static void case_mulu16(uint32_t a, uint32_t b)
{
    uint16_t got = it3r_mulu16((uint16_t)a, (uint16_t)b);
    uint64_t want = ((uint64_t)a * b + 0x8000u) >> 16;      /* a b 2^-16, round half up */
    mix(got);
    check(got == want, "rounded", a, b, got, (int64_t)want);
}

static void case_mulu32x16(uint32_t a, uint32_t b)
{
    uint32_t got = it3r_mulu32x16(a, (uint16_t)b);
    uint64_t want = ((uint64_t)a * b) >> 16;
    mix(got);
    check(got == want, "floor", a, b, got, (int64_t)want);
}

static void case_muls32x16(uint32_t a, uint32_t b)
{
    int32_t got = it3r_muls32x16((int32_t)a, (uint16_t)b);
    int64_t want = ((int64_t)(int32_t)a * (int64_t)b + 0x8000) >> 16;
    mix((uint32_t)got);
    check(got == want, "rounded", (int32_t)a, b, got, want);
}

static void case_mul48(uint32_t a, uint32_t b)
{
    uint16_t lo = 0;
    int32_t hi = it3r_mul48((int32_t)a, (uint16_t)b, &lo);
    int64_t got = (int64_t)hi * 65536 + lo, want = (int64_t)(int32_t)a * (int64_t)b;
    mix((uint32_t)hi);
    mix(lo);
    check(got == want, "hi 2^16 + lo exact", (int32_t)a, b, got, want);
}

static void case_mulhi(uint32_t a, uint32_t b)
{
    uint32_t got = it3r_mulhi(a, b);
    uint64_t want = ((uint64_t)a * b) >> 32;
    mix(got);
    check(got == want, "floor", a, b, got, (int64_t)want);
}

static void case_mulhi_xk1(uint32_t x, uint32_t k)
{
    int32_t got = it3r_mulhi_xk((int32_t)x, k);
    int64_t want = ((int64_t)(int32_t)x * (int64_t)k) >> 32;
    mix((uint32_t)got);
    check(got == want, "floor", (int32_t)x, k, got, want);
}

/* k, and k with a zero top or low byte (the AVR's 32x24-bit forms) */
static void case_mulhi_xk(uint32_t x, uint32_t k)
{
    case_mulhi_xk1(x, k);
    case_mulhi_xk1(x, k >> 8);
    case_mulhi_xk1(x, k & 0xFFFFFF00u);
}

static uint32_t mulhi3_deficit;

static void case_mulhi3(uint32_t a, uint32_t b)
{
    uint32_t got = it3r_mulhi3(a, b);
    uint64_t want = ((uint64_t)a * b) >> 32;
    mix(got);
    check(got <= want && got + 2u >= want, "floor or up to 2 less", a, b, got, (int64_t)want);
    if (got <= want && want - got > mulhi3_deficit) {
        mulhi3_deficit = (uint32_t)(want - got);
    }
}

static void case_mul_f24(uint32_t v, uint32_t f)
{
    uint32_t ff = f & 0xFFFFFFu;                           /* [0, 2^24) */
    int32_t got = it3r_mul_f24((int32_t)v, ff);
    int64_t want = ((int64_t)(int32_t)v * (int64_t)ff) >> 24;
    mix((uint32_t)got);
    check(got == want, "floor(v f 2^-24)", (int32_t)v, ff, got, want);
}

/* ---- 16-bit rounding, distances, normalisation ---------------------------------------------- */

static void case_round16(uint32_t v)
{
    uint16_t got = it3r_round16(v);
    uint64_t r = ((uint64_t)v + 0x8000u) >> 16;
    uint64_t want = r > 0xFFFFu ? 0xFFFFu : r;
    mix(got);
    check(got == want, "rounded, saturated", v, 0, got, (int64_t)want);
}

static void test_round16(void)
{
    uint32_t k, i;
    begin("round16");
    for (k = 0; k < 0x10000u; k += STEP(1)) {               /* both sides of every rounding boundary */
        case_round16(k << 16);
        case_round16((k << 16) | 0x7FFFu);
        case_round16((k << 16) | 0x8000u);
        case_round16((k << 16) | 0xFFFFu);
    }
    for (i = 0; i < N_EDGES32; i++) {
        case_round16(edges32[i]);
    }
    for (i = 0; i < COUNT(1ul << 20); i++) {
        case_round16(rnd_mag());
    }
    end();
}

static void case_scale16(uint32_t v, int16_t sh)
{
    uint16_t got = it3r_scale16(v, sh);
    uint64_t r = sh <= 0 ? (sh < -32 ? (v ? 0x10000u : 0u) : (uint64_t)v << -sh)       /* exact */
                         : (sh > 33 ? 0u : ((uint64_t)v + ((uint64_t)1 << (sh - 1))) >> sh);   /* half up */
    uint64_t want = r > 0xFFFFu ? 0xFFFFu : r;
    mix(got);
    check(got == want, "rounded, saturated", v, sh, got, (int64_t)want);
}

static void test_scale16(void)
{
    int16_t sh;
    uint32_t i, k;
    begin("scale16");
    for (sh = -255; sh <= 255; sh++) {                    /* k = -sh is a uint8_t: sh >= -255 */
        for (i = 0; i < N_EDGES32; i++) {
            case_scale16(edges32[i], sh);
        }
        for (k = 0; k < COUNT(4096u); k++) {
            case_scale16(rnd_mag(), sh);
        }
        if (sh >= 1 && sh <= 32) {                          /* both sides of a rounding boundary */
            for (k = 0; k < 256u; k++) {
                uint64_t j = (uint64_t)rnd() >> sh;         /* v = (2 j + 1) 2^(sh-1) - 1 */
                uint32_t half = (uint32_t)((j << sh) + ((uint64_t)1 << (sh - 1)) - 1u);
                case_scale16(half, sh);
                case_scale16(half + 1u, sh);
            }
        }
    }
    end();
}

static void case_dist(uint32_t x, uint32_t c)
{
    uint32_t got = it3r_dist((int32_t)x, (int32_t)c);
    int64_t d = (int64_t)(int32_t)x - (int32_t)c;
    mix(got);
    check(got == (d < 0 ? -d : d), "exact", (int32_t)x, (int32_t)c, got, d < 0 ? -d : d);
}

static void case_norm(uint32_t v)
{
    uint32_t got = v, want = v;
    uint8_t k = it3r_norm(&got), want_k = 0;
    while (!(want & 0x80000000u)) {
        want <<= 1;
        want_k++;
    }
    mix(got);
    mix(k);
    check(got == want && k == want_k, "v 2^k, top bit set", v, k, got, want);
}

/* v = 0 included: 31, as norm */
static void case_lead(uint32_t v, uint32_t unused)
{
    uint32_t m = v;
    uint8_t got = it3r_lead(v), want = it3r_norm(&m);
    (void)unused;
    mix(got);
    check(got == want, "the places norm shifts", v, 0, got, want);
}

/* d / wu and d / wl for 1/wu = bh 2^16, 1/wl = 2^j / wu: floor(d bh 2^-16), floor(d bh 2^(j-16)) */
static void case_tri2(uint32_t d, uint32_t b)
{
    uint8_t j = (uint8_t)(1u + d % 15u);
    uint16_t bh = (uint16_t)((b & 0xFFFFu) >> j);                /* bh 2^j < 2^16 */
    uint32_t tl, tu = it3r_tri2(d, bh, j, &tl);
    uint64_t p = (uint64_t)d * bh;
    mix(tu);
    mix(tl);
    check(tu == (uint32_t)(p >> 16) && tl == (uint32_t)(p >> (16u - j)), "floor", d, bh, tl, (int64_t)(p >> (16u - j)));
}

static void test_norm(void)
{
    uint32_t k;
    uint8_t i;
    begin("norm");
    for (k = 1; k < 0x10000u; k += STEP(1)) {
        case_norm(k);
    }
    for (i = 0; i < 32u; i++) {
        case_norm((uint32_t)1 << i);
        case_norm(((uint32_t)1 << i) | 1u);
        case_norm((((uint32_t)1 << i) - 1u) | 1u);
        case_norm(0xFFFFFFFFu >> i);
    }
    for (k = 0; k < COUNT(1ul << 20); k++) {
        uint32_t v = rnd_mag();
        case_norm(v ? v : 1u);
    }
    end();
}

/* ---- reciprocals ---------------------------------------------------------------------------- */

static uint64_t recip_worst;

/* |y m - 2^63| = relative error of y ~ 2^63 / m, times 2^63 */
static void case_recip_norm(uint32_t m)
{
    static const uint64_t bound = (uint64_t)(RECIP_REL_ERROR * 9223372036854775808.0);
    uint32_t got = it3r_recip_norm(m);
    uint64_t p = (uint64_t)got * m;
    uint64_t e = p >= TWO63 ? p - TWO63 : TWO63 - p;
    mix(got);
    check(e <= bound, "|y m - 2^63| <= RECIP_REL_ERROR 2^63 (want: bound)", m, 0, (int64_t)e,
          (int64_t)bound);
    recip_worst = e > recip_worst ? e : recip_worst;
}

static void test_recip_norm(void)
{
    uint32_t k;
    begin("recip_norm");
    for (k = 0; k < 0x80000000u / STEP(127); k++) {           /* m over [2^31, 2^32) */
        case_recip_norm(0x80000000u + k * STEP(127));
    }
    for (k = 0x8000u; k < 0x10000u; k += STEP(1)) {         /* every high half, the ends of its low half */
        case_recip_norm(k << 16);
        case_recip_norm((k << 16) | 0x8000u);
        case_recip_norm((k << 16) | 0xFFFFu);
    }
    for (k = 0; k < COUNT(1ul << 20); k++) {
        case_recip_norm(rnd() | 0x80000000u);
    }
    case_recip_norm(0x80001935u);                           /* the worst m of an exhaustive search */
    end();
    worst("recip_norm |y m - 2^63|", (int64_t)recip_worst);
}

/* 2^shift / d: saturated (counted) iff above 2^31, else within 1/2 + (2^shift / d) RECIP_REL_ERROR */
static void case_recip(int32_t d, int8_t shift)
{
    it3r_state_t s = {0};
    int32_t got = it3r_recip(d, shift, &s);
    mix((uint32_t)got);
    mix(s.overflow_count);
    if (d <= 0) {
        check(got == INT32_MAX && s.overflow_count == 1u, "d <= 0: saturated, counted", d, shift, got, INT32_MAX);
    } else if (s.overflow_count) {
        int above = shift >= 62 || (shift >= 0 && ((uint64_t)1 << shift) > ((uint64_t)d << 31));
        check(got == INT32_MAX && s.overflow_count == 1u && above, "counted only above 2^31", d, shift, got,
              INT32_MAX);
    } else if (shift < -1) {                                /* 2^shift / d <= 1/4 */
        check(got == 0, "rounded to 0", d, shift, got, 0);
    } else if (shift > 61) {
        check(0, "not saturated above 2^31", d, shift, got, INT32_MAX);
    } else {                                                /* |2 got d - 2^(shift+1)| <= d + 2^(shift+1) R */
        uint64_t q2 = (uint64_t)1 << (shift + 1), g2 = 2u * (uint64_t)got * (uint64_t)d;
        uint64_t e = g2 > q2 ? g2 - q2 : q2 - g2;
        int ok = got >= 0 && (e <= (uint64_t)d || (double)(e - (uint64_t)d) <= RECIP_REL_ERROR * (double)q2);
        check(ok, "|y - q| <= 1/2 + q RECIP_REL_ERROR (want: round(q))", d, shift, got,
              (int64_t)((q2 / (uint64_t)d + 1u) / 2u));
    }
}

static void test_recip(void)
{
    uint32_t k, j;
    int16_t sh;
    begin("recip");
    for (sh = -128; sh <= 127; sh++) {
        for (k = 0; k < N_EDGES32; k++) {
            case_recip((int32_t)edges32[k], (int8_t)sh);
        }
        for (k = 0; k < 31u; k++) {                         /* 2^k and its neighbours */
            case_recip((int32_t)1 << k, (int8_t)sh);
            case_recip(((int32_t)1 << k) + 1, (int8_t)sh);
            case_recip((int32_t)(((uint32_t)2 << k) - 1u), (int8_t)sh);
        }
        for (k = 0; k < COUNT(1024u); k++) {
            case_recip((int32_t)(rnd_mag() & 0x7FFFFFFFu), (int8_t)sh);
        }
    }
    for (k = 0; k < COUNT(1ul << 20); k++) {                /* the shifts of unsaturated results */
        int32_t d = (int32_t)(rnd_mag() & 0x7FFFFFFFu);
        uint8_t z = 0;
        for (j = (uint32_t)d; j && !(j & 0x80000000u); j <<= 1) {
            z++;
        }
        case_recip(d, (int8_t)(62 - (int16_t)z - (int16_t)(rnd() % 34u)));
    }
    end();
}

/* ---- tanh ----------------------------------------------------------------------------------- */

#if LDBL_MANT_DIG >= 53                    /* a reference well below the bound (not avr-gcc's 32-bit one) */
static long double tanh_worst;
#endif

static void case_tanh(int32_t x)
{
    static const int64_t cut = (int64_t)(TANH_MAX * (double)((int64_t)1 << TANH_X_FRAC));
    int32_t got = it3r_tanh(x);
    int64_t ax = x < 0 ? -(int64_t)x : x;
    mix((uint32_t)got);
    if (x != INT32_MIN) {
        check(it3r_tanh(-x) == -got, "odd (got: tanh(-x))", x, 0, it3r_tanh(-x), -got);
    }
    if (ax >= cut) {
        check(got == (x < 0 ? -ONE : ONE), "sign(x) beyond TANH_MAX", x, 0, got, x < 0 ? -ONE : ONE);
    } else {
        check(got > -ONE && got < ONE, "|y| < 1 below TANH_MAX", x, 0, got, 0);
    }
#if LDBL_MANT_DIG >= 53
    {
        long double want = tanhl(ldexpl((long double)x, -TANH_X_FRAC));
        long double err = fabsl(ldexpl((long double)got, -UNIT_FRAC) - want);
        check(err <= TANH_ERROR_BOUND, "|y - tanh| <= TANH_ERROR_BOUND (want: tanh)", x, 0, got,
              (int64_t)llroundl(ldexpl(want, UNIT_FRAC)));
        tanh_worst = err > tanh_worst ? err : tanh_worst;
    }
#endif
}

static void test_tanh(void)
{
    uint32_t k;
    int32_t node, j;
    begin("tanh");
    for (k = 0; k < COUNT(1ul << 22); k++) {                /* the whole Q4.27 range */
        case_tanh((int32_t)(0x80000000u + k * STEP(1021u)));
    }
    for (node = -128; node <= 128; node++) {               /* around the nodes k / 16 */
        for (j = -2; j <= 2; j++) {
            case_tanh((int32_t)((uint32_t)node << (TANH_X_FRAC - 4)) + j);
        }
    }
    for (k = 0; k < N_EDGES32; k++) {
        case_tanh((int32_t)edges32[k]);
    }
    for (k = 0; k < COUNT(1ul << 18); k++) {
        case_tanh((int32_t)rnd_mag());
    }
    end();
#if LDBL_MANT_DIG >= 53
    printf("worst tanh |error|: %.4Le\n", tanh_worst);
#endif
}

/* ---- 48-bit accumulators -------------------------------------------------------------------- */

/* ---- wide (64-bit) intermediates ------------------------------------------------------------ */

static int64_t wide_value(it3r_wide_t w)
{
#if defined(__AVR__)
    return (int64_t)(((uint64_t)(uint32_t)w.hi << 32) | w.lo);
#else
    return w;
#endif
}

/* w 2^-sh rounded half up (sh >= 1) or w 2^-sh (sh <= 0), saturated: the int64 form the wide one replaces */
static int32_t wide_want(int64_t w, int8_t sh, uint8_t *over)
{
    int64_t v = sh > 0 ? (w + ((int64_t)1 << (sh - 1))) >> sh : w * ((int64_t)1 << -sh);
    *over = (uint8_t)(v > IT3R_I32_MAX || v < IT3R_I32_MIN);
    return v > IT3R_I32_MAX ? (int32_t)IT3R_I32_MAX : (v < IT3R_I32_MIN ? (int32_t)IT3R_I32_MIN : (int32_t)v);
}

static void check_wsat(it3r_wide_t w, int8_t sh, int32_t got, uint32_t counted)
{
    uint8_t over;
    int32_t want = wide_want(wide_value(w), sh, &over);
    mix((uint32_t)got);
    check(got == want && counted == over, "rounded, saturated, counted", wide_value(w), sh, got, want);
}

/* the shifts as constants, as the generated C passes them (the inline forms fold them) */
#define WSAT(w, sh)                                                      \
    do {                                                                 \
        it3r_state_t s_ = {0};                                           \
        int32_t r_ = it3r_wsat((w), (sh), &s_);                           \
        check_wsat((w), (sh), r_, s_.overflow_count);                    \
    } while (0)

static void case_wmul(uint32_t a, uint32_t b)
{
    uint8_t neg = (uint8_t)((a ^ b) >> 7 & 1u);
    it3r_wide_t w = it3r_wmul((int32_t)a, (int32_t)b, neg);
    int64_t p = (int64_t)(int32_t)a * (int32_t)b, want = neg ? -p : p;
    mix64(wide_value(w));
    check(wide_value(w) == want, "exact", (int32_t)a, (int32_t)b, wide_value(w), want);
    WSAT(w, 1);
    WSAT(w, 7);
    WSAT(w, 20);
    WSAT(w, 28);
    WSAT(w, 29);
    WSAT(w, 30);
    WSAT(w, 31);
    WSAT(w, 32);
    WSAT(w, 34);
    WSAT(w, 39);
    WSAT(w, 62);
    {
        int32_t got = it3r_wclamp(w, 28, -2013265920, 2013265920), lo = -2013265920, hi = 2013265920;
        uint8_t over;
        int32_t r = wide_want(want, 28, &over);
        r = r < lo ? lo : (r > hi ? hi : r);
        mix((uint32_t)got);
        check(got == r, "rounded, clamped", (int32_t)a, (int32_t)b, got, r);
    }
}

/* sums of terms +-t, +-t 2^m in the wide accumulator, rounded or shifted into int32 */
static void case_wsum(uint32_t a, uint32_t b)
{
    it3r_wide_t w = it3r_wide0();
    int64_t want = 0;
    it3r_wadd(&w, (int32_t)a);
    it3r_wsub(&w, (int32_t)b);
    want += (int64_t)(int32_t)a - (int32_t)b;
    check(wide_value(w) == want, "a - b exact", (int32_t)a, (int32_t)b, wide_value(w), want);
    WSAT(w, 0);
    WSAT(w, -1);
    WSAT(w, -7);
    it3r_wadd_shl(&w, (int32_t)a, 7u, 0u);
    it3r_wadd_shl(&w, (int32_t)b, 11u, 1u);
    it3r_wadd_shl(&w, (int32_t)(a ^ b), 2u, 0u);
    it3r_wadd_shl(&w, (int32_t)b, 1u, 0u);
    it3r_wadd_shl(&w, (int32_t)a, 5u, 1u);
    it3r_wadd_shl(&w, (int32_t)(a ^ b), 6u, 1u);
    it3r_wadd_shl(&w, (int32_t)b, 7u, 1u);
    want += (int64_t)(int32_t)a * 128 - (int64_t)(int32_t)b * 2048 + (int64_t)(int32_t)(a ^ b) * 4 + (int64_t)(int32_t)b * 2
            - (int64_t)(int32_t)a * 32 - (int64_t)(int32_t)(a ^ b) * 64 - (int64_t)(int32_t)b * 128;
    mix64(wide_value(w));
    check(wide_value(w) == want, "a 2^7 - b 2^11 + (a ^ b) 2^2 + b 2 - a 2^5 - (a ^ b) 2^6 - b 2^7 exact",
          (int32_t)a, (int32_t)b, wide_value(w), want);
    WSAT(w, 0);
    WSAT(w, -5);
    WSAT(w, 3);
}

static void case_acc(uint32_t a, uint32_t b)
{
    int32_t hi = (int32_t)a, hi2 = 0;
    uint16_t lo = (uint16_t)b, lo2 = 0;
    int64_t got = it3r_acc_get(hi, lo), want = (int64_t)hi * ((int64_t)1 << EXT_BITS) + lo;
    mix64(got);
    check(got == want, "acc_get = hi 2^EXT_BITS + lo", hi, lo, got, want);
    it3r_acc_set(&hi2, &lo2, got);
    check(hi2 == hi && lo2 == lo, "acc_set inverts acc_get (as hi 2^16 + lo)", hi, lo,
          (int64_t)hi2 * 65536 + lo2, want);
}

/* ---- the kernels of the sparse FLS (type reduction, theta . zeta, the update (36)) ------------- */


/* theta . zeta (18) and the update (36) of four firing rules of eight consequents, x = 8 and 16, as the
   sparse FLS forms them (it3r_theta_zeta, it3r_theta_update on AVR) */
typedef struct {
    int32_t hi[8];
    uint16_t lo[8];
} theta_t;

static void case_theta(uint8_t x16)
{
    static const int32_t hih = 0x10000000, loh = -0x10000000;          /* the box [loh 2^16 + 7, hih 2^16 + 9] */
    static const uint16_t hil = 9u, lol = 7u;
    theta_t th, want;
    uint16_t z[4], idx[4];
    int32_t g = (int32_t)rnd(), acc = 0, acc_want = 0;
    uint8_t k;
    for (k = 0; k < 8u; k++) {
        th.hi[k] = (int32_t)(rnd() >> 2) - (int32_t)0x20000000;         /* |hi| < 2^29: beyond the box too */
        th.lo[k] = (uint16_t)rnd();
    }
    for (k = 0; k < 4u; k++) {
        idx[k] = (uint16_t)(2u * k + (rnd() & 1u));
        z[k] = (uint16_t)rnd();
    }
    want = th;
    for (k = 0; k < 4u; k++) {
        int64_t v = (int64_t)want.hi[idx[k]] * 65536 + want.lo[idx[k]];
        acc_want += (int32_t)(((int64_t)want.hi[idx[k]] * z[k] + 0x8000) >> 16);
        v += ((int64_t)g * z[k]) >> (x16 ? 16 : 8);
        if (v > (int64_t)hih * 65536 + hil) {
            v = (int64_t)hih * 65536 + hil;
        } else if (v < (int64_t)loh * 65536 + lol) {
            v = (int64_t)loh * 65536 + lol;
        }
        want.hi[idx[k]] = (int32_t)(v >> 16);
        want.lo[idx[k]] = (uint16_t)v;
    }
#if defined(IT3R_THETA_ASM)
    acc = it3r_theta_zeta(acc, th.hi, idx, z, 4u);
    if (x16) {
        it3r_theta_update(&th, offsetof(theta_t, hi), offsetof(theta_t, lo), idx, z, 4u, &g, 16u, hih, hil, hih, hil + 1u,
                          loh, lol);
    } else {
        it3r_theta_update(&th, offsetof(theta_t, hi), offsetof(theta_t, lo), idx, z, 4u, &g, 8u, hih, hil, hih, hil + 1u,
                          loh, lol);
    }
#else
    acc = acc_want;                     /* the C of the template: checked by the hash against the kernels */
    th = want;
#endif
    mix((uint32_t)acc);
    check(acc == acc_want, "theta . zeta", g, x16, acc, acc_want);
    for (k = 0; k < 8u; k++) {
        mix((uint32_t)th.hi[k]);
        mix(th.lo[k]);
        check(th.hi[k] == want.hi[k] && th.lo[k] == want.lo[k], "theta += g zeta 2^-x in the box", g, k,
              (int64_t)th.hi[k] * 65536 + th.lo[k], (int64_t)want.hi[k] * 65536 + want.lo[k]);
    }
}

static void test_theta(void)
{
    uint16_t r;
    begin("theta");
    for (r = 0; r < 512u; r++) {
        case_theta((uint8_t)(r & 1u));
    }
    end();
}

static void test_shr16(void)
{
    int16_t sh;
    uint32_t k;
    begin("shr16");
    for (sh = -2; sh <= 40; sh++) {
        it3r_shr16_t c;
        uint8_t ok = it3r_shr16_plan(&c, sh);
        check(ok == (sh >= 1 && sh <= IT3R_SHR16_MAX), "plan in range", 0, sh, ok, sh >= 1 && sh <= IT3R_SHR16_MAX);
        mix(ok);
        for (k = 0; ok && k < COUNT(4096u) + N_EDGES32; k++) {
            uint32_t zs = (k < N_EDGES32 ? edges32[k] : rnd()) >> 1;            /* zs < 2^31 */
            uint16_t got = it3r_shr16(zs + c.half, &c), want = it3r_scale16(zs, sh);
            mix(got);
            check(got == want, "shr16(zs + half) = scale16(zs, sh)", zs, sh, got, want);
        }
    }
    end();
}

/* the zeta of a four-level FLS with na, nb rule groups per side, as the sparse FLS forms it (templates/fls_fixed_sparse.c.j2) */
static void case_zeta4(int16_t sh)
{
    const uint8_t na = 2u, nb = 4u;                 /* unequal strides, two rows a side */
    uint16_t fa[4][2][4], fb[4][2][4], got[2][16];
    uint8_t q, side, i, j;
    it3r_shr16_t c;
    for (q = 0; q < 4u; q++) {
        for (side = 0; side < 2u; side++) {
            for (i = 0; i < 4u; i++) {
                fa[q][side][i] = (uint16_t)rnd();
                fb[q][side][i] = (uint16_t)rnd();
            }
        }
    }
    (void)it3r_shr16_plan(&c, sh);
#if defined(IT3R_ZETA4)
    {                                   /* the arrays as the kernel reads them: [q][side][na], [q][side][nb] */
        uint16_t ga[4 * 2 * 4], gb[4 * 2 * 4];
        for (q = 0; q < 4u; q++) {
            for (side = 0; side < 2u; side++) {
                for (i = 0; i < na; i++) {
                    ga[(q * 2u + side) * na + i] = fa[q][side][i];
                }
                for (j = 0; j < nb; j++) {
                    gb[(q * 2u + side) * nb + j] = fb[q][side][j];
                }
            }
        }
        it3r_zeta4(got[0], ga, gb, &c, 2u, 4u);
        for (side = 0; side < 2u; side++) {             /* got[side][k] at got[0][side na nb + k] */
            for (i = 0; i < na * nb; i++) {
                got[side][i] = (&got[0][0])[side * na * nb + i];
            }
        }
    }
#endif
    for (side = 0; side < 2u; side++) {
        for (i = 0; i < na; i++) {
            for (j = 0; j < nb; j++) {
                uint32_t zs = 0;
                uint16_t want;
                for (q = 0; q < 4u; q++) {
                    zs += (uint32_t)(((uint64_t)fa[q][side][i] * fb[q][side][j]) >> 8);
                }
                want = it3r_scale16(zs, sh);
#if !defined(IT3R_ZETA4)
                got[side][i * nb + j] = want;   /* the C of the template: checked by the hash against the kernel */
#endif
                mix(got[side][i * nb + j]);
                check(got[side][i * nb + j] == want, "zeta = scale16(sum_q floor(fa fb 2^-8), sh)", zs, sh,
                      got[side][i * nb + j], want);
            }
        }
    }
}

static void test_zeta4(void)
{
    int16_t sh;
    uint8_t r;
    begin("zeta4");
    for (sh = 1; sh <= 16; sh++) {
        for (r = 0; r < 16u; r++) {
            case_zeta4(sh);
        }
    }
    end();
}

/* ---- main ----------------------------------------------------------------------------------- */

#if defined(__AVR_ARCH__)
static int uart_put(char c, FILE *f)
{
    (void)f;
    while (!(UCSR0A & (1u << UDRE0))) {
    }
    UDR0 = (uint8_t)c;
    return 0;
}

static FILE uart = FDEV_SETUP_STREAM(uart_put, NULL, _FDEV_SETUP_WRITE);

static void halt(void)                     /* simavr exits on sleep with interrupts off */
{
    while (!(UCSR0A & (1u << UDRE0))) {
    }
    cli();
    SMCR = (uint8_t)((1u << SM1) | (1u << SE));
    for (;;) {
        __asm__ __volatile__("sleep");
    }
}
#endif

static void run(const char *name, void (*sweep)(case_fn), case_fn f)
{
    begin(name);
    sweep(f);
    end();
}

int main(void)
{
#if defined(__AVR_ARCH__)
    UCSR0B = (uint8_t)(1u << TXEN0);
    stdout = &uart;
#endif
    if (IN_PART(1)) {
        test_sat();
        test_abs();
        test_clamp64();
        run("umul16", sweep16x16, case_umul16);
        run("shr_round", sweep32x32, case_shr_round);
        run("sat_shl", sweep32x32, case_sat_shl);
        run("add_sat", sweep32x32, case_add_sat);
        run("mul_su", sweep16x16, case_mul_su);
        run("mulu16", sweep16x16, case_mulu16);
        run("mulu32x16", sweep32x16, case_mulu32x16);
        run("muls32x16", sweep32x16, case_muls32x16);
        run("mul48", sweep32x16, case_mul48);
    }
    if (IN_PART(2)) {
        run("mulhi", sweep32x32, case_mulhi);
        run("mulhi_xk", sweep32x32, case_mulhi_xk);
        run("mulhi3", sweep32x32, case_mulhi3);
        worst("mulhi3 floor - result", mulhi3_deficit);
        run("mul_f24", sweep32x32, case_mul_f24);
        test_round16();
        test_scale16();
        run("dist", sweep32x32, case_dist);
        test_norm();
        run("lead", sweep32x32, case_lead);
        run("tri2", sweep32x16, case_tri2);
        test_recip_norm();
        test_recip();
        test_tanh();
        run("acc", sweep32x16, case_acc);
        run("wmul", sweep32x32, case_wmul);
        run("wsum", sweep32x32, case_wsum);
    }
    if (IN_PART(3)) {
        test_theta();
        test_shr16();
        test_zeta4();
    }
    printf("checks %lu failures %lu\n", (unsigned long)n_checks, (unsigned long)n_failures);
#if defined(__AVR_ARCH__)
    halt();
#endif
    return n_failures ? 1 : 0;
}
