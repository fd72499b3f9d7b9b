/*
 * The virtual robot's numbers, read from the params file that codegen/virtual_robot.py writes.
 *
 * The file is text, one entry a line: a name and its value(s) separated by blanks, e.g.
 * "wheel_radius 0.035" or "calibration_volts 2.8 1.6 0.9".  Every name below must be given
 * exactly once; an unknown name is an error.  SI units throughout (angles in radians).
 */
#ifndef VROBOT_PARAMS_H
#define VROBOT_PARAMS_H

#include <stddef.h>
#include <stdint.h>

#define VROBOT_CAL_MAX 64u        /* points of the rangefinder's calibration curve, at most */
#define VROBOT_PI 3.14159265358979323846
#define VROBOT_G 9.80665          /* m/s^2, standard gravity */

typedef struct {
    double substep;               /* s, the physics step between runs of the AVR */
    double disturbance_ts;        /* s, the period of the disturbance rows d(k) */
    double wheel_radius;          /* m */
    uint32_t steps_per_rev;       /* full steps per rotor revolution (200 for 1.8 degree) */
    uint32_t microsteps;          /* microsteps per full step (the driver's setting) */
    double mass;                  /* kg, for the slope's gravity force m g sin(slope) */
    double holding_torque;        /* N m per motor at standstill */
    double rotor_inertia;         /* kg m^2 per motor */
    double pull_out_speed;        /* rad/s of the rotor at which the torque has halved */
    double motor_damping;         /* N m s/rad per motor, of the rotor's motion relative to the commanded one */
    double slope;                 /* rad, the floor's incline (+: the robot drives uphill going forward) */
    double wall_distance;         /* m, from the position rangefinder to the wall at position 0 */
    uint32_t calibration_n;       /* points of the rangefinder curve, by increasing distance */
    double calibration_volts[VROBOT_CAL_MAX];
    double calibration_metres[VROBOT_CAL_MAX];
    double range_noise;           /* V, std of the rangefinders' output noise */
    double imu_accel_noise;       /* m/s^2, std per sample and axis */
    double imu_accel_bias;        /* m/s^2, on the x (forward) axis */
    double imu_gyro_noise;        /* rad/s, std per sample and axis */
    uint64_t seed;                /* of every noise stream */
    double initial_position;      /* m, the plant's initial state */
    double initial_velocity;      /* m/s */
} vrobot_params_t;

/* Read path into *p: 0, or -1 with a one-line message in err. */
int vrobot_params_read(const char *path, vrobot_params_t *p, char *err, size_t err_len);

#endif /* VROBOT_PARAMS_H */
