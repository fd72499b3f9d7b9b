/*
 * The measured displacement y (measure.h) and its conversion to the controller's Q format.
 *
 * The fused filter, one period of ts: the alpha-beta form (that of the steady-state Kalman filter)
 * of a position driven by the measured acceleration, its gains placed by the complementary
 * filter's crossover w and damping zeta:
 *   a  = (accel[axis] - bias) * accel_um_per_lsb_q8 / 2^8         um/s^2, rounded
 *   p += ts (v + a ts / 2);  v += a ts                             prediction, exact for a constant a
 *   e  = y_range - p
 *   p += k1 e;               v += k2 e                             correction
 * with k1 = k1_q16 / 2^16 = 2 zeta w ts (dimensionless) and k2 = k2_q16 / 2^16 = w^2 ts (1/s:
 * um/s of velocity per um of error; the alpha-beta filter's beta is k2 ts = w^2 ts^2), so
 * 2 zeta w ts < 1 and w^2 ts < 1 (w < 22 rad/s at 2 ms).  Below w the estimate follows the
 * rangefinder, above it the doubly integrated acceleration; a constant acceleration bias b
 * leaves a position offset (1 - k1) b / w^2.  The first call sets p = y_range, v = 0.
 * Fixed point: p in um Q8, v in um/s Q8, ts as seconds Q32 (ts_us * 4295: 7.6 ppm long, less
 * than the clock crystal's tolerance); each product rounded half up.
 * Bounds that keep every sum inside 32 bits, far beyond a patrol robot: |y_range| and |p| held
 * to 4.2 m, |v| to 4.2 m/s, |a| to 2^28 um/s^2 (27 g), |e| to 2.1 m in the correction.
 *
 * Ranges: |wall_um|, |range_um| < 2^30; |accel - bias| <= 2^16 with |accel_um_per_lsb_q8| < 2^22;
 * um_per_step_q16 < 2^31; ts_us <= 15000 (fused), <= 100000 otherwise; 0 <= frac <= 31.
 * Saturated results are +-INT32_MAX.
 *
 * AVR cost (avr-gcc -Os, measured in simavr by tests/test_robot_drivers.py): measure_update
 * ~1,450 cycles fused (two 32x32 -> 64 products), ~470 odometry, ~150 range; measure_um_to_q ~590.
 */
#include "measure.h"
#include "robot_fixed.h"


#define UM_TO_M_Q50 1125899907      /* round(2^50 / 10^6): metres per micrometre, Q50 */

#define Q8_MAX   ((int32_t)1 << 30)            /* the Q8 state's bound: +-4.2 m, +-4.2 m/s */
#define Y_MAX_UM (((int32_t)1 << 22) - 1)      /* y_range held to +-4.2 m */
#define E_MAX    ((int32_t)1 << 29)            /* the innovation's bound, um Q8: +-2.1 m */
#define A_MAX_UM (((int32_t)1 << 28) - 1)      /* the acceleration's bound, um/s^2: +-27 g */

static int32_t clamp32(int32_t x, int32_t bound)
{
    return x > bound ? bound : x < -bound ? -bound : x;
}

/* Saturation of a 64-bit result to +-INT32_MAX. */
static int32_t sat32(int64_t x)
{
    return x > INT32_MAX ? INT32_MAX : x < -INT32_MAX ? -INT32_MAX : (int32_t)x;
}

/* round(a * b / 2^shift), half up */
static int64_t mul_round(int32_t a, int32_t b, uint8_t shift)
{
    return ((int64_t)a * b + ((int64_t)1 << (shift - 1u))) >> shift;
}

/* round(x * k / 2^16) from two unsigned 16x16 -> 32 bit products: x read unsigned is
 * hi 2^16 + lo, which is x + 2^32 for a negative x, so k 2^16 comes off then (libgcc's signed
 * 16x16 routines are avoided, as in the controller's runtime: docs/fixed-point.md, "Products"). */
static int32_t scale_q16(int32_t x, uint16_t k)
{
    uint16_t hi = (uint16_t)((uint32_t)x >> 16), lo = (uint16_t)((uint32_t)x & 0xFFFFu);
    uint32_t r;

    ROBOT_HALF(hi);
    ROBOT_HALF(lo);
    r = (uint32_t)hi * k + (((uint32_t)lo * k + 0x8000u) >> 16);
    return (int32_t)(x < 0 ? r - ((uint32_t)k << 16) : r);
}

void measure_init(measure_t *m, int32_t accel_bias)
{
    m->pos_q8 = 0;
    m->vel_q8 = 0;
    m->accel_bias = accel_bias;
    m->started = 0;
}

int32_t measure_range_y(const measure_cfg_t *cfg, int32_t range_um)
{
    return cfg->wall_um - range_um;
}

int32_t measure_odometry_y(const measure_cfg_t *cfg, int32_t steps)
{
    return sat32(mul_round(steps, (int32_t)cfg->um_per_step_q16, 16));
}

int32_t measure_um_to_q(int32_t um, int8_t frac)
{
    /* um * 2^frac / 10^6 = um * UM_TO_M_Q50 / 2^(50 - frac); the constant's error (1.4e-10
     * relative) moves the result by under 0.3 LSB (0.003 LSB below 2^24), so it is the correctly
     * rounded value except within that distance of a tie. */
    return sat32(mul_round(um, UM_TO_M_Q50, (uint8_t)(50 - frac)));
}

/* round(d * q8 / 2^8) exactly, in 32-bit products: q8 = hi * 2^8 + lo with 0 <= lo < 2^8
 * (|d| <= 2^16, |q8| < 2^22). */
static int32_t accel_um(int32_t d, int32_t q8)
{
    return d * (q8 >> 8) + ((d * (q8 & 0xFF) + 128) >> 8);
}

static int32_t fused_y(measure_t *m, const measure_cfg_t *cfg, int32_t y_range, const int16_t accel[3])
{
    const int32_t ts_q32 = robot_ts_seconds_q32(cfg->ts_us);
    const uint8_t axis = cfg->imu_axis < 3u ? cfg->imu_axis : 0u;
    const int32_t y_um = clamp32(y_range, Y_MAX_UM);
    const int32_t y_q8 = y_um * 256;
    int32_t a_um, dv_q8, e_q8;

    if (!m->started) {
        m->pos_q8 = y_q8;
        m->vel_q8 = 0;
        m->started = 1;
        return y_um;
    }
    /* prediction: |a| < 2^28 and ts <= 15 ms keep |dv| < 2^30, so v + dv fits */
    a_um = clamp32(accel_um((int32_t)accel[axis] - m->accel_bias, cfg->accel_um_per_lsb_q8), A_MAX_UM);
    dv_q8 = (int32_t)mul_round(a_um, ts_q32, 24);
    m->pos_q8 = clamp32(m->pos_q8 + (int32_t)mul_round(m->vel_q8 + (dv_q8 >> 1), ts_q32, 32), Q8_MAX - 1);
    m->vel_q8 = clamp32(m->vel_q8 + dv_q8, Q8_MAX);
    /* correction: |e| <= 2^29 keeps p + k1 e and v + k2 e inside 2^31 */
    e_q8 = clamp32(y_q8 - m->pos_q8, E_MAX);
    m->pos_q8 += scale_q16(e_q8, cfg->k1_q16);
    m->vel_q8 = clamp32(m->vel_q8 + scale_q16(e_q8, cfg->k2_q16), Q8_MAX);
    return (m->pos_q8 + 128) >> 8;      /* round(p / 2^8), half up */
}

int32_t measure_update(measure_t *m, const measure_cfg_t *cfg, int32_t range_um, int32_t steps,
                       const int16_t accel[3])
{
    switch (cfg->mode) {
    case MEASURE_ODOMETRY:
        return measure_odometry_y(cfg, steps);
    case MEASURE_FUSED:
        return fused_y(m, cfg, measure_range_y(cfg, range_um), accel);
    default:                    /* MEASURE_RANGE */
        return measure_range_y(cfg, range_um);
    }
}
