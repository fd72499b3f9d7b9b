/*
 * Sharp rangefinder (sharp.h): ADC counts -> millivolts -> median over the last samples ->
 * distance on the calibration curve -> the validity window.
 *
 * Rounding:
 *   mv       = round(counts * vref_mv / 2^adc_bits), half up
 *   median   = the middle sample; of an even count (the first samples after init) the mean of
 *              the two middle ones, rounded down
 *   distance = near + span * off / seg on the segment holding mv (seg its millivolts, span its
 *              micrometres, off = the segment's upper mv - mv), off/seg as a Q16 fraction and
 *              the product each rounded half up: within span / 2^17 + 1/2 um of the exact line,
 *              and exact at the calibration points.
 * Ranges: counts < 2^adc_bits, 1 <= adc_bits <= 16, calibration millivolts strictly decreasing
 * (so no segment is empty) and micrometres increasing in [0, 2^31).
 *
 * The calibration tables may be in flash (ROBOT_ROM on the AVR): cal_mv and cal_um are read
 * only through ROBOT_ROM_U16 / ROBOT_ROM_I32.
 *
 * AVR cost (avr-gcc -Os, measured in simavr by tests/test_robot_drivers.py): sharp_update
 * ~1,400 cycles at worst with a 7-sample median and a 16-point curve: the sorted window is kept
 * up to date (not sorted again), the segment found by bisection, its division a 16-step one.
 */
#include "sharp.h"
#include "robot_fixed.h"

#include "robot_rom.h"


void sharp_init(sharp_t *s)
{
    uint8_t i;

    for (i = 0; i < SHARP_MEDIAN_MAX; i++) {
        s->window[i] = 0;
        s->sorted[i] = 0;
    }
    s->count = 0;
    s->next = 0;
    s->distance_um = 0;
    s->out_of_range = 1;        /* no reading yet */
}

/* round(off * 2^16 / seg) for off < seg: shift-and-subtract, one quotient bit per step (a
 * 16-bit quotient, a quarter of the library's 32-bit division on the AVR). */
static uint16_t fraction_q16(uint16_t off, uint16_t seg)
{
    uint32_t rem = off;
    uint16_t q = 0;
    uint8_t bit;

    for (bit = 0; bit < 16u; bit++) {
        rem <<= 1;
        q = (uint16_t)(q << 1);
        if (rem >= seg) {
            rem -= seg;
            q |= 1u;
        }
    }
    return (uint16_t)(q + (rem << 1 >= seg));   /* round half up: below 2^16 as off < seg */
}

/* round(span * frac / 2^16) for span < 2^31 in 16x16 -> 32 bit products: span = hi 2^16 + lo. */
static uint32_t scale_q16(uint32_t span, uint16_t frac)
{
    uint16_t hi = (uint16_t)(span >> 16), lo = (uint16_t)(span & 0xFFFFu);

    ROBOT_HALF(hi);
    ROBOT_HALF(lo);
    return (uint32_t)hi * frac + (((uint32_t)lo * frac + 0x8000u) >> 16);
}

/* The curve at mv, clamped to its ends; *outside: mv beyond the calibrated span. */
static int32_t curve_um(const sharp_cfg_t *cfg, uint16_t mv, uint8_t *outside)
{
    const uint16_t *upper = cfg->cal_mv;
    uint8_t n = (uint8_t)(cfg->cal_n - 1u);             /* segments from upper on */
    uint16_t upper_mv, lower_mv;
    const int32_t *near_um;

    *outside = mv > ROBOT_ROM_U16(upper) || mv < ROBOT_ROM_U16(upper + n);
    if (mv >= ROBOT_ROM_U16(upper)) {
        return ROBOT_ROM_I32(cfg->cal_um);
    }
    if (mv <= ROBOT_ROM_U16(upper + n)) {
        return ROBOT_ROM_I32(cfg->cal_um + n);
    }
    while (n > 1u) {                                     /* bisection: upper[0] >= mv > upper[n] */
        const uint8_t half = (uint8_t)(n >> 1);

        if (mv > ROBOT_ROM_U16(upper + half)) {
            n = half;
        } else {
            upper += half;
            n = (uint8_t)(n - half);
        }
    }
    upper_mv = ROBOT_ROM_U16(upper);
    lower_mv = ROBOT_ROM_U16(upper + 1);
    near_um = cfg->cal_um + (upper - cfg->cal_mv);
    /* off = upper_mv - mv < seg = upper_mv - lower_mv: the fraction stays below 2^16 */
    return (int32_t)((uint32_t)ROBOT_ROM_I32(near_um)
                     + scale_q16((uint32_t)ROBOT_ROM_I32(near_um + 1) - (uint32_t)ROBOT_ROM_I32(near_um),
                                 fraction_q16((uint16_t)(upper_mv - mv), (uint16_t)(upper_mv - lower_mv))));
}

int32_t sharp_distance_um(const sharp_cfg_t *cfg, uint16_t mv)
{
    uint8_t outside;

    return curve_um(cfg, mv, &outside);
}

/* Put v into sorted[0 .. n-1] in the place of the value at index i, keeping the order: the
 * larger neighbours move down (or the smaller ones up) by one slot. */
static void sorted_put(uint16_t *sorted, uint8_t n, uint8_t i, uint16_t v)
{
    while (i + 1u < n && sorted[i + 1u] < v) {
        sorted[i] = sorted[i + 1u];
        i++;
    }
    while (i > 0 && sorted[i - 1u] > v) {
        sorted[i] = sorted[i - 1u];
        i--;
    }
    sorted[i] = v;
}

/* The new sample into the ring and the sorted copy: a full window replaces its oldest one. */
static void window_push(sharp_t *s, uint8_t n, uint16_t mv)
{
    uint8_t i = 0;

    if (s->count < n) {
        s->count++;
        i = (uint8_t)(s->count - 1u);        /* a new slot at the top */
    } else {
        while (i + 1u < n && s->sorted[i] != s->window[s->next]) {
            i++;                             /* the oldest sample's slot */
        }
    }
    sorted_put(s->sorted, s->count, i, mv);
    s->window[s->next] = mv;
    s->next = (uint8_t)(s->next + 1u >= n ? 0u : s->next + 1u);
}

uint8_t sharp_update(sharp_t *s, const sharp_cfg_t *cfg, uint16_t counts)
{
    /* the window length, held to the buffers whatever the configuration says */
    const uint8_t n = cfg->median == 0 ? 1u : cfg->median > SHARP_MEDIAN_MAX ? SHARP_MEDIAN_MAX : cfg->median;
    uint16_t median;
    uint8_t outside;
    int32_t d;

    /* round(counts vref / 2^bits) as (floor(counts vref / 2^(bits-1)) + 1) / 2 */
    window_push(s, n, (uint16_t)((((uint32_t)counts * cfg->vref_mv >> (cfg->adc_bits - 1u)) + 1u) >> 1));
    median = s->sorted[s->count >> 1];
    if (!(s->count & 1u)) {
        median = (uint16_t)(((uint32_t)s->sorted[(s->count >> 1) - 1u] + median) >> 1);
    }
    d = curve_um(cfg, median, &outside);
    if (d < cfg->min_um) {
        d = cfg->min_um;
        outside = 1;
    } else if (d > cfg->max_um) {
        d = cfg->max_um;
        outside = 1;
    }
    s->distance_um = d;
    s->out_of_range = outside;
    return outside;
}
