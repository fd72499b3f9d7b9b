/*
 * it3r_fixed.h - the fixed-point runtime of the generated controller: saturation,
 * 16- and 32-bit products, normalisation, the reciprocal, tanh, 48-bit accumulators.
 *
 * it3gen copies the lines between the two marker comments into every fixed-point
 * <prefix>_controller.c, with it3r_ / IT3R_ renamed to the prefix (codegen/c_runtime.py);
 * the generated file is then self-contained. On its own this header is ordinary C99:
 * tests/test_runtime.py compiles and tests it (gcc with UBSan, arm-none-eabi-gcc,
 * avr-gcc, the strict warning flags). docs/fixed-point.md describes the arithmetic.
 *
 * The includer defines it3r_state_t, a struct with a `uint32_t overflow_count`
 * (every saturation counts there), and may define IT3R_ROM / IT3R_ROM_U16 / IT3R_ROM_I32 to put the
 * tables in flash (the generated header does, for AVR).
 */
#ifndef IT3R_FIXED_H
#define IT3R_FIXED_H

#include <stdint.h>

#ifndef IT3R_ROM
#define IT3R_ROM const
#define IT3R_ROM_U16(ptr) (*(ptr))
#define IT3R_ROM_I32(ptr) (*(ptr))
#endif

/* it3gen: begin runtime */
/* a function that only some designs call (|.|, the reciprocal, the 48-bit theta update): no warning where unused */
#if defined(__GNUC__)
#define IT3R_MAYBE_UNUSED __attribute__((unused))
#else
#define IT3R_MAYBE_UNUSED
#endif

#define IT3R_I32_MAX ((int64_t)2147483647)
#define IT3R_I32_MIN ((int64_t)-2147483647 - 1)
#define IT3R_ONE ((int64_t)1073741824)   /* 1.0 in Q1.30 */

/* Saturate to int32, counting the event. */
IT3R_MAYBE_UNUSED static int32_t it3r_sat(int64_t v, it3r_state_t *s)
{
    if (v > IT3R_I32_MAX) { s->overflow_count++; return (int32_t)IT3R_I32_MAX; }
    if (v < IT3R_I32_MIN) { s->overflow_count++; return (int32_t)IT3R_I32_MIN; }
    return (int32_t)v;
}


/* |v|, saturated (counted) for the one value without a positive counterpart */
IT3R_MAYBE_UNUSED static int32_t it3r_abs(int32_t v, it3r_state_t *s)
{
    if (v == (int32_t)IT3R_I32_MIN) {
        s->overflow_count++;
        return (int32_t)IT3R_I32_MAX;
    }
    return v < 0 ? -v : v;
}

IT3R_MAYBE_UNUSED static int64_t it3r_clamp64(int64_t v, int64_t lo, int64_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static inline int32_t it3r_clamp32(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/*
 * Products of 16- and 32-bit words (docs/fixed-point.md, "Products"). avr-gcc
 * computes a product of the 16-bit halves of a 32-bit value with its 32x32
 * routine, four times slower than the 16x16 one: IT3R_HALF keeps such a
 * half in a 16-bit register. It changes no result.
 */
#if defined(__AVR__)
#define IT3R_HALF(v) __asm__("" : "+r"(v))
#else
#define IT3R_HALF(v) ((void)0)
#endif
/* v as computed, not joined with the operations after it (avr-gcc would undo a cheaper form); no result changes */
#define IT3R_KEEP(v) IT3R_HALF(v)

/* inline wherever the caller's constants (shifts, bounds) fold, on every target (not in the small AVR image) */
#if defined(__GNUC__) && !(defined(__AVR__) && defined(IT3R_SMALL_CODE))
#define IT3R_FOLD __attribute__((always_inline)) inline
#else
#define IT3R_FOLD inline
#endif

/*
 * Shifts of a 32-bit value by a constant: on AVR whole bytes first (moves: avr-gcc -Os shifts bit by
 * bit otherwise, 7 cycles a place), IT3R_KEEP keeping it from joining the shifts again. Same results.
 */
/* floor(v 2^-n), 0 <= n <= 31 */
IT3R_FOLD static int32_t it3r_shr(int32_t v, uint8_t n)
{
#if defined(__AVR__)
    if (n >= 16u) {
        v >>= 16;
        IT3R_KEEP(v);
        n = (uint8_t)(n - 16u);
    }
    if (n >= 8u) {
        v >>= 8;
        IT3R_KEEP(v);
        n = (uint8_t)(n - 8u);
    }
#endif
    return v >> n;
}

/* v 2^-n rounded half up, 1 <= n <= 31, without overflow */
IT3R_FOLD static int32_t it3r_shr_round(int32_t v, uint8_t n)
{
    if (n == 1u) {
        return (v >> 1) + (v & 1);
    }
    return (it3r_shr(v, (uint8_t)(n - 1u)) + 1) >> 1;
}

/* v 2^m modulo 2^32, 0 <= m <= 31; 5 to 7 places beyond whole bytes as one byte more and 3 to 1 back */
IT3R_FOLD static uint32_t it3r_shl(uint32_t v, uint8_t m)
{
#if defined(__AVR__)
    if (m >= 16u) {
        v <<= 16;
        IT3R_KEEP(v);
        m = (uint8_t)(m - 16u);
    }
    if (m >= 8u) {
        v <<= 8;
        IT3R_KEEP(v);
        m = (uint8_t)(m - 8u);
    }
#if defined(__AVR_ARCH__)
    if (m >= 5u) {
        uint8_t e = (uint8_t)(v >> 24), k = (uint8_t)(8u - m);
        v <<= 8;
        __asm__("1: lsr %[e]\n\tror %D[v]\n\tror %C[v]\n\tror %B[v]\n\tror %A[v]\n\tdec %[k]\n\tbrne 1b"
                : [v] "+r"(v), [e] "+r"(e), [k] "+d"(k));
        return v;
    }
#endif
#endif
    return v << m;
}

/* v 2^m saturated to int32 (counted), 1 <= m <= 31: the compares on AVR, the int64 product elsewhere */
IT3R_FOLD static int32_t it3r_sat_shl(int32_t v, uint8_t m, it3r_state_t *s)
{
#if defined(__AVR__)
    if (v > (int32_t)(IT3R_I32_MAX >> m)) {
        s->overflow_count++;
        return (int32_t)IT3R_I32_MAX;
    }
    if (v < (int32_t)(IT3R_I32_MIN >> m)) {
        s->overflow_count++;
        return (int32_t)IT3R_I32_MIN;
    }
    return (int32_t)it3r_shl((uint32_t)v, m);
#else
    return it3r_sat((int64_t)v * ((int64_t)1 << m), s);
#endif
}

/*
 * (a + b) 2^m (sub = 0) or (a - b) 2^m (sub = 1), 0 <= m <= 31, saturated to int32 (counted): a linear
 * combination of two int32 terms. On AVR without a 64-bit accumulator: the V flag of the last byte's
 * add (subtract) is the signed overflow, and a sum beyond int32 has a's sign; int64_t elsewhere.
 */
IT3R_FOLD static int32_t it3r_add_sat(int32_t a, int32_t b, uint8_t sub, uint8_t m, it3r_state_t *s)
{
#if defined(__AVR_ARCH__)
    uint32_t r = (uint32_t)a;
    uint8_t over;
    if (sub) {
        __asm__("clr %[v]\n\tsub %A[r], %A[b]\n\tsbc %B[r], %B[b]\n\tsbc %C[r], %C[b]\n\tsbc %D[r], %D[b]\n\t"
                "brvc 1f\n\tinc %[v]\n1:" : [r] "+r"(r), [v] "=&r"(over) : [b] "r"(b));
    } else {
        __asm__("clr %[v]\n\tadd %A[r], %A[b]\n\tadc %B[r], %B[b]\n\tadc %C[r], %C[b]\n\tadc %D[r], %D[b]\n\t"
                "brvc 1f\n\tinc %[v]\n1:" : [r] "+r"(r), [v] "=&r"(over) : [b] "r"(b));
    }
    if (over) {
        s->overflow_count++;
        return a < 0 ? (int32_t)IT3R_I32_MIN : (int32_t)IT3R_I32_MAX;
    }
    return m ? it3r_sat_shl((int32_t)r, m, s) : (int32_t)r;
#else
    int64_t v = ((int64_t)a + (sub ? -(int64_t)b : (int64_t)b)) * ((int64_t)1 << m);
    if (v > IT3R_I32_MAX || v < IT3R_I32_MIN) {
        s->overflow_count++;
        return v < 0 ? (int32_t)IT3R_I32_MIN : (int32_t)IT3R_I32_MAX;
    }
    return (int32_t)v;
#endif
}

/*
 * a b exactly, 16x16->32 bits unsigned. On an AVR with MUL, inline: four MULs
 * instead of a call of libgcc's __umulhisi3 (whose fixed registers cost spills
 * around every call); r1 (__zero_reg__) is cleared after. Same result.
 */
#if defined(__GNUC__) && defined(__AVR__) && defined(__AVR_HAVE_MUL__)
__attribute__((always_inline)) static inline uint32_t it3r_umul16(uint16_t a, uint16_t b)
{
    uint32_t r;
    uint8_t z;
    __asm__(
        "clr %[z]"            "\n\t"
        "mul %A[a], %A[b]"    "\n\t"
        "movw %A[r], r0"      "\n\t"
        "mul %B[a], %B[b]"    "\n\t"
        "movw %C[r], r0"      "\n\t"
        "mul %B[a], %A[b]"    "\n\t"
        "add %B[r], r0"       "\n\t"
        "adc %C[r], r1"       "\n\t"
        "adc %D[r], %[z]"     "\n\t"
        "mul %A[a], %B[b]"    "\n\t"
        "add %B[r], r0"       "\n\t"
        "adc %C[r], r1"       "\n\t"
        "adc %D[r], %[z]"     "\n\t"
        "clr r1"
        : [r] "=&r"(r), [z] "=&r"(z)
        : [a] "r"(a), [b] "r"(b));
    return r;
}
#else
static inline uint32_t it3r_umul16(uint16_t a, uint16_t b)
{
    return (uint32_t)a * b;
}
#endif

/* a b exactly, 8x16->24 bits unsigned: two MULs on an AVR with MUL */
#if defined(__GNUC__) && defined(__AVR__) && defined(__AVR_HAVE_MUL__)
__attribute__((always_inline)) static inline uint32_t it3r_umul8x16(uint8_t a, uint16_t b)
{
    uint32_t r;
    __asm__(
        "mul %[a], %A[b]"     "\n\t"
        "movw %A[r], r0"      "\n\t"
        "mul %[a], %B[b]"     "\n\t"
        "clr %C[r]"           "\n\t"
        "clr %D[r]"           "\n\t"
        "add %B[r], r0"       "\n\t"
        "adc %C[r], r1"       "\n\t"
        "clr r1"
        : [r] "=&r"(r)
        : [a] "r"(a), [b] "r"(b));
    return r;
}
#else
static inline uint32_t it3r_umul8x16(uint8_t a, uint16_t b)
{
    return (uint32_t)a * b;
}
#endif

/*
 * a b = *hi 2^32 + *lo exactly, 32x32->64 bits unsigned, on an AVR with MUL: the four 16x16 products
 * in one asm block (avr-gcc spills the 32-bit temporaries of the same sum in C).
 */
#if defined(__GNUC__) && defined(__AVR_ARCH__) && defined(__AVR_HAVE_MUL__)
#define IT3R_UMUL32_ASM 1
__attribute__((always_inline)) static inline void it3r_umul32(uint32_t a, uint32_t b, uint32_t *hi_, uint32_t *lo_)
{
    uint32_t hi, lo, t;
    uint8_t z;
    __asm__(
        "clr %[z]"                 "\n\t"
        "mul %A[a], %A[b]"         "\n\t" "movw %A[lo], r0"   "\n\t"
        "mul %B[a], %B[b]"         "\n\t" "movw %C[lo], r0"   "\n\t"
        "mul %B[a], %A[b]"         "\n\t" "add %B[lo], r0"    "\n\t" "adc %C[lo], r1" "\n\t" "adc %D[lo], %[z]" "\n\t"
        "mul %A[a], %B[b]"         "\n\t" "add %B[lo], r0"    "\n\t" "adc %C[lo], r1" "\n\t" "adc %D[lo], %[z]" "\n\t"
        "mul %C[a], %C[b]"         "\n\t" "movw %A[hi], r0"   "\n\t"
        "mul %D[a], %D[b]"         "\n\t" "movw %C[hi], r0"   "\n\t"
        "mul %D[a], %C[b]"         "\n\t" "add %B[hi], r0"    "\n\t" "adc %C[hi], r1" "\n\t" "adc %D[hi], %[z]" "\n\t"
        "mul %C[a], %D[b]"         "\n\t" "add %B[hi], r0"    "\n\t" "adc %C[hi], r1" "\n\t" "adc %D[hi], %[z]" "\n\t"
        "mul %A[a], %C[b]"         "\n\t" "movw %A[t], r0"    "\n\t"
        "mul %B[a], %D[b]"         "\n\t" "movw %C[t], r0"    "\n\t"
        "mul %B[a], %C[b]"         "\n\t" "add %B[t], r0"     "\n\t" "adc %C[t], r1"  "\n\t" "adc %D[t], %[z]"  "\n\t"
        "mul %A[a], %D[b]"         "\n\t" "add %B[t], r0"     "\n\t" "adc %C[t], r1"  "\n\t" "adc %D[t], %[z]"  "\n\t"
        "add %C[lo], %A[t]"        "\n\t" "adc %D[lo], %B[t]" "\n\t" "adc %A[hi], %C[t]" "\n\t"
        "adc %B[hi], %D[t]"        "\n\t" "adc %C[hi], %[z]"  "\n\t" "adc %D[hi], %[z]"  "\n\t"
        "mul %C[a], %A[b]"         "\n\t" "movw %A[t], r0"    "\n\t"
        "mul %D[a], %B[b]"         "\n\t" "movw %C[t], r0"    "\n\t"
        "mul %D[a], %A[b]"         "\n\t" "add %B[t], r0"     "\n\t" "adc %C[t], r1"  "\n\t" "adc %D[t], %[z]"  "\n\t"
        "mul %C[a], %B[b]"         "\n\t" "add %B[t], r0"     "\n\t" "adc %C[t], r1"  "\n\t" "adc %D[t], %[z]"  "\n\t"
        "add %C[lo], %A[t]"        "\n\t" "adc %D[lo], %B[t]" "\n\t" "adc %A[hi], %C[t]" "\n\t"
        "adc %B[hi], %D[t]"        "\n\t" "adc %C[hi], %[z]"  "\n\t" "adc %D[hi], %[z]"  "\n\t"
        "clr r1"
        : [hi] "=&r"(hi), [lo] "=&r"(lo), [t] "=&r"(t), [z] "=&r"(z)
        : [a] "r"(a), [b] "r"(b));
    *hi_ = hi;
    *lo_ = lo;
}
#endif

/*
 * Products inline where they are formed from four 16x16 ones (AVR), unless
 * IT3R_SMALL_CODE asks for the smaller, slower image (it3gen build falls
 * back to it when the fast one does not fit the flash); inline, so an unused
 * one is no warning.
 */
#if defined(__AVR__) && !defined(IT3R_SMALL_CODE)
#define IT3R_AVR_INLINE __attribute__((always_inline)) inline
#else
#define IT3R_AVR_INLINE inline
#endif

/*
 * The 16x16->32-bit product with a signed operand. On AVR it is formed from
 * the unsigned product and a correction: libgcc's signed routines
 * (__mulhisi3, __usmulhisi3) end in a skip over `ret` on which
 * qemu-system-avr 7.2 loops forever (docs/fixed-point.md, "Products").
 */
IT3R_AVR_INLINE static int32_t it3r_mul_su(int16_t a, uint16_t b)
{
#if defined(__AVR__)
    uint32_t r = it3r_umul16((uint16_t)a, b);
    if (a < 0) {
        r -= (uint32_t)b << 16;
    }
    return (int32_t)r;
#else
    return (int32_t)a * (int32_t)b;
#endif
}

/*
 * The stages of an FLS evaluation stay separate functions with small stack
 * frames: avr-gcc reaches a local beyond 63 bytes of its frame pointer with
 * four more instructions per access.
 */
#if defined(__GNUC__)
#define IT3R_NOINLINE __attribute__((noinline))
#else
#define IT3R_NOINLINE
#endif


/*
 * a b 2^-16 rounded: Q0.16 times Q0.16. On an AVR with MUL, inline: bytes 1..3 of a b only,
 * bit 15 the rounding (five instructions and two registers fewer than from umul16). Same result.
 */
#if defined(__GNUC__) && defined(__AVR__) && defined(__AVR_HAVE_MUL__)
__attribute__((always_inline)) static inline uint16_t it3r_mulu16(uint16_t a, uint16_t b)
{
    uint16_t r;
    uint8_t t, z;
    __asm__(
        "clr %[z]"            "\n\t"
        "mul %A[a], %A[b]"    "\n\t"
        "mov %[t], r1"        "\n\t"
        "mul %B[a], %B[b]"    "\n\t"
        "movw %A[r], r0"      "\n\t"
        "mul %B[a], %A[b]"    "\n\t"
        "add %[t], r0"        "\n\t"
        "adc %A[r], r1"       "\n\t"
        "adc %B[r], %[z]"     "\n\t"
        "mul %A[a], %B[b]"    "\n\t"
        "add %[t], r0"        "\n\t"
        "adc %A[r], r1"       "\n\t"
        "adc %B[r], %[z]"     "\n\t"
        "lsl %[t]"            "\n\t"
        "adc %A[r], %[z]"     "\n\t"
        "adc %B[r], %[z]"     "\n\t"
        "clr r1"
        : [r] "=&r"(r), [t] "=&r"(t), [z] "=&r"(z)
        : [a] "r"(a), [b] "r"(b));
    return r;
}
#else
IT3R_AVR_INLINE static uint16_t it3r_mulu16(uint16_t a, uint16_t b)
{
    return (uint16_t)((it3r_umul16(a, b) + 0x8000u) >> 16);
}
#endif

/* floor(a b 2^-16) */
IT3R_AVR_INLINE static uint32_t it3r_mulu32x16(uint32_t a, uint16_t b)
{
    uint16_t ah = (uint16_t)(a >> 16), al = (uint16_t)a;
    IT3R_HALF(ah);
    IT3R_HALF(al);
    return it3r_umul16(ah, b) + (it3r_umul16(al, b) >> 16);
}

/* a b 2^-16 rounded, a signed */
IT3R_AVR_INLINE static int32_t it3r_muls32x16(int32_t a, uint16_t b)
{
    int16_t ah = (int16_t)(a >> 16);
    uint16_t al = (uint16_t)a;
    IT3R_HALF(ah);
    IT3R_HALF(al);
    return it3r_mul_su(ah, b) + (int32_t)((it3r_umul16(al, b) + 0x8000u) >> 16);
}

/* a b = (returned) 2^16 + *lo exactly, a signed: the 48-bit increments of (36) */
IT3R_AVR_INLINE static int32_t it3r_mul48(int32_t a, uint16_t b, uint16_t *lo)
{
    int16_t ah = (int16_t)(a >> 16);
    uint16_t al = (uint16_t)a;
    uint32_t ll;
    IT3R_HALF(ah);
    IT3R_HALF(al);
    ll = it3r_umul16(al, b);
    *lo = (uint16_t)ll;
    return it3r_mul_su(ah, b) + (int32_t)(ll >> 16);
}

/* floor(a b 2^-32) */
IT3R_AVR_INLINE static uint32_t it3r_mulhi(uint32_t a, uint32_t b)
{
#if defined(IT3R_UMUL32_ASM)
    uint32_t hi, lo;
    it3r_umul32(a, b, &hi, &lo);
    return hi;
#elif defined(__AVR__)
    /* from four 16x16 products: avr-gcc's 64-bit product and shift take 1.4 times as long */
    uint16_t ah = (uint16_t)(a >> 16), al = (uint16_t)a, bh = (uint16_t)(b >> 16), bl = (uint16_t)b;
    uint32_t t;
    IT3R_HALF(ah);
    IT3R_HALF(al);
    IT3R_HALF(bh);
    IT3R_HALF(bl);
    t = it3r_umul16(ah, bl) + (it3r_umul16(al, bl) >> 16);             /* no partial sum overflows */
    return it3r_umul16(ah, bh) + (t >> 16) + ((it3r_umul16(al, bh) + (t & 0xFFFFu)) >> 16);
#else
    return (uint32_t)(((uint64_t)a * b) >> 32);
#endif
}

/*
 * floor(a f 2^-24) for 0 <= f < 2^24, unsigned: on an AVR with MUL the 32x24-bit product in one asm
 * block, twelve MULs (the 32x32 routine takes sixteen).
 */
IT3R_AVR_INLINE static uint32_t it3r_umul24hi(uint32_t a, uint32_t f)
{
#if defined(__GNUC__) && defined(__AVR_ARCH__) && defined(__AVR_HAVE_MUL__)
    uint32_t r, l, t;
    uint8_t z;
    /* a f = bytes 0-2 of l, then r (bytes 3-6: the result); t: the partial products of the middle */
    __asm__(
        "clr %[z]"                 "\n\t"
        "mul %A[a], %A[f]"         "\n\t" "movw %A[l], r0"   "\n\t"
        "mul %B[a], %B[f]"         "\n\t" "mov %C[l], r0"    "\n\t" "mov %A[r], r1"    "\n\t"
        "mul %B[a], %A[f]"         "\n\t" "add %B[l], r0"    "\n\t" "adc %C[l], r1" "\n\t" "adc %A[r], %[z]" "\n\t"
        "mul %A[a], %B[f]"         "\n\t" "add %B[l], r0"    "\n\t" "adc %C[l], r1" "\n\t" "adc %A[r], %[z]" "\n\t"
        "mul %C[a], %C[f]"         "\n\t" "mov %B[r], r0"    "\n\t" "mov %C[r], r1"    "\n\t"
        "mul %D[a], %C[f]"         "\n\t" "add %C[r], r0"    "\n\t" "mov %D[r], r1" "\n\t" "adc %D[r], %[z]" "\n\t"
        "mul %C[a], %A[f]"         "\n\t" "movw %A[t], r0"   "\n\t"
        "mul %D[a], %B[f]"         "\n\t" "movw %C[t], r0"   "\n\t"
        "mul %D[a], %A[f]"         "\n\t" "add %B[t], r0"    "\n\t" "adc %C[t], r1" "\n\t" "adc %D[t], %[z]" "\n\t"
        "mul %C[a], %B[f]"         "\n\t" "add %B[t], r0"    "\n\t" "adc %C[t], r1" "\n\t" "adc %D[t], %[z]" "\n\t"
        "add %C[l], %A[t]"         "\n\t" "adc %A[r], %B[t]" "\n\t" "adc %B[r], %C[t]" "\n\t"
        "adc %C[r], %D[t]"         "\n\t" "adc %D[r], %[z]"  "\n\t"
        "mul %A[a], %C[f]"         "\n\t" "movw %A[t], r0"   "\n\t"
        "mul %B[a], %C[f]"         "\n\t" "add %B[t], r0"    "\n\t" "mov %C[t], r1" "\n\t" "adc %C[t], %[z]" "\n\t"
        "add %C[l], %A[t]"         "\n\t" "adc %A[r], %B[t]" "\n\t" "adc %B[r], %C[t]" "\n\t"
        "adc %C[r], %[z]"          "\n\t" "adc %D[r], %[z]"  "\n\t"
        "clr r1"
        : [r] "=&r"(r), [l] "=&r"(l), [t] "=&r"(t), [z] "=&r"(z)
        : [a] "r"(a), [f] "r"(f));
    return r;
#else
    return (uint32_t)(((uint64_t)a * f) >> 24);
#endif
}

/*
 * floor(x k 2^-32) for a signal x and a constant k >= 0: floor(x_u k 2^-32) - k [x < 0] on AVR,
 * with fewer products where k has zero bytes (the tests fold): two 16x16 ones where a half of k is 0,
 * floor(floor(x_u k 2^-16) 2^-16); the 32x24-bit one where its top or low byte is.
 */
IT3R_AVR_INLINE static int32_t it3r_mulhi_xk(int32_t x, uint32_t k)
{
#if defined(__AVR__)
    uint32_t r = (k & 0xFFFFu) == 0u ? it3r_mulu32x16((uint32_t)x, (uint16_t)(k >> 16))
               : (k >> 16) == 0u     ? it3r_mulu32x16((uint32_t)x, (uint16_t)k) >> 16
               : (k >> 24) == 0u     ? it3r_umul24hi((uint32_t)x, k) >> 8
               : (k & 0xFFu) == 0u   ? it3r_umul24hi((uint32_t)x, k >> 8)
                                     : it3r_mulhi((uint32_t)x, k);
    if (x < 0) {
        r -= k;
    }
    return (int32_t)r;
#else
    return (int32_t)(((int64_t)x * (int64_t)k) >> 32);
#endif
}

/* floor(v f 2^-24) for 0 <= f < 2^24: tanh's products by t = f 2^-23 (t 2^31, its Q0.31 form, has a zero low byte) */
IT3R_AVR_INLINE static int32_t it3r_mul_f24(int32_t v, uint32_t f)
{
#if defined(__AVR__)
    uint32_t r = it3r_umul24hi((uint32_t)v, f);
    if (v < 0) {
        r -= f << 8;
    }
    return (int32_t)r;
#else
    return (int32_t)(((int64_t)v * (int64_t)f) >> 24);
#endif
}

/*
 * A 64-bit intermediate (linear-combination accumulator, product of two
 * signals) before it is rounded and saturated to int32. On AVR it is two
 * 32-bit words, value hi 2^32 + lo, with 32-bit operations only: avr-gcc
 * forms int64 arithmetic in libgcc calls (__muldi3, __ashrdi3, ...),
 * hundreds of cycles each. int64_t elsewhere (the Cortex-M3 has SMULL).
 * Both give the same value bit for bit.
 */
#if defined(__AVR__)
typedef struct {
    int32_t hi;
    uint32_t lo;
} it3r_wide_t;
#else
typedef int64_t it3r_wide_t;
#endif

/* 0 as a wide value */
IT3R_FOLD static it3r_wide_t it3r_wide0(void)
{
#if defined(__AVR__)
    it3r_wide_t w;
    w.hi = 0;
    w.lo = 0u;
    return w;
#else
    return 0;
#endif
}

/* t as a wide value */
IT3R_FOLD static it3r_wide_t it3r_wide(int32_t t)
{
#if defined(__AVR__)
    it3r_wide_t w;
    w.hi = t >> 31;
    w.lo = (uint32_t)t;
    return w;
#else
    return t;
#endif
}

/*
 * (hi, lo) += (or -=) t sign-extended, or the pair (th, tl): an add (subtract) with carry through the
 * eight bytes in avr-gcc's asm (its C spends a 32-bit compare on the carry); C elsewhere.
 */
#if defined(__AVR_ARCH__)
#define IT3R_W32(op, opc, hi, lo, t)                                                          \
    __asm__("mov __tmp_reg__, %D[t]\n\tlsl __tmp_reg__\n\tsbc __tmp_reg__, __tmp_reg__\n\t"  \
            op " %A[l], %A[t]\n\t" opc " %B[l], %B[t]\n\t" opc " %C[l], %C[t]\n\t"            \
            opc " %D[l], %D[t]\n\t" opc " %A[h], __tmp_reg__\n\t" opc " %B[h], __tmp_reg__\n\t" \
            opc " %C[h], __tmp_reg__\n\t" opc " %D[h], __tmp_reg__"                            \
            : [h] "+r"(hi), [l] "+r"(lo) : [t] "r"(t))
#define IT3R_W64(op, opc, hi, lo, th, tl)                                                     \
    __asm__(op " %A[l], %A[b]\n\t" opc " %B[l], %B[b]\n\t" opc " %C[l], %C[b]\n\t"            \
            opc " %D[l], %D[b]\n\t" opc " %A[h], %A[a]\n\t" opc " %B[h], %B[a]\n\t"             \
            opc " %C[h], %C[a]\n\t" opc " %D[h], %D[a]"                                        \
            : [h] "+r"(hi), [l] "+r"(lo) : [a] "r"(th), [b] "r"(tl))
#endif

/* *w += t */
IT3R_FOLD static void it3r_wadd(it3r_wide_t *w, int32_t t)
{
#if defined(__AVR_ARCH__)
    IT3R_W32("add", "adc", w->hi, w->lo, t);
#elif defined(__AVR__)
    uint32_t lo = w->lo + (uint32_t)t;
    w->hi += (int32_t)(lo < w->lo) - (int32_t)(t < 0);
    w->lo = lo;
#else
    *w += t;
#endif
}

/* *w -= t */
IT3R_FOLD static void it3r_wsub(it3r_wide_t *w, int32_t t)
{
#if defined(__AVR_ARCH__)
    IT3R_W32("sub", "sbc", w->hi, w->lo, t);
#elif defined(__AVR__)
    uint32_t lo = w->lo - (uint32_t)t;
    w->hi += (int32_t)(t < 0) - (int32_t)(w->lo < (uint32_t)t);
    w->lo = lo;
#else
    *w -= t;
#endif
}

/* (hi, lo) op= x 2^m, 1 <= m <= 4: x and its sign byte e shifted as 40 bits, then added (subtracted) */
#define IT3R_W40(op, opc, hi, lo, x, m)                                                        \
    do {                                                                                        \
        uint32_t x_ = (uint32_t)(x);                                                            \
        uint8_t e_, s_, k_ = (m);                                                               \
        __asm__("mov %[e], %D[x]\n\tlsl %[e]\n\tsbc %[e], %[e]\n"                                \
                "1:\tlsl %A[x]\n\trol %B[x]\n\trol %C[x]\n\trol %D[x]\n\trol %[e]\n\t"             \
                "dec %[k]\n\tbrne 1b\n\tmov %[s], %[e]\n\tlsl %[s]\n\tsbc %[s], %[s]\n\t"           \
                op " %A[l], %A[x]\n\t" opc " %B[l], %B[x]\n\t" opc " %C[l], %C[x]\n\t"              \
                opc " %D[l], %D[x]\n\t" opc " %A[h], %[e]\n\t" opc " %B[h], %[s]\n\t"               \
                opc " %C[h], %[s]\n\t" opc " %D[h], %[s]"                                        \
                : [h] "+r"(hi), [l] "+r"(lo), [x] "+r"(x_), [e] "=&r"(e_), [s] "=&r"(s_), [k] "+d"(k_)); \
    } while (0)

/* the same for 5 <= m <= 7 as (x 2^8) 2^-(8 - m): a byte move and 8 - m shifts right of the 40 bits */
#define IT3R_W40R(op, opc, hi, lo, x, m)                                                       \
    do {                                                                                        \
        uint32_t x_ = (uint32_t)(x);                                                            \
        uint8_t b_, s_, k_ = (uint8_t)(8u - (m));                                               \
        __asm__("clr %[b]\n"                                                                     \
                "1:\tasr %D[x]\n\tror %C[x]\n\tror %B[x]\n\tror %A[x]\n\tror %[b]\n\t"              \
                "dec %[k]\n\tbrne 1b\n\tmov %[s], %D[x]\n\tlsl %[s]\n\tsbc %[s], %[s]\n\t"           \
                op " %A[l], %[b]\n\t" opc " %B[l], %A[x]\n\t" opc " %C[l], %B[x]\n\t"               \
                opc " %D[l], %C[x]\n\t" opc " %A[h], %D[x]\n\t" opc " %B[h], %[s]\n\t"              \
                opc " %C[h], %[s]\n\t" opc " %D[h], %[s]"                                        \
                : [h] "+r"(hi), [l] "+r"(lo), [x] "+r"(x_), [b] "=&r"(b_), [s] "=&r"(s_), [k] "+d"(k_)); \
    } while (0)

/* *w += x 2^m (neg = 0) or -= (neg = 1), 1 <= m <= 31 */
IT3R_FOLD static void it3r_wadd_shl(it3r_wide_t *w, int32_t x, uint8_t m, uint8_t neg)
{
#if defined(__AVR_ARCH__)
    if (m >= 5u && m < 8u) {
        if (neg) {
            IT3R_W40R("sub", "sbc", w->hi, w->lo, x, m);
        } else {
            IT3R_W40R("add", "adc", w->hi, w->lo, x, m);
        }
        return;
    }
    if (m < 5u) {
        if (neg) {
            IT3R_W40("sub", "sbc", w->hi, w->lo, x, m);
        } else {
            IT3R_W40("add", "adc", w->hi, w->lo, x, m);
        }
        return;
    }
#endif
#if defined(__AVR__)
    int32_t th = it3r_shr(x, (uint8_t)(32u - m));
    uint32_t tl = it3r_shl((uint32_t)x, m);
#if defined(__AVR_ARCH__)
    if (neg) {
        IT3R_W64("sub", "sbc", w->hi, w->lo, th, tl);
    } else {
        IT3R_W64("add", "adc", w->hi, w->lo, th, tl);
    }
#else
    uint32_t lo;
    if (neg) {
        lo = w->lo - tl;
        w->hi = w->hi - th - (int32_t)(w->lo < tl);
    } else {
        lo = w->lo + tl;
        w->hi = w->hi + th + (int32_t)(lo < tl);
    }
    w->lo = lo;
#endif
#else
    int64_t t = (int64_t)x * ((int64_t)1 << m);
    *w += neg ? -t : t;
#endif
}

/* a b exactly (neg = 0) or -(a b) (neg = 1) */
IT3R_FOLD static it3r_wide_t it3r_wmul(int32_t a, int32_t b, uint8_t neg)
{
#if defined(__AVR__)
    it3r_wide_t w;
    uint32_t hi, lo;
#if defined(IT3R_UMUL32_ASM)
    it3r_umul32((uint32_t)a, (uint32_t)b, &hi, &lo);
#else
    /* the unsigned product from four 16x16 ones */
    uint16_t ah = (uint16_t)((uint32_t)a >> 16), al = (uint16_t)a, bh = (uint16_t)((uint32_t)b >> 16), bl = (uint16_t)b;
    uint32_t ll = it3r_umul16(al, bl), lh = it3r_umul16(al, bh), hl = it3r_umul16(ah, bl);
    uint32_t mid = (ll >> 16) + (lh & 0xFFFFu) + (hl & 0xFFFFu);                /* < 3 2^16 */
    hi = it3r_umul16(ah, bh) + (lh >> 16) + (hl >> 16) + (mid >> 16);
    lo = (mid << 16) | (ll & 0xFFFFu);
#endif
    if (a < 0) {                                     /* the signed product's high word */
        hi -= (uint32_t)b;
    }
    if (b < 0) {
        hi -= (uint32_t)a;
    }
    if (neg) {                                       /* -(hi 2^32 + lo) */
        hi = ~hi + (uint32_t)(lo == 0u);
        lo = 0u - lo;
    }
    w.hi = (int32_t)hi;
    w.lo = lo;
    return w;
#else
    int64_t p = (int64_t)a * b;
    return neg ? -p : p;
#endif
}

/*
 * The top word of (h, l) 2^c, 1 <= c <= 31 (a constant: it folds): whole bytes moved, then the rest
 * shifted through h and the next byte of l only, in avr-gcc's asm (its C shifts all eight bytes).
 */
#if defined(__AVR__)
IT3R_FOLD static uint32_t it3r_top_shl(uint32_t h, uint32_t l, uint8_t c)
{
    uint8_t q = (uint8_t)(c >> 3), k = (uint8_t)(c & 7u);
    uint8_t b = (uint8_t)(l >> (24u - 8u * q));
    if (q > 0u) {
        h = (h << (8u * q)) | (l >> (32u - 8u * q));
    }
    if (k > 0u) {
#if defined(__AVR_ARCH__)
        __asm__("1: lsl %[b]\n\trol %A[h]\n\trol %B[h]\n\trol %C[h]\n\trol %D[h]\n\tdec %[k]\n\tbrne 1b"
                : [h] "+r"(h), [b] "+r"(b), [k] "+d"(k));
#else
        h = (h << k) | (uint32_t)(b >> (8u - k));
#endif
    }
    return h;
}
#endif

/*
 * *r = w 2^-sh rounded half up, 1 <= sh <= 62, saturated to int32; returns whether it saturated.
 * Inline: sh is a constant at every call, its shifts and bounds fold.
 */
IT3R_FOLD static uint8_t it3r_wround(it3r_wide_t w, uint8_t sh, int32_t *r)
{
#if defined(__AVR__)
    int32_t hi = w.hi;
    uint32_t lo = w.lo;
    if (sh > 32u) {                              /* |w| < 2^62: |w 2^-sh| < 2^30 */
        *r = it3r_shr(hi + ((int32_t)1 << (sh - 33u)), (uint8_t)(sh - 32u));
        return 0;
    }
    lo += (uint32_t)1 << (sh - 1u);
    hi += (int32_t)(lo < (uint32_t)1 << (sh - 1u));
    if (sh == 32u) {
        *r = hi;
        return 0;
    }
    /* the result fits iff w + 2^(sh-1) is in [-2^(31+sh), 2^(31+sh)), i.e. hi in [-2^(sh-1), 2^(sh-1)) */
    if (hi >= -((int32_t)1 << (sh - 1u)) && hi < ((int32_t)1 << (sh - 1u))) {
        *r = (int32_t)it3r_top_shl((uint32_t)hi, lo, (uint8_t)(32u - sh));
        return 0;
    }
    *r = hi < 0 ? (int32_t)IT3R_I32_MIN : (int32_t)IT3R_I32_MAX;
    return 1;
#else
    int64_t v = (w + ((int64_t)1 << (sh - 1))) >> sh;
    *r = v > IT3R_I32_MAX ? (int32_t)IT3R_I32_MAX : (v < IT3R_I32_MIN ? (int32_t)IT3R_I32_MIN : (int32_t)v);
    return (uint8_t)(v > IT3R_I32_MAX || v < IT3R_I32_MIN);
#endif
}

/* *r = w 2^m, 0 <= m <= 31, saturated to int32; returns whether it saturated */
IT3R_FOLD static uint8_t it3r_wround_shl(it3r_wide_t w, uint8_t m, int32_t *r)
{
#if defined(__AVR__)
    int32_t v = (int32_t)w.lo;
    if (w.hi == (v >> 31) && v <= (int32_t)2147483647 >> m && v >= ((int32_t)-2147483647 - 1) >> m) {
        *r = (int32_t)it3r_shl((uint32_t)v, m);
        return 0;
    }
    *r = w.hi < 0 ? (int32_t)IT3R_I32_MIN : (int32_t)IT3R_I32_MAX;   /* w 2^m beyond int32: by its sign */
    return 1;
#else
    int64_t v = w * ((int64_t)1 << m);
    *r = v > IT3R_I32_MAX ? (int32_t)IT3R_I32_MAX : (v < IT3R_I32_MIN ? (int32_t)IT3R_I32_MIN : (int32_t)v);
    return (uint8_t)(v > IT3R_I32_MAX || v < IT3R_I32_MIN);
#endif
}

/* w 2^-sh rounded (sh >= 1) or w 2^-sh, sh <= 0, saturated to int32 (counted) */
IT3R_FOLD static int32_t it3r_wsat(it3r_wide_t w, int8_t sh, it3r_state_t *s)
{
    int32_t r;
    if (sh > 0 ? it3r_wround(w, (uint8_t)sh, &r) : it3r_wround_shl(w, (uint8_t)-sh, &r)) {
        s->overflow_count++;
    }
    return r;
}

/* w 2^-sh rounded, clamped to [lo, hi] by design (not counted) */
IT3R_FOLD static int32_t it3r_wclamp(it3r_wide_t w, int8_t sh, int32_t lo, int32_t hi)
{
    int32_t r;
    (void)(sh > 0 ? it3r_wround(w, (uint8_t)sh, &r) : it3r_wround_shl(w, (uint8_t)-sh, &r));
    return r < lo ? lo : (r > hi ? hi : r);
}

/* a b 2^-32 from the three upper 16x16 products: floor(a b 2^-32) or up to 2 less */
IT3R_AVR_INLINE static uint32_t it3r_mulhi3(uint32_t a, uint32_t b)
{
    uint16_t ah = (uint16_t)(a >> 16), al = (uint16_t)a, bh = (uint16_t)(b >> 16), bl = (uint16_t)b;
    IT3R_HALF(ah);
    IT3R_HALF(al);
    IT3R_HALF(bh);
    IT3R_HALF(bl);
    return it3r_umul16(ah, bh) + (it3r_umul16(ah, bl) >> 16) + (it3r_umul16(al, bh) >> 16);
}

/*
 * floor(a b 2^-8) exactly, for a, b < 2^24 and a b < 2^40: the product of two sums of Q0.16 firings
 * (the FLS's D(s)). On AVR from the 16-bit parts, every shift whole bytes; the 64-bit product elsewhere.
 */
IT3R_AVR_INLINE static uint32_t it3r_mul_sums(uint32_t a, uint32_t b)
{
#if defined(__AVR__)
    uint16_t al = (uint16_t)a, bl = (uint16_t)b;
    uint8_t ah = (uint8_t)(a >> 16), bh = (uint8_t)(b >> 16);
    IT3R_HALF(al);
    IT3R_HALF(bl);
    return (it3r_umul16(al, bl) >> 8) + ((it3r_umul8x16(ah, bl) + it3r_umul8x16(bh, al)) << 8) +
           ((uint32_t)(uint16_t)(ah * bh) << 24);
#else
    return (uint32_t)(((uint64_t)a * b) >> 8);
#endif
}

/* v rounded to its top 16 bits (Q0.32 to Q0.16), saturated at 0xFFFF */
IT3R_FOLD static uint16_t it3r_round16(uint32_t v)
{
    return v >= 0xFFFF8000u ? (uint16_t)0xFFFFu : (uint16_t)((v + 0x8000u) >> 16);
}

/* v 2^-(k+1) rounded, saturated at 0xFFFF, 0 <= k <= 31 */
IT3R_FOLD static uint16_t it3r_round_shr16(uint32_t v, uint8_t k)
{
    v >>= k;
    v = (v >> 1) + (v & 1u);                        /* rounded: no wrap at 2^32 - 1 */
    return v > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)v;
}

/* v 2^-sh rounded, saturated at 0xFFFF (right shifts in byte steps first: cheap on 8-bit MCUs) */
static uint16_t it3r_scale16(uint32_t v, int16_t sh)
{
    uint8_t k;
    if (sh <= 0) {
        k = (uint8_t)-sh;
        return k < 16u && v <= (0xFFFFu >> k) ? (uint16_t)(v << k) : (uint16_t)(v ? 0xFFFFu : 0u);
    }
    if (sh > 32) {
        return 0;
    }
    k = (uint8_t)(sh - 1);                          /* ((v 2^-(sh-1)) + 1) / 2 */
    if (k >= 16u) {
        v >>= 16;
        k = (uint8_t)(k - 16u);
    }
    if (k >= 8u) {
        v >>= 8;
        k = (uint8_t)(k - 8u);
    }
    return it3r_round_shr16(v, k);
}

/* |x - c| of two Q1.30 values, Q2.30 */
IT3R_AVR_INLINE static uint32_t it3r_dist(int32_t x, int32_t c)
{
    return x >= c ? (uint32_t)x - (uint32_t)c : (uint32_t)c - (uint32_t)x;
}

/* Shift *v left until its top bit is set (v > 0); returns the number of places. */
IT3R_AVR_INLINE static uint8_t it3r_norm(uint32_t *v)
{
    uint8_t k = 0, i;
    if (*v < 0x10000u) {
        *v <<= 16;
        k = 16;
    }
    if (*v < 0x1000000u) {
        *v <<= 8;
        k = (uint8_t)(k + 8u);
    }
    for (i = 0; i < 7u && *v < 0x80000000u; i++) {
        *v <<= 1;
        k++;
    }
    return k;
}

/*
 * The sparse FLS's memberships (6)-(9), where the plan finds the widths of an input's sets equal.
 * it3r_tri2: d / wu and d / wl for 1/wu = bh 2^16 and 1/wl = 2^j / wu (1 <= j <= 15), exactly
 * mulhi3(d, 1/wu) (returned) and mulhi3(d, 1/wl) (*tl), from the two 16x16 products of d bh.
 */
IT3R_AVR_INLINE static uint32_t it3r_tri2(uint32_t d, uint16_t bh, uint8_t j, uint32_t *tl)
{
#if defined(__AVR__)
    uint16_t dh = (uint16_t)(d >> 16), dl = (uint16_t)d;
    uint32_t p, tu;
    IT3R_HALF(dh);
    IT3R_HALF(dl);
    p = it3r_umul16(dl, bh);
    tu = it3r_umul16(dh, bh) + (p >> 16);
    *tl = (tu << j) + (uint16_t)((uint16_t)p >> (16u - j));   /* floor((tu 2^16 + p mod 2^16) 2^(j-16)) */
    return tu;
#else
    uint64_t p = (uint64_t)d * bh;
    *tl = (uint32_t)(p >> (16u - j));
    return (uint32_t)(p >> 16);
#endif
}

/* the places it3r_norm shifts v (31 for v = 0); CLZ where the target has it */
IT3R_AVR_INLINE static uint8_t it3r_lead(uint32_t v)
{
#if defined(__GNUC__) && defined(__ARM_FEATURE_CLZ) && __SIZEOF_INT__ == 4
    return v ? (uint8_t)__builtin_clz((unsigned int)v) : 31u;
#else
    return it3r_norm(&v);
#endif
}

/* the seed of 1/x on [1/2 + k/128, 1/2 + (k + 1)/128), k = 0 .. 63: 2 / (its ends' sum), Q1.15 */
static IT3R_ROM uint16_t it3r_recip_seed[64] = {
    65028u, 64035u, 63072u, 62138u, 61231u, 60350u, 59494u, 58662u,
    57852u, 57065u, 56299u, 55554u, 54828u, 54120u, 53431u, 52759u,
    52103u, 51464u, 50840u, 50231u, 49637u, 49056u, 48489u, 47935u,
    47393u, 46864u, 46346u, 45839u, 45344u, 44859u, 44384u, 43919u,
    43464u, 43019u, 42582u, 42154u, 41734u, 41323u, 40920u, 40525u,
    40137u, 39756u, 39383u, 39017u, 38657u, 38304u, 37958u, 37617u,
    37283u, 36954u, 36631u, 36314u, 36003u, 35696u, 35395u, 35099u,
    34808u, 34521u, 34239u, 33962u, 33689u, 33421u, 33157u, 32897u,
};

/*
 * 2^63 / m for m in [2^31, 2^32), i.e. 1/x in Q1.31 for x = m 2^-32 in [1/2, 1), capped at 2^32 - 1:
 * y0 from the table by the 6 bits of m below its top one (|e| < 0.0078 for e = 1 - x y0), then
 * y = y0 (1 + e + e^2): 1/x = y0 / (1 - e), so its relative error is e^3, with the roundings at most
 * 2^-20 (docs/fixed-point.md).
 */
IT3R_AVR_INLINE static uint32_t it3r_recip_norm(uint32_t m)
{
    uint16_t y0 = IT3R_ROM_U16(&it3r_recip_seed[(uint8_t)((uint8_t)(m >> 24) >> 1) & 63u]);   /* whole bytes first */
    uint32_t p = it3r_mulu32x16(m, y0);                                   /* x y0, Q1.31 */
    int32_t e = p <= 0x80000000u ? (int32_t)(0x80000000u - p) : -(int32_t)(p - 0x80000000u);   /* e 2^31, |e| < 2^24 */
    uint16_t ea = (uint16_t)((uint32_t)(e < 0 ? -e : e) >> 8);           /* |e| 2^23 < 2^16 */
    int32_t corr = it3r_muls32x16(2 * e + 4 * (int32_t)(it3r_umul16(ea, ea) >> 16), y0);   /* y0 (e + e^2), Q1.31 */
    uint32_t y = (uint32_t)y0 << 16;                                      /* y0, Q1.31 */
    if (corr >= 0) {
        return y > 0xFFFFFFFFu - (uint32_t)corr ? 0xFFFFFFFFu : y + (uint32_t)corr;
    }
    return y - (uint32_t)-corr;
}

/* 2^shift / d for d > 0, saturated to int32 */
IT3R_FOLD static int32_t it3r_recip(int32_t d, int8_t shift, it3r_state_t *s)
{
    uint32_t m = (uint32_t)d;
    int16_t k;
    if (d <= 0) {
        s->overflow_count++;
        return (int32_t)IT3R_I32_MAX;
    }
    k = (int16_t)(63 - shift - it3r_norm(&m));   /* 2^shift / d = recip_norm(d 2^z) 2^(shift + z - 63) */
    if (k < 1) {
        s->overflow_count++;
        return (int32_t)IT3R_I32_MAX;
    }
    if (k > 32) {
        return 0;
    }
    m = it3r_recip_norm(m) >> (k - 1);
    m = (m >> 1) + (m & 1u);                        /* rounded: no wrap at 2^32 - 1 */
    /* k >= 1: 2^shift / d <= 2^31, so 2^31 - 1 is within one LSB (not an overflow) */
    return m > (uint32_t)IT3R_I32_MAX ? (int32_t)IT3R_I32_MAX : (int32_t)m;
}

/* tanh(k / 16), k = 0 .. 128, Q1.30 */
static IT3R_ROM int32_t it3r_tanh_table[129] = {
0, 67021619, 133523019, 199000008, 262979411, 325032097,
384783327, 441919982, 496194519, 547425766, 595496917, 640351229,
681985995, 720445410, 755812887, 788203292, 817755498, 844625518,
868980407, 890993016, 910837623, 928686409, 944706725, 959059047,
971895537, 983359117, 993582944, 1002690226, 1010794288, 1017998824,
1024398298, 1030078428, 1035116732, 1039583108, 1043540415, 1047045057,
1050147544, 1052893030, 1055321814, 1057469822, 1059369036, 1061047900,
1062531689, 1063842843, 1065001270, 1066024621, 1066928539, 1067726879,
1068431906, 1069054476, 1069604193, 1070089550, 1070518060, 1070896360,
1071230320, 1071525125, 1071785356, 1072015063, 1072217818, 1072396782,
1072554741, 1072694159, 1072817210, 1072925813, 1073021665, 1073106261,
1073180922, 1073246815, 1073304968, 1073356291, 1073401585, 1073441558,
1073476836, 1073507970, 1073535446, 1073559694, 1073581093, 1073599978,
1073616644, 1073631353, 1073644333, 1073655788, 1073665897, 1073674818,
1073682692, 1073689640, 1073695771, 1073701183, 1073705958, 1073710172,
1073713891, 1073717174, 1073720070, 1073722626, 1073724882, 1073726873,
1073728629, 1073730180, 1073731548, 1073732756, 1073733821, 1073734761,
1073735591, 1073736324, 1073736970, 1073737540, 1073738044, 1073738488,
1073738880, 1073739226, 1073739531, 1073739801, 1073740038, 1073740248,
1073740433, 1073740597, 1073740741, 1073740868, 1073740980, 1073741080,
1073741167, 1073741244, 1073741312, 1073741373, 1073741426, 1073741472,
1073741514, 1073741550, 1073741582,
};

/* the Hermite slopes h tanh'(k / 16) = (1 - tanh^2) / 16, Q1.30 */
static IT3R_ROM int32_t it3r_tanh_slope[129] = {
67108864, 66847401, 66071115, 64803782, 63083329, 60959465,
58490742, 55741300, 52777614, 49665485, 46467462, 43240830,
40036196, 36896667, 33857556, 30946515, 28184001, 25583969,
23154691, 20899632, 18818323, 16907175, 15160226, 13569792,
12127017, 10822338, 9645850, 8587598, 7637800, 6787007,
6026218, 5346952, 4741297, 4201922, 3722083, 3295610,
2916881, 2580798, 2282752, 2018588, 1784574, 1577361,
1393952, 1231669, 1088122, 961184, 848959, 749762,
662099, 584640, 516207, 455758, 402366, 355212,
313571, 276801, 244336, 215672, 190366, 168025,
148303, 130894, 115527, 101963, 89990, 79422,
70094, 61862, 54596, 48183, 42523, 37528,
33119, 29229, 25795, 22764, 20090, 17730,
15647, 13808, 12186, 10754, 9491, 8375,
7391, 6523, 5756, 5080, 4483, 3956,
3492, 3081, 2719, 2400, 2118, 1869,
1649, 1456, 1284, 1134, 1000, 883,
779, 688, 607, 535, 473, 417,
368, 325, 287, 253, 223, 197,
174, 153, 135, 119, 105, 93,
82, 72, 64, 56, 50, 44,
39, 34, 30,
};


/*
 * tanh(x), x in Q4.27, result Q1.30: cubic Hermite interpolation of the table
 * (slopes 1 - tanh^2) in Horner form y0 + t (m0 + t (c2 + t c3)); sign(x) beyond
 * |x| = 8.0; |error| <= 5e-07.
 */
static int32_t it3r_tanh(int32_t x)
{
    uint32_t ax = x < 0 ? 0u - (uint32_t)x : (uint32_t)x;
    uint32_t f;
    int32_t y0, y1, m0, m1, d, d2, c2, c3, y;
    uint8_t idx;
    if (ax >= 1073741824u) {
        return x < 0 ? -(int32_t)IT3R_ONE : (int32_t)IT3R_ONE;
    }
    idx = (uint8_t)((uint8_t)(ax >> 24) * 2u + (uint8_t)((uint8_t)(ax >> 16) >> 7));   /* x 16 = idx + t: bits 23-29 */
    f = ax & 0x7FFFFFu;                              /* t = f 2^-23 */
    y0 = IT3R_ROM_I32(&it3r_tanh_table[idx]);
    y1 = IT3R_ROM_I32(&it3r_tanh_table[idx + 1u]);
    m0 = IT3R_ROM_I32(&it3r_tanh_slope[idx]);
    m1 = IT3R_ROM_I32(&it3r_tanh_slope[idx + 1u]);
    d = y1 - y0;
    d2 = d * 2;
    IT3R_KEEP(d2);                                   /* 3 d as d + 2 d: avr-gcc calls libgcc for 3 d */
    c2 = d + d2 - 2 * m0 - m1;
    c3 = m0 + m1 - d2;
    y = y0 + 2 * it3r_mul_f24(m0 + 2 * it3r_mul_f24(c2 + 2 * it3r_mul_f24(c3, f), f), f);   /* v t = 2 floor(v f 2^-24) */
    return x < 0 ? -y : y;
}

/* 48-bit accumulators: value = hi 2^16 + lo, with 16 more fractional bits than hi. */
static int64_t it3r_acc_get(int32_t hi, uint16_t lo)
{
    return (int64_t)hi * 65536 + (int64_t)lo;
}

static void it3r_acc_set(int32_t *hi, uint16_t *lo, int64_t v)
{
    *hi = (int32_t)(v >> 16);
    *lo = (uint16_t)(v & 0xFFFF);
}

/*
 * The kernels of the sparse FLS's type reduction (21)-(22) and its output and update (18), (36), once
 * per firing rule. On AVR each is one asm block (avr-gcc's C of them spills and propagates carries
 * through bytes known to be 0); results as in the C elsewhere, bit for bit.
 */

/*
 * min(0xFFFF, floor(v 2^-sh)) for many v and one sh, 1 <= sh <= IT3R_SHR16_MAX, planned once by
 * it3r_shr16_plan: with v = zs + half, scale16(zs, sh). On AVR a byte move (q2: sh > 8) and the
 * product with m = 2^(8 - sh % 8) for the rest (no carries: m is a power of 2).
 */
#define IT3R_SHR16_MAX 16
typedef struct {
    uint32_t half;                                  /* 2^(sh - 1) */
    uint8_t sh, m, q2;
} it3r_shr16_t;

/* the plan of sh; returns whether sh is in range (else half = 0 and scale16 is to be used) */
IT3R_FOLD static uint8_t it3r_shr16_plan(it3r_shr16_t *c, int16_t sh)
{
    uint8_t ok = sh >= 1 && sh <= IT3R_SHR16_MAX;
    c->sh = ok ? (uint8_t)sh : 1u;
    c->half = ok ? (uint32_t)1 << (c->sh - 1u) : 0u;
    c->q2 = c->sh > 8u;
    c->m = (uint8_t)(1u << ((8u - (c->sh & 7u)) & 7u));
    return ok;
}

IT3R_FOLD static uint16_t it3r_shr16(uint32_t v, const it3r_shr16_t *c)
{
#if defined(__AVR_ARCH__) && defined(__AVR_HAVE_MUL__)
    uint16_t r;
    uint8_t t;
    if (c->q2) {
        v >>= 8;
    }
    __asm__("mul %A[v], %[m]\n\t" "mov %A[r], r1\n\t"
            "mul %B[v], %[m]\n\t" "or %A[r], r0\n\t" "mov %B[r], r1\n\t"
            "mul %C[v], %[m]\n\t" "or %B[r], r0\n\t" "mov %[t], r1\n\t"
            "mul %D[v], %[m]\n\t" "or %[t], r0\n\t" "or %[t], r1\n\t"
            "breq 1f\n\t"                           /* v m 2^-8 >= 2^16: saturated */
            "clr %A[r]\n\t" "dec %A[r]\n\t" "mov %B[r], %A[r]\n"
            "1:\tclr r1"
            : [r] "=&r"(r), [t] "=&r"(t) : [v] "r"(v), [m] "r"(c->m));
    return r;
#else
    v >>= c->sh;
    return v > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)v;
#endif
}

#if defined(__AVR_ARCH__) && defined(__AVR_HAVE_MUL__) && !defined(IT3R_SMALL_CODE)
/*
 * The zeta of a sparse FLS with four levels, 2 na rows (side, ka) of nb (na, nb <= 4: the displacements of
 * the loads fit), in one asm block on AVR: z[r nb + kb] = scale16(sum_q floor(fa[q 2 na + r] fb[q 2 nb +
 * side nb + kb] 2^-8), sh), sh planned (in range) by shr16_plan. Registers: r2..r9 the fa of the row,
 * r10..r13 the sum (r16 counts the carries out of r11), r14:r15 an fb then the zeta, r17 = 0, r19 kb,
 * r20 the rows left, Z the fb of the row, X the zeta. A sum is rounded and saturated as by shr16 (its
 * byte move, the product with m), the top bit of the byte dropped being the rounding. Inline (its counts and
 * displacements are constants): not in the small image.
 */
#define IT3R_ZETA4 1
#define IT3R_ZETA_LEVEL_ASM(al, ah, d)                                                                      \
    "ldd r14, Z+" d "\n\t" "ldd r15, Z+" d "+1\n\t"                                                          \
    "mul " al ", r14\n\t" "add r10, r1\n\t" "adc r11, r17\n\t" "adc r16, r17\n\t"                                \
    "mul " ah ", r14\n\t" "add r10, r0\n\t" "adc r11, r1\n\t" "adc r16, r17\n\t"                                 \
    "mul " al ", r15\n\t" "add r10, r0\n\t" "adc r11, r1\n\t" "adc r16, r17\n\t"                                 \
    "mul " ah ", r15\n\t" "add r11, r0\n\t" "adc r12, r1\n\t" "adc r13, r17\n\t"
IT3R_FOLD static void it3r_zeta4(uint16_t *z, const uint16_t *fa, const uint16_t *fb, const it3r_shr16_t *c,
                                 uint8_t na, uint8_t nb)
{
    __asm__ __volatile__(
        "ldi r20, %[rows]\n"
        "1:\tmovw r30, %[pa]\n\t"                       /* a row: its fa at the four levels */
        "ld r2, Z\n\t" "ldd r3, Z+1\n\t" "ldd r4, Z+%[sa]\n\t" "ldd r5, Z+%[sa]+1\n\t"
        "ldd r6, Z+2*%[sa]\n\t" "ldd r7, Z+2*%[sa]+1\n\t" "ldd r8, Z+3*%[sa]\n\t" "ldd r9, Z+3*%[sa]+1\n\t"
        "adiw r30, 2\n\t" "movw %[pa], r30\n\t"
        "movw r30, %[pb]\n\t"
        "ldi r19, %[nkb]\n"
        "2:\tclr r10\n\t" "clr r11\n\t" "movw r12, r10\n\t" "clr r16\n\t" "clr r17\n\t"   /* a zeta */
        IT3R_ZETA_LEVEL_ASM("r2", "r3", "0") IT3R_ZETA_LEVEL_ASM("r4", "r5", "%[sb]")
        IT3R_ZETA_LEVEL_ASM("r6", "r7", "2*%[sb]") IT3R_ZETA_LEVEL_ASM("r8", "r9", "3*%[sb]")
        "add r12, r16\n\t" "adc r13, r17\n\t"
        "adiw r30, 2\n\t"
        "sbrs %[q2], 0\n\t" "rjmp 3f\n\t"
        "mov r10, r11\n\t" "mov r11, r12\n\t" "mov r12, r13\n\t" "clr r13\n"
        "3:\tmul r10, %[m]\n\t" "mov r10, r0\n\t" "mov r14, r1\n\t"
        "mul r11, %[m]\n\t" "or r14, r0\n\t" "mov r15, r1\n\t"
        "mul r12, %[m]\n\t" "or r15, r0\n\t" "mov r11, r1\n\t"
        "mul r13, %[m]\n\t" "or r11, r0\n\t" "or r11, r1\n\t"
        "brne 4f\n\t"                                   /* 2^16 or more before the rounding */
        "lsl r10\n\t" "adc r14, r17\n\t" "adc r15, r17\n\t"
        "brcc 5f\n"
        "4:\tclr r14\n\t" "dec r14\n\t" "mov r15, r14\n"
        "5:\tst X+, r14\n\t" "st X+, r15\n\t"
        "dec r19\n\t" "breq 6f\n\t" "rjmp 2b\n"     /* (brne reaches 63 words back) */
        "6:\tcpi r20, %[half]\n\t" "brne 7f\n\t" "movw %[pb], r30\n"   /* the last row of side 0: fb of side 1 */
        "7:\tdec r20\n\t" "breq 8f\n\t" "rjmp 1b\n"
        "8:\tclr r1"
        : [pa] "+r"(fa), [pb] "+r"(fb), [z] "+x"(z)
        : [m] "r"(c->m), [q2] "r"(c->q2), [rows] "M"(2u * na), [half] "M"(na + 1u), [nkb] "M"(nb),
          [sa] "n"(4u * na), [sb] "n"(4u * nb)
        : "r2", "r3", "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "r12", "r13", "r14", "r15", "r16", "r17",
          "r19", "r20", "r30", "r31", "memory");
}
#endif

#if defined(__AVR_ARCH__) && defined(__AVR_HAVE_MUL__) && !defined(IT3R_SMALL_CODE)
/*
 * One side of the sparse FLS's output and update on AVR, each a loop over its n firing rules k in one asm
 * block (inline: n, x and the box are constants; not in the small image). Registers: Z walks z, then
 * addresses theta; X walks idx; r2..r5 the theta of rule k (th[idx[k]]), r6:r7 its low word; r16:r17 z[k];
 * r11..r15 the product (bytes 1 .. 5), r18 = 0, r19 the rules left (theta_update: on the stack, r8 r9
 * r10 r19 hold g).
 */
#define IT3R_THETA_ASM 1
/* r11..r15 = bytes 1 .. 5 of a z, a (four registers) signed, z in r16:r17 */
#define IT3R_MUL32XZ_ASM(a0, a1, a2, a3)                                                                     \
    "mul " a0 ", r16\n\t" "mov r11, r1\n\t"                                                                  \
    "mul " a1 ", r17\n\t" "movw r12, r0\n\t"                                                                 \
    "mul " a3 ", r17\n\t" "movw r14, r0\n\t"                                                                 \
    "mul " a1 ", r16\n\t" "add r11, r0\n\t" "adc r12, r1\n\t" "adc r13, r18\n\t" "adc r14, r18\n\t" "adc r15, r18\n\t" \
    "mul " a0 ", r17\n\t" "add r11, r0\n\t" "adc r12, r1\n\t" "adc r13, r18\n\t" "adc r14, r18\n\t" "adc r15, r18\n\t" \
    "mul " a2 ", r16\n\t" "add r12, r0\n\t" "adc r13, r1\n\t" "adc r14, r18\n\t" "adc r15, r18\n\t"             \
    "mul " a3 ", r16\n\t" "add r13, r0\n\t" "adc r14, r1\n\t" "adc r15, r18\n\t"                               \
    "mul " a2 ", r17\n\t" "add r13, r0\n\t" "adc r14, r1\n\t" "adc r15, r18\n\t"                               \
    "sbrc " a3 ", 7\n\t" "sub r14, r16\n\t" "sbrc " a3 ", 7\n\t" "sbc r15, r17\n\t"
/* the next rule: z[k] into r16:r17, X at idx[k + 1], Z = 2 idx[k] */
#define IT3R_RULE_ASM                                                                                        \
    "movw r30, %[z]\n\t" "ld r16, Z+\n\t" "ld r17, Z+\n\t" "movw %[z], r30\n\t"                               \
    "ld r30, X+\n\t" "ld r31, X+\n\t" "lsl r30\n\t" "rol r31\n\t"

/* acc + th[idx[k]] z[k] 2^-16 rounded over the n rules (acc + muls32x16 each): theta . zeta (18) */
IT3R_FOLD static int32_t it3r_theta_zeta(int32_t acc, const int32_t *th, const uint16_t *idx, const uint16_t *z, uint8_t n)
{
    __asm__ __volatile__(
        "ldi r19, %[n]\n\t" "clr r18\n"
        "1:\t" IT3R_RULE_ASM
        "lsl r30\n\t" "rol r31\n\t" "add r30, %A[th]\n\t" "adc r31, %B[th]\n\t"
        "ld r2, Z\n\t" "ldd r3, Z+1\n\t" "ldd r4, Z+2\n\t" "ldd r5, Z+3\n\t"
        IT3R_MUL32XZ_ASM("r2", "r3", "r4", "r5")
        "lsl r11\n\t"                                   /* the rounding: bit 15 into the carry */
        "adc %A[acc], r12\n\t" "adc %B[acc], r13\n\t" "adc %C[acc], r14\n\t" "adc %D[acc], r15\n\t"
        "dec r19\n\t" "breq 2f\n\t" "rjmp 1b\n"
        "2:\tsubi r26, lo8(2*%[n])\n\t" "sbci r27, hi8(2*%[n])\n\t" "clr r1"   /* X back at idx */
        : [acc] "+r"(acc), [z] "+r"(z)
        : [x] "x"(idx), [th] "r"(th), [n] "M"(n)
        : "r2", "r3", "r4", "r5", "r11", "r12", "r13", "r14", "r15", "r16", "r17", "r18", "r19", "r30", "r31", "memory");
    return acc;
}

/*
 * (36) over the n rules: (hi, lo)[idx[k]] += floor(*g z[k] 2^-x), x = 8 or 16, kept in the box [lo, hi]; hi,
 * lo the words at offh, offl (constants) from base; each bound and hi1 (hi plus 1 LSB) as h 2^16 + l. Z
 * first reads g; X is back at idx after.
 */
#define IT3R_LD48_ASM(h, l)                                                                                  \
    "ldi r16, lo8(%[" l "])\n\t" "mov r6, r16\n\t" "ldi r16, hi8(%[" l "])\n\t" "mov r7, r16\n\t"             \
    "ldi r16, lo8(%[" h "])\n\t" "mov r2, r16\n\t" "ldi r16, hi8(%[" h "])\n\t" "mov r3, r16\n\t"             \
    "ldi r16, hlo8(%[" h "])\n\t" "mov r4, r16\n\t" "ldi r16, hhi8(%[" h "])\n\t" "mov r5, r16\n\t"
#define IT3R_CP48_ASM(h, l)                                                                                  \
    "ldi r16, lo8(%[" l "])\n\t" "cp r6, r16\n\t" "ldi r16, hi8(%[" l "])\n\t" "cpc r7, r16\n\t"              \
    "ldi r16, lo8(%[" h "])\n\t" "cpc r2, r16\n\t" "ldi r16, hi8(%[" h "])\n\t" "cpc r3, r16\n\t"             \
    "ldi r16, hlo8(%[" h "])\n\t" "cpc r4, r16\n\t" "ldi r16, hhi8(%[" h "])\n\t" "cpc r5, r16\n\t"
/* add: the increment's bytes (r11 .. r15, r16 its sign byte) added to the 48 bits r6 r7 r2 .. r5 */
#define IT3R_THETA_UPDATE_ASM(add)                                                                           \
    __asm__ __volatile__(                                                                                    \
        "ld r8, Z\n\t" "ldd r9, Z+1\n\t" "ldd r10, Z+2\n\t" "ldd r19, Z+3\n\t"   /* g */                        \
        "ldi r16, %[n]\n\t" "push r16\n\t" "clr r18\n"                                                       \
        "1:\t" IT3R_RULE_ASM                                                                                 \
        "add r30, %A[base]\n\t" "adc r31, %B[base]\n\t" "subi r30, lo8(-(%[offl]))\n\t" "sbci r31, hi8(-(%[offl]))\n\t" \
        "ld r6, Z\n\t" "ldd r7, Z+1\n\t"                                                                     \
        "lsl r30\n\t" "rol r31\n\t" "sub r30, %A[base]\n\t" "sbc r31, %B[base]\n\t"   /* Z at the high word */  \
        "subi r30, lo8(2*(%[offl])-(%[offh]))\n\t" "sbci r31, hi8(2*(%[offl])-(%[offh]))\n\t"               \
        "ld r2, Z\n\t" "ldd r3, Z+1\n\t" "ldd r4, Z+2\n\t" "ldd r5, Z+3\n\t"                                 \
        IT3R_MUL32XZ_ASM("r8", "r9", "r10", "r19")                                                           \
        "clr r16\n\t" "sbrc r15, 7\n\t" "com r16\n\t"                                                        \
        add                                                                                                  \
        "ldi r16, hhi8(%[h1])\n\t" "cp r5, r16\n\t" "brge 5f\n\t"   /* the top byte inside: so is the rest */  \
        "ldi r16, hhi8(%[lh])\n\t" "cp r16, r5\n\t" "brlt 3f\n"                                              \
        "5:\t" IT3R_CP48_ASM("h1", "l1") "brlt 2f\n\t" IT3R_LD48_ASM("hh", "hl") "rjmp 3f\n"   /* above */      \
        "2:\t" IT3R_CP48_ASM("lh", "ll") "brge 3f\n\t" IT3R_LD48_ASM("lh", "ll")         /* below the box */    \
        "3:\tst Z, r2\n\t" "std Z+1, r3\n\t" "std Z+2, r4\n\t" "std Z+3, r5\n\t"                             \
        "add r30, %A[base]\n\t" "adc r31, %B[base]\n\t"                                                      \
        "subi r30, lo8((%[offh])-2*(%[offl]))\n\t" "sbci r31, hi8((%[offh])-2*(%[offl]))\n\t"                 \
        "lsr r31\n\t" "ror r30\n\t"                                    /* back at the low word */               \
        "st Z, r6\n\t" "std Z+1, r7\n\t"                                                                     \
        "pop r16\n\t" "dec r16\n\t" "breq 4f\n\t" "push r16\n\t" "rjmp 1b\n"                                  \
        "4:\tsubi r26, lo8(2*%[n])\n\t" "sbci r27, hi8(2*%[n])\n\t" "clr r1"                                 \
        : [z] "+r"(z), [gp] "+z"(g)                                                                          \
        : [x] "x"(idx), [base] "r"(base), [offh] "i"(offh), [offl] "i"(offl), [n] "M"(n),                       \
          [h1] "i"(hi1h), [l1] "i"(hi1l), [hh] "i"(hih), [hl] "i"(hil), [lh] "i"(loh), [ll] "i"(lol)             \
        : "r2", "r3", "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "r12", "r13", "r14", "r15", "r16", "r17", "r18", \
          "r19", "memory")
IT3R_FOLD static void it3r_theta_update(void *base, uint16_t offh, uint16_t offl, const uint16_t *idx, const uint16_t *z,
                                        uint8_t n, const int32_t *g, uint8_t x, int32_t hih, uint16_t hil, int32_t hi1h,
                                        uint16_t hi1l, int32_t loh, uint16_t lol)
{
    if (x == 16u) {
        IT3R_THETA_UPDATE_ASM("add r6, r12\n\t" "adc r7, r13\n\t" "adc r2, r14\n\t" "adc r3, r15\n\t"
                              "adc r4, r16\n\t" "adc r5, r16\n\t");
    } else {
        IT3R_THETA_UPDATE_ASM("add r6, r11\n\t" "adc r7, r12\n\t" "adc r2, r13\n\t" "adc r3, r14\n\t"
                              "adc r4, r15\n\t" "adc r5, r16\n\t");
    }
}
#endif

/* it3gen: end runtime */

#endif /* IT3R_FIXED_H */
