/*
 * The drive profile (stepper_profile.h): force u -> acceleration -> step rate -> timer interval.
 *
 * Formats and rounding, one period:
 *   accel_q8 = u * accel_per_u / 2^(u_frac + 8)               microsteps/s^2, Q8: the exact product
 *              truncated towards zero (the same for both signs), clamped to +-max_accel
 *   ts_q32   = ts_us * 4295                                   the period in seconds, Q32, 7.6 ppm long
 *   rate_q16 += round(accel_q8 * ts_q32 / 2^24)               half up; clamped to +-max_rate
 *   accel    = round(accel_q8 / 2^8)                          the reported integer, half up
 *   interval = round(tick_hz * 2^8 / floor(|rate_q16| / 2^8)) ticks; 0 below 1 microstep/s
 * So each period's rate step is the exact accel * ts within half a Q16 LSB of rounding, 256 ts
 * LSB of the accel's truncation (2^-8 microstep/s^2) and 7.6 ppm of ts; the interval is within
 * half a tick of tick_hz over a rate at most 1/256 microstep/s below |rate|.
 *
 * Ranges without overflow (the 64-bit products are exact inside them):
 *   u any int32 with 0 <= u_frac <= 55 (e.g. +-2^31 at u_frac 26 = +-32 N); accel_per_u any uint32;
 *   max_accel < 2^23 and max_accel * ts < 2^14 microsteps/s (e.g. 2^20 up to ts = 15 ms), so a
 *   period's rate step stays below 2^30 in Q16; max_rate <= 32767 (rate_q16 is Q16.16 in an
 *   int32); ts_us <= 100000; tick_hz <= 16000000 (tick_hz * 2^8 plus half a divisor < 2^32).
 *
 * AVR cost (avr-gcc -Os, ATmega328P, measured in simavr by tests/test_robot_drivers.py): update
 * ~1,150 cycles (two 32x32 -> 64 products), brake ~470, interval ~710 (one 32-bit division).
 */
#include "stepper_profile.h"
#include "robot_fixed.h"

#define RATE_ONE_Q16 65536          /* 1 microstep/s in Q16.16 */

/* round(a * b / 2^24), half up */
static int64_t mul_shift24(int32_t a, int32_t b)
{
    return ((int64_t)a * b + ((int64_t)1 << 23)) >> 24;
}

void stepper_profile_init(stepper_profile_t *p)
{
    p->rate_q16 = 0;
    p->accel = 0;
    p->saturated = 0;
}

void stepper_profile_update(stepper_profile_t *p, const stepper_profile_cfg_t *cfg, int32_t u)
{
    const int32_t accel_max_q8 = (int32_t)(cfg->max_accel << 8);
    const int32_t rate_max_q16 = (int32_t)(cfg->max_rate << 16);
    /* |u| accel_per_u as an unsigned 32x32 -> 64 product (the cheap one on the AVR), so the
     * acceleration is truncated towards zero, the same for both signs */
    const uint32_t u_abs = u < 0 ? 0u - (uint32_t)u : (uint32_t)u;
    const uint64_t accel_abs_q8 = ((uint64_t)u_abs * cfg->accel_per_u) >> (cfg->u_frac + 8);
    const uint8_t saturated_accel = accel_abs_q8 > (uint32_t)accel_max_q8;
    const int32_t accel_abs = saturated_accel ? accel_max_q8 : (int32_t)accel_abs_q8;
    const int32_t accel_q8 = u < 0 ? -accel_abs : accel_abs;
    int32_t delta_q16, rate_q16 = p->rate_q16;
    uint8_t saturated = saturated_accel;

    /* |delta| < 2^30 and |rate| <= max: the comparisons below cannot overflow */
    delta_q16 = (int32_t)mul_shift24(accel_q8, robot_ts_seconds_q32(cfg->ts_us));
    if (delta_q16 > 0 && rate_q16 > rate_max_q16 - delta_q16) {
        rate_q16 = rate_max_q16;
        saturated = 1;
    } else if (delta_q16 < 0 && rate_q16 < -rate_max_q16 - delta_q16) {
        rate_q16 = -rate_max_q16;
        saturated = 1;
    } else {
        rate_q16 += delta_q16;
    }
    p->rate_q16 = rate_q16;
    p->accel = (accel_q8 + 128) >> 8;
    p->saturated = saturated;
}

uint8_t stepper_profile_brake(stepper_profile_t *p, const stepper_profile_cfg_t *cfg)
{
    /* the most the rate may change in one period: max_accel * ts, Q16 */
    const int32_t step_q16 = (int32_t)mul_shift24((int32_t)(cfg->max_accel << 8), robot_ts_seconds_q32(cfg->ts_us));

    if (p->rate_q16 == 0) {
        p->accel = 0;
        p->saturated = 0;
        return 1;
    }
    /* decelerating at the limit (reported as such also on the last, shorter period) */
    p->saturated = 1;
    if (p->rate_q16 > 0) {
        p->accel = -(int32_t)cfg->max_accel;
        p->rate_q16 = p->rate_q16 > step_q16 ? p->rate_q16 - step_q16 : 0;
    } else {
        p->accel = (int32_t)cfg->max_accel;
        p->rate_q16 = p->rate_q16 < -step_q16 ? p->rate_q16 + step_q16 : 0;
    }
    return p->rate_q16 == 0;
}

uint32_t stepper_profile_interval(const stepper_profile_t *p, const stepper_profile_cfg_t *cfg, uint8_t *reverse)
{
    /* |rate| as unsigned: well defined for every int32 */
    const uint32_t speed_q16 = p->rate_q16 < 0 ? 0u - (uint32_t)p->rate_q16 : (uint32_t)p->rate_q16;
    uint32_t speed_q8;

    *reverse = p->rate_q16 < 0;
    if (speed_q16 < RATE_ONE_Q16) {
        return 0;
    }
    speed_q8 = speed_q16 >> 8;
    return ((cfg->tick_hz << 8) + (speed_q8 >> 1)) / speed_q8;
}
