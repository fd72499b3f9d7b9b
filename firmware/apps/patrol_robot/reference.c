/*
 * The reference on board (reference.h): r, r', .., r^(n) of period k in the controller's Q formats,
 * from the constants and tables that codegen/robot.py generates into robot_config.h and
 * robot_tables.c (docs/robot.md, "The reference on board").  One kind per build:
 *
 *   ROBOT_REF_CONSTANT  r = ROBOT_REF_CONSTANT_Q, derivatives 0.
 *   ROBOT_REF_SINE      r^(j) = A w^j sin(theta_k + j pi/2) (+ offset for j = 0); the phase
 *                       theta_k = k dphase + phase0 mod 2^32 (a full turn is 2^32) comes from k
 *                       itself, exact, so it never drifts; sin from a quarter-wave table.
 *   ROBOT_REF_SPLINE    a cubic spline through the float reference with a knot every P periods
 *                       (the chaotic path of (49), or a step through its prefilter from the step on):
 *                       per knot the difference to the next value and the second derivative M
 *                       (int16), the full value every ROBOT_SPLINE_BLOCK knots (int32), and per
 *                       phase q = 0..P of an interval its weights: a few 16 x 16-bit products.
 *
 * After ROBOT_REF_HOLD_PERIODS (the reference's end, or where a step has settled) r holds its value
 * and the derivatives are 0.  Integer arithmetic only; the tables are read through ROBOT_ROM_*.
 */
#include "reference.h"

#include "robot_rom.h"

#if ROBOT_REF_KIND != ROBOT_REF_CONSTANT

/* round(x / 2^s) for s = 0..31 (|x| < 2^31 - 1): the same rounding as the controller's runtime. */
static int32_t reference_round_shr(int32_t x, uint8_t s)
{
    return s == 0u ? x : ((x >> (s - 1u)) + 1) >> 1;
}

/* x moved from its fractional bits to those of an output: shift > 0 drops bits (rounded), shift < 0
 * adds them (saturated). */
static int32_t reference_to_frac(int32_t x, int8_t shift)
{
    uint8_t up;
    if (shift >= 0) return reference_round_shr(x, (uint8_t)shift);
    up = (uint8_t)-shift;
    if (x > (INT32_MAX >> up)) return INT32_MAX;
    if (x < (INT32_MIN >> up)) return INT32_MIN;
    return x * ((int32_t)1 << up);
}

#endif

#if ROBOT_REF_KIND == ROBOT_REF_CONSTANT

static void reference_at(uint32_t k, int32_t r[ROBOT_REF_N])
{
    uint8_t j;
    (void)k;
    r[0] = ROBOT_REF_CONSTANT_Q;
    for (j = 1u; j < ROBOT_REF_N; j++) r[j] = 0;
}

#elif ROBOT_REF_KIND == ROBOT_REF_SINE

#if ROBOT_SINE_SEGMENTS != 256u
#error "ROBOT_SINE_SEGMENTS: the phase split below is for 256 segments per quarter wave"
#endif

/*
 * sin(x / 2^30 * pi/2) for x in [0, 2^30], Q15 (0 .. 32768): segment x >> 22 of the quarter wave,
 * interpolated linearly on bits 21..8 of x (the table rises: hi >= lo).  The shifts are split into
 * whole bytes and short 16-bit ones: the AVR shifts 32-bit values a bit at a time.
 */
static uint16_t reference_quarter_sine(uint32_t x)
{
    uint16_t i = (uint16_t)((uint16_t)(x >> 16) >> 6);
    uint16_t lo, rise, frac;
    if (i >= ROBOT_SINE_SEGMENTS) return ROBOT_ROM_U16(&robot_sine_quarter[ROBOT_SINE_SEGMENTS]);
    lo = ROBOT_ROM_U16(&robot_sine_quarter[i]);
    rise = (uint16_t)(ROBOT_ROM_U16(&robot_sine_quarter[i + 1u]) - lo);
    frac = (uint16_t)((uint16_t)(x >> 8) & 0x3FFFu);
    /* round(rise frac / 2^14) = floor((rise frac + 2^13) / 2^8) / 2^6, the first part < 2^14 */
    return (uint16_t)(lo + (uint16_t)((uint16_t)(((uint32_t)rise * frac + 0x2000u) >> 8) >> 6));
}

/* A sin(theta / 2^32 * 2 pi) for |A| < 2^15, in the format of A plus 15 bits: the quarter wave
 * mirrored (quadrants 1, 3) and negated (2, 3). */
static int32_t reference_scaled_sine(uint32_t theta, int16_t amplitude)
{
    uint32_t x = theta & 0x3FFFFFFFu;
    uint8_t quadrant = (uint8_t)((uint8_t)(theta >> 24) >> 6);
    int32_t product = (int32_t)amplitude * reference_quarter_sine((quadrant & 1u) != 0u ? 0x40000000u - x : x);
    return (quadrant & 2u) != 0u ? -product : product;
}

static void reference_at(uint32_t k, int32_t r[ROBOT_REF_N])
{
    uint32_t theta = k * ROBOT_SINE_DPHASE + ROBOT_SINE_PHASE0;
    uint8_t j;
    for (j = 0u; j < ROBOT_REF_N; j++) {                 /* r^(j) = A w^j sin(theta + j pi/2) */
        r[j] = reference_to_frac(reference_scaled_sine(theta + (uint32_t)j * 0x40000000u,
                                                       ROBOT_ROM_I16(&robot_sine_amp[j])),
                                 (int8_t)ROBOT_ROM_I16(&robot_sine_shift[j]));
    }
#if ROBOT_SINE_OFFSET_Q > 0
    r[0] = r[0] > INT32_MAX - ROBOT_SINE_OFFSET_Q ? INT32_MAX : r[0] + ROBOT_SINE_OFFSET_Q;
#elif ROBOT_SINE_OFFSET_Q < 0
    r[0] = r[0] < INT32_MIN - ROBOT_SINE_OFFSET_Q ? INT32_MIN : r[0] + ROBOT_SINE_OFFSET_Q;
#endif
}

#elif ROBOT_REF_KIND == ROBOT_REF_SPLINE

#if ROBOT_REF_N > 3
#error "ROBOT_REF_SPLINE gives r, r', r'' only (a controller of order <= 2)"
#endif

#define REFERENCE_ONE_Q14 16384

static int32_t reference_mul(int16_t x, int16_t y)
{
    return (int32_t)x * y;
}

/* Periods into the table: 16 bits when they fit (the AVR divides those three times faster). */
#if ROBOT_REF_HOLD_PERIODS - ROBOT_SPLINE_START <= 0xFFFFu
typedef uint16_t reference_span_t;
#else
typedef uint32_t reference_span_t;
#endif

/*
 * On the interval [t_i, t_i + h] at b = q / P (a = 1 - b), with d = V_i+1 - V_i, c(x) = x^3 - x and
 * s(x) = x^2 - 1/3:
 *   r   = V_i + b d + h^2/6 (c(a) M_i + c(b) M_i+1)
 *   r'  = d / h + h/2 (s(b) M_i+1 - s(a) M_i)
 *   r'' = a M_i + b M_i+1
 * Phase row q holds b (Q14), h^2/6 c(b) and h/2 s(b); row P - q the same at a.  Every product is
 * 16 x 16 bits and every sum stays under 2^31; the shifts bring the two terms of a sum to one format,
 * then the sum to the output's.
 */
static void reference_at(uint32_t k, int32_t r[ROBOT_REF_N])
{
    reference_span_t n, q;
    uint16_t i;
    int16_t d, m0, m1, b;
    int32_t v, sum;
#if ROBOT_SPLINE_START > 0u
    if (k < ROBOT_SPLINE_START) {                   /* before the table: a step before its time */
        r[0] = 0;
        r[1] = 0;
#if ROBOT_REF_N > 2
        r[2] = 0;
#endif
        return;
    }
#endif
    /* The block of knots, its full value, then knot by knot to the interval of k: i and V_i, q. */
    n = (reference_span_t)(k - ROBOT_SPLINE_START);
    i = (uint16_t)(n / (ROBOT_SPLINE_BLOCK * ROBOT_SPLINE_P));
    q = (reference_span_t)(n % (ROBOT_SPLINE_BLOCK * ROBOT_SPLINE_P));
    v = ROBOT_ROM_I32(&robot_spline_base[i]);
    i = (uint16_t)(i * ROBOT_SPLINE_BLOCK);
    for (; q >= ROBOT_SPLINE_P; q = (reference_span_t)(q - ROBOT_SPLINE_P)) {
        v += ROBOT_ROM_I16(&robot_spline_knots[i][0]);
        i++;
    }
    d = ROBOT_ROM_I16(&robot_spline_knots[i][0]);
    m0 = ROBOT_ROM_I16(&robot_spline_knots[i][1]);
    m1 = ROBOT_ROM_I16(&robot_spline_knots[i + 1u][1]);
    b = ROBOT_ROM_I16(&robot_spline_phase[q][0]);

    sum = reference_round_shr(v + reference_round_shr(reference_mul(b, d), 14u),
                              ROBOT_SPLINE_R0_LIN_SHR)
        + reference_round_shr(reference_mul(ROBOT_ROM_I16(&robot_spline_phase[ROBOT_SPLINE_P - q][1]), m0)
                              + reference_mul(ROBOT_ROM_I16(&robot_spline_phase[q][1]), m1),
                              ROBOT_SPLINE_R0_CUB_SHR);
    r[0] = reference_to_frac(sum, ROBOT_SPLINE_R0_SHIFT);

    sum = reference_round_shr(reference_mul(d, ROBOT_SPLINE_INV_H), ROBOT_SPLINE_R1_LIN_SHR)
        + reference_round_shr(reference_mul(ROBOT_ROM_I16(&robot_spline_phase[q][2]), m1)
                              - reference_mul(ROBOT_ROM_I16(&robot_spline_phase[ROBOT_SPLINE_P - q][2]), m0),
                              ROBOT_SPLINE_R1_CUB_SHR);
    r[1] = reference_to_frac(sum, ROBOT_SPLINE_R1_SHIFT);
#if ROBOT_REF_N > 2
    r[2] = reference_to_frac(reference_mul((int16_t)(REFERENCE_ONE_Q14 - b), m0) + reference_mul(b, m1),
                             ROBOT_SPLINE_R2_SHIFT);
#endif
}

#else
#error "ROBOT_REF_KIND: not a kind this evaluator knows (robot_config.h)"
#endif

void reference_eval(uint32_t k, int32_t r[ROBOT_REF_N])
{
    uint8_t j;
    uint8_t held = (uint8_t)(k > ROBOT_REF_HOLD_PERIODS);
    reference_at(held != 0u ? ROBOT_REF_HOLD_PERIODS : k, r);
    if (held != 0u) {
        for (j = 1u; j < ROBOT_REF_N; j++) r[j] = 0;
    }
}
