/*
 * The robot's body: the config's plant (state [position, velocity], input force) driven by the
 * motors, integrated with classical RK4 over fixed substeps between runs of the AVR.
 *
 * The force on the body is
 *     F = F_motors(x, t) + d(k) - m g sin(slope) - F_jam(v),
 * F_motors from vrobot_stepper.c, d(k) the scenario's disturbance of period k (held, like the
 * plant's own simulation), F_jam = jam_force tanh(v / VROBOT_JAM_SPEED) while a wheel jam is on.
 * The rotors are rigid with the wheels (theta = position / r), so their inertia is inertia of the
 * body: the two rotors' 2 J theta'' = (2 J / r^2) v' at the wheels' radius takes that much of F,
 *     x' = f(x, F - m_rot v', t),   m_rot = 2 J / r^2,
 * solved exactly for a control-affine plant (f = f0 + g u, every plant whose channel has
 * y'' = a + b u): v' = f_v(x, F, t) / (1 + g_v m_rot), with g = df/du from casadi.
 */
#ifndef VROBOT_BODY_H
#define VROBOT_BODY_H

#include <stddef.h>

#include "vrobot_faults.h"
#include "vrobot_params.h"
#include "vrobot_plant.h"
#include "vrobot_stepper.h"

#define VROBOT_JAM_SPEED 1e-3     /* m/s over which the jam's resistance builds up (a smoothed stop) */

typedef struct {
    double x[2];                  /* position (m), velocity (m/s) */
    double t;                     /* s */
    double acceleration;          /* m/s^2 at (x, t), for the IMU */
    double rotor_mass;            /* kg, m_rot */
    double gravity_force;         /* N, m g sin(slope) */
    double jam_force;             /* N */
    const double *disturbance;    /* d(k), N */
    size_t disturbance_n;
    double disturbance_ts;
    vrobot_stepper_t *motors;
    const vrobot_faults_t *faults;
    /* casadi's work arrays, sized by the generated _work functions */
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
    /* the substep's held inputs */
    double d_held;
    int jammed;
} vrobot_body_t;

/* 0, or -1 with a message in err (work arrays that cannot be had). */
int vrobot_body_init(vrobot_body_t *b, const vrobot_params_t *p, vrobot_stepper_t *motors,
                     const vrobot_faults_t *faults, const double *disturbance, size_t disturbance_n,
                     char *err, size_t err_len);
/* Advance by h seconds (one RK4 step; the motors' EN and step counts held). */
void vrobot_body_step(vrobot_body_t *b, double h);
void vrobot_body_free(vrobot_body_t *b);

#endif /* VROBOT_BODY_H */
