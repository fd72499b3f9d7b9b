/*
 * The robot's status and its telemetry frame (docs/protocol.md, "TELEM").
 *
 * robot_status is what one period leaves behind: telemetry sends it, and the
 * virtual robot reads it from RAM for its trace (the layout below is fixed:
 * little-endian, 32 bytes, `period` written last in each period).
 */
#ifndef TELEMETRY_H
#define TELEMETRY_H

#include <stdint.h>

#define ROBOT_STATE_BOOT     0u
#define ROBOT_STATE_RUNNING  1u
#define ROBOT_STATE_STOPPING 2u   /* the controlled stop: braking within the acceleration limit */
#define ROBOT_STATE_STOPPED  3u   /* after a fault: drivers disabled */
#define ROBOT_STATE_DONE     4u   /* the reference ended: stopped normally, drivers disabled */
#define ROBOT_STATE_READY    5u   /* [radio] start = "command": self-test passed, holding, waiting for START */

typedef struct {
    uint32_t period;          /* periods since the start of the run */
    int32_t r_um;             /* the reference r, micrometres */
    int32_t y_um;             /* the measured y the controller was given, micrometres */
    int32_t u_mN;             /* the controller's force, millinewtons */
    int32_t rate;             /* commanded step rate, microsteps/s (+ forwards) */
    uint32_t work_cycles_max; /* the longest period's work so far, hal_cycles */
    uint16_t faults;          /* ROBOT_FAULT_* (safety.h) */
    uint16_t misses;          /* periods that overran ts */
    uint8_t state;            /* ROBOT_STATE_* */
    uint8_t pad;
    uint16_t telemetry_sent;  /* TELEM payloads the radio took (radio_link.h; 0 without [radio]) */
} robot_status_t;

/* What a TELEM frame carries beside the status. */
typedef struct {
    int32_t odometry_um;      /* y from the step count alone */
    int32_t range_um;         /* the position rangefinder's filtered distance */
    int16_t accel_x;          /* the IMU's raw longitudinal acceleration */
    uint16_t dropped;         /* telemetry frames dropped for want of room in the UART queue */
} robot_extra_t;

#define TELEM_PAYLOAD_BYTES 42u

/* Queue one TELEM frame (the project's framing: COBS, CRC-16) on the UART; 0 when it does not fit
 * the queue now (nothing queued), 1 when queued. */
uint8_t telemetry_send(uint16_t seq, const robot_status_t *s, const robot_extra_t *x);

#endif /* TELEMETRY_H */
