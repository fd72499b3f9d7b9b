/*
 * The drive: the controller's force u becomes a wheel acceleration through the
 * nominal mass, then a velocity and a step rate, within the maximum rate and
 * acceleration (docs/robot.md, "From u to steps").  Integer arithmetic only;
 * velocities in microsteps/s as Q16.16.
 */
#ifndef STEPPER_PROFILE_H
#define STEPPER_PROFILE_H

#include <stdint.h>

typedef struct {
    uint32_t accel_per_u;     /* microsteps/s^2 per unit of u, Q16 (u in its Q format u_frac) */
    int8_t u_frac;            /* fractional bits of u, 0..55 */
    uint32_t max_rate;        /* microsteps/s, <= 32767 (rate_q16 is Q16.16) */
    uint32_t max_accel;       /* microsteps/s^2 (also the controlled stop's deceleration), < 2^23
                               * with max_accel * ts < 2^14 microsteps/s */
    uint32_t ts_us;           /* the control period, <= 100000 */
    uint32_t tick_hz;         /* the step timer's tick (ROBOT_STEP_TICK_HZ), <= 16 MHz */
} stepper_profile_cfg_t;

typedef struct {
    int32_t rate_q16;         /* commanded velocity, microsteps/s, Q16.16 */
    int32_t accel;            /* the last period's acceleration, microsteps/s^2 (after the limits) */
    uint8_t saturated;        /* the last update hit the rate or the acceleration limit */
} stepper_profile_t;

void stepper_profile_init(stepper_profile_t *p);
/* One period: acceleration u * accel_per_u clamped to +-max_accel, the rate integrated over ts and
 * clamped to +-max_rate. */
void stepper_profile_update(stepper_profile_t *p, const stepper_profile_cfg_t *cfg, int32_t u);
/* One period of the controlled stop: the rate brought towards zero by at most max_accel ts.
 * Returns 1 once the rate is zero. */
uint8_t stepper_profile_brake(stepper_profile_t *p, const stepper_profile_cfg_t *cfg);
/* The timer interval of the current rate (0: standing), and its direction in *reverse. */
uint32_t stepper_profile_interval(const stepper_profile_t *p, const stepper_profile_cfg_t *cfg, uint8_t *reverse);

#endif /* STEPPER_PROFILE_H */
