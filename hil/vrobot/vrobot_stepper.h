/*
 * The two stepper motors and their drivers (A4988-like, STEP/DIR/EN), seen from the AVR's pins.
 *
 * Pins (ATmega328P, a CNC-shield layout): left STEP PD2, DIR PD5 (high = forward); right STEP PD3,
 * DIR PD6 (mounted mirrored: low = forward); EN PB0 for both, active low with an external pull-up,
 * so the drivers are enabled only while PB0 is an output driven low.  Each rising STEP edge
 * advances that motor's commanded angle by one microstep in the direction DIR has at the edge
 * (the driver counts steps whatever EN, as an A4988's translator does).
 *
 * Torque of a motor on its rotor (theta = the rotor angle, omega its speed):
 *     T = T_hold(omega) sin(phi - b_m (omega - omega_cmd) / T_hold(omega))   while enabled, else 0,
 *     phi = N_r (theta_cmd - theta),  T_hold(omega) = holding_torque / (1 + |omega| / pull_out_speed),
 *     N_r = steps_per_rev / 4,
 * phi the load angle, omega_cmd the commanded angle's speed (a microstep over the time between the
 * last two steps, falling off as 1 / t once a step is late).  b_m (motor_damping) damps the rotor's
 * motion relative to the commanded one: for small load angles T = T_hold sin(phi) - b_m (omega -
 * omega_cmd), the damping of the load angle's oscillation (a microstepping driver's anti-resonance,
 * the motor's losses), without a drag at constant speed; applied inside the sine, as a lag of the
 * torque's angle, it stays within the holding torque and averages out while the rotor slips, so a
 * stalled motor stays stalled (a torque b_m (omega_cmd - omega) outside the sine would pull a
 * slipping rotor along like an induction motor, far beyond the pull-in rate).  When phi passes
 * +-pi the rotor falls into the next equilibrium, one electrical cycle (4 full steps) away: those
 * 4 * microsteps microsteps are lost (counted while enabled; a disabled motor has no equilibrium).
 *
 * The rotors turn rigidly with the wheels (theta = position / wheel_radius; the robot drives
 * straight): vrobot_body.c adds their inertia to the body.
 */
#ifndef VROBOT_STEPPER_H
#define VROBOT_STEPPER_H

#include <stdint.h>

#include <sim_avr.h>

#include "vrobot_params.h"

#define VROBOT_MOTORS 2u

struct vrobot_stepper;

typedef struct {
    struct vrobot_stepper *owner;
    uint8_t step_bit, dir_bit;    /* PORTD bits */
    uint8_t dir_forward;          /* the DIR level that drives the robot forward */
    uint8_t step_level;           /* the STEP pin's last level */
    int32_t microsteps;           /* pulses counted, + forward in robot terms */
    int8_t last_dir;              /* +1 / -1 of the last step, 0 before the first */
    double last_step_time;        /* s */
    double step_interval;         /* s between the last two steps in one direction (INFINITY: unknown) */
    int32_t slip_cycles;          /* electrical cycles the rotor fell behind its command (+) or ahead (-) */
    int32_t lost_cycles;          /* the same, counted only while enabled (lost steps), signed */
    uint32_t lost_microsteps;     /* microsteps lost while enabled, either way */
} vrobot_motor_t;

typedef struct vrobot_stepper {
    avr_t *avr;
    vrobot_motor_t motor[VROBOT_MOTORS];
    double microstep_angle;       /* rad of rotor a microstep */
    uint32_t microsteps_per_cycle; /* 4 full steps: an electrical cycle */
    double pole_pairs;            /* N_r */
    double holding_torque, pull_out_speed, damping, wheel_radius;
    double theta0;                /* rotor angle at microstep 0 (the initial position) */
    int enabled;                  /* EN asserted, sampled before each physics step */
} vrobot_stepper_t;

/* Connect to the AVR's port D pins; the commanded angle starts at the rotor's (position0). */
void vrobot_stepper_attach(vrobot_stepper_t *s, avr_t *avr, const vrobot_params_t *p, double position0);
/* Sample EN from the port registers (before a physics step). */
void vrobot_stepper_sample(vrobot_stepper_t *s);
/* The motors' force on the body (N, + forward) at this position, velocity and time. */
double vrobot_stepper_force(const vrobot_stepper_t *s, double position, double velocity, double t);
/* The drivers' largest force on the body at standstill: 2 holding_torque / wheel_radius (N). */
double vrobot_stepper_max_force(const vrobot_stepper_t *s);
/* After a physics step: count the electrical cycles the rotors slipped. */
void vrobot_stepper_account(vrobot_stepper_t *s, double position);
/* The position the steps command (m): the initial position plus the motors' mean microsteps. */
double vrobot_stepper_commanded_position(const vrobot_stepper_t *s);
uint32_t vrobot_stepper_lost(const vrobot_stepper_t *s);
/* Microsteps motor i lost while enabled, signed (+: its rotor fell behind the command). */
int64_t vrobot_stepper_slip(const vrobot_stepper_t *s, unsigned i);

#endif /* VROBOT_STEPPER_H */
