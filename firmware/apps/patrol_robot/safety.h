/*
 * The robot's faults (docs/robot.md, "Faults"): which conditions latch which
 * fault, after how many consecutive bad periods, and what the robot does then.
 * Every latched fault ends the run: a controlled stop (decelerate within the
 * acceleration limit, then the drivers off) or, with on_fault = "disable", the
 * drivers off at once.  A fault never clears until the next reset.
 */
#ifndef SAFETY_H
#define SAFETY_H

#include <stdint.h>

#define ROBOT_FAULT_IMU        0x0001u   /* the MPU6050 missing at boot or not answering */
#define ROBOT_FAULT_RANGE      0x0002u   /* the position rangefinder out of range or disconnected */
#define ROBOT_FAULT_LOST_STEPS 0x0004u   /* odometry and rangefinder disagree beyond the threshold */
#define ROBOT_FAULT_OBSTACLE   0x0008u   /* the obstacle rangefinder reads closer than its distance */
#define ROBOT_FAULT_WATCHDOG   0x0010u   /* the last reset was the watchdog's */
#define ROBOT_FAULT_SELFTEST   0x0020u   /* a device failed the boot self-test (with its own bit) */
#define ROBOT_FAULT_OVERFLOW   0x0040u   /* the controller's overflow count grew (reported, no stop) */
#define ROBOT_FAULT_DEADLINE   0x0080u   /* a period overran ts (reported, no stop) */
#define ROBOT_FAULT_RADIO      0x0100u   /* the NRF24L01 missing at boot (with ROBOT_FAULT_SELFTEST) */

#define ROBOT_FAULTS_THAT_STOP ((uint16_t)(ROBOT_FAULT_IMU | ROBOT_FAULT_RANGE | ROBOT_FAULT_LOST_STEPS | \
                                           ROBOT_FAULT_OBSTACLE | ROBOT_FAULT_WATCHDOG | ROBOT_FAULT_SELFTEST | \
                                           ROBOT_FAULT_RADIO))

/* The checks counted over consecutive periods, one counter each. */
enum { SAFETY_IMU, SAFETY_RANGE, SAFETY_LOST_STEPS, SAFETY_OBSTACLE, SAFETY_CHECKS };

typedef struct {
    uint16_t faults;                  /* latched ROBOT_FAULT_* bits */
    uint8_t bad[SAFETY_CHECKS];       /* consecutive bad periods of each check (saturating) */
    uint8_t limit;                    /* periods before a check latches its fault */
} safety_t;

void safety_init(safety_t *s, uint8_t fault_periods);
/* One period's outcome of a check: bad != 0 counts towards its fault, a good period resets the count. */
void safety_check(safety_t *s, uint8_t check, uint8_t bad);
/* Latch faults at once (the self-test, the reset cause, the reported-only bits). */
void safety_raise(safety_t *s, uint16_t faults);
/* 1 when a fault that ends the run is latched. */
uint8_t safety_must_stop(const safety_t *s);

#endif /* SAFETY_H */
