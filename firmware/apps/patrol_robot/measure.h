/*
 * The measured displacement y (docs/robot.md, "What y is"):
 *   MEASURE_RANGE     the rangefinder against the wall: y = wall - distance;
 *   MEASURE_ODOMETRY  the step count: y = microsteps * metres per microstep;
 *   MEASURE_FUSED     a complementary filter: the IMU's longitudinal acceleration integrated twice,
 *                     pulled towards the rangefinder's y below the crossover frequency.
 * Positions in micrometres, the filter state in Q8 micrometres.
 */
#ifndef MEASURE_H
#define MEASURE_H

#include <stdint.h>

#define MEASURE_RANGE    0u
#define MEASURE_ODOMETRY 1u
#define MEASURE_FUSED    2u

typedef struct {
    uint8_t mode;             /* MEASURE_* */
    int32_t wall_um;          /* rangefinder to wall at y = 0 */
    uint32_t um_per_step_q16; /* micrometres per microstep, Q16 */
    int32_t accel_um_per_lsb_q8;  /* IMU: micrometres/s^2 per count along the drive axis, signed, Q8 */
    uint8_t imu_axis;         /* 0 x, 1 y, 2 z: the drive axis */
    uint16_t k1_q16, k2_q16;  /* complementary filter gains per period, Q16 (measure.c): position
                               * k1 = 2 zeta w ts, velocity k2 = w^2 ts in 1/s (w the crossover) */
    uint32_t ts_us;           /* the control period (<= 15000 in the fused mode) */
} measure_cfg_t;

typedef struct {
    int32_t pos_q8;           /* fused: position estimate, micrometres Q8 (held to +-4.2 m) */
    int32_t vel_q8;           /* fused: velocity estimate, micrometres/s Q8 (held to +-4.2 m/s) */
    int32_t accel_bias;       /* IMU counts at rest, averaged at boot */
    uint8_t started;
} measure_t;

void measure_init(measure_t *m, int32_t accel_bias);
/* y in micrometres from this period's readings (range_um: the filtered rangefinder distance; steps:
 * the odometry microsteps; accel: the raw IMU sample along all axes). */
int32_t measure_update(measure_t *m, const measure_cfg_t *cfg, int32_t range_um, int32_t steps,
                       const int16_t accel[3]);
/* y of the range and of the odometry alone (the lost-steps check compares them). */
int32_t measure_range_y(const measure_cfg_t *cfg, int32_t range_um);
int32_t measure_odometry_y(const measure_cfg_t *cfg, int32_t steps);
/* Micrometres to the controller's Q format (frac fractional bits of metres, 0..31): round(um 2^frac
 * / 10^6), saturated to +-INT32_MAX. */
int32_t measure_um_to_q(int32_t um, int8_t frac);

#endif /* MEASURE_H */
