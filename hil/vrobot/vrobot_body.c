/* The body (vrobot_body.h). */
#include "vrobot_body.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#define MOTOR_COUNT_FOR_INERTIA 2.0   /* both rotors turn with the body */

int vrobot_body_init(vrobot_body_t *b, const vrobot_params_t *p, vrobot_stepper_t *motors,
                     const vrobot_faults_t *faults, const double *disturbance, size_t disturbance_n,
                     char *err, size_t err_len)
{
    casadi_int sizes[2][4];
    vrobot_plant_rhs_work(&sizes[0][0], &sizes[0][1], &sizes[0][2], &sizes[0][3]);
    vrobot_plant_input_gain_work(&sizes[1][0], &sizes[1][1], &sizes[1][2], &sizes[1][3]);
    casadi_int most[4] = {3, 1, 1, 1};
    for (int f = 0; f < 2; f++)
        for (int k = 0; k < 4; k++)
            if (sizes[f][k] > most[k])
                most[k] = sizes[f][k];
    b->arg = calloc((size_t)most[0], sizeof *b->arg);
    b->res = calloc((size_t)most[1], sizeof *b->res);
    b->iw = calloc((size_t)most[2], sizeof *b->iw);
    b->w = calloc((size_t)most[3], sizeof *b->w);
    if (!b->arg || !b->res || !b->iw || !b->w) {
        snprintf(err, err_len, "out of memory for the plant's work arrays");
        return -1;
    }
    b->x[0] = p->initial_position;
    b->x[1] = p->initial_velocity;
    b->t = 0.0;
    b->acceleration = 0.0;
    b->rotor_mass = MOTOR_COUNT_FOR_INERTIA * p->rotor_inertia / (p->wheel_radius * p->wheel_radius);
    b->gravity_force = p->mass * VROBOT_G * sin(p->slope);
    b->motors = motors;
    b->jam_force = VROBOT_JAM_FORCE_FACTOR * vrobot_stepper_max_force(motors);
    b->faults = faults;
    b->disturbance = disturbance;
    b->disturbance_n = disturbance_n;
    b->disturbance_ts = p->disturbance_ts;
    b->d_held = 0.0;
    b->jammed = 0;
    return 0;
}

void vrobot_body_free(vrobot_body_t *b)
{
    free(b->arg);
    free(b->res);
    free(b->iw);
    free(b->w);
}

/* f(x, u, t) and df/du there, from the generated plant. */
static void plant(vrobot_body_t *b, const double x[2], double u, double t, double rhs[2], double gain[2])
{
    b->arg[0] = x;
    b->arg[1] = &u;
    b->arg[2] = &t;
    b->res[0] = rhs;
    vrobot_plant_rhs(b->arg, b->res, b->iw, b->w, 0);
    b->res[0] = gain;
    vrobot_plant_input_gain(b->arg, b->res, b->iw, b->w, 0);
}

static void derivative(vrobot_body_t *b, const double x[2], double t, double xdot[2])
{
    double force = vrobot_stepper_force(b->motors, x[0], x[1], t) + b->d_held - b->gravity_force;
    if (b->jammed)
        force -= b->jam_force * tanh(x[1] / VROBOT_JAM_SPEED);
    double rhs[2], gain[2];
    plant(b, x, force, t, rhs, gain);
    const double accel = rhs[1] / (1.0 + gain[1] * b->rotor_mass);
    xdot[0] = rhs[0] - gain[0] * b->rotor_mass * accel;
    xdot[1] = accel;
}

void vrobot_body_step(vrobot_body_t *b, double h)
{
    const double k_real = floor((b->t + 0.5 * h) / b->disturbance_ts);
    const size_t k = k_real < 0 ? 0 : (size_t)k_real;
    b->d_held = k < b->disturbance_n ? b->disturbance[k] : 0.0;
    b->jammed = vrobot_faults_jammed(b->faults, b->t);

    double k1[2], k2[2], k3[2], k4[2], xs[2];
    derivative(b, b->x, b->t, k1);
    for (int i = 0; i < 2; i++)
        xs[i] = b->x[i] + 0.5 * h * k1[i];
    derivative(b, xs, b->t + 0.5 * h, k2);
    for (int i = 0; i < 2; i++)
        xs[i] = b->x[i] + 0.5 * h * k2[i];
    derivative(b, xs, b->t + 0.5 * h, k3);
    for (int i = 0; i < 2; i++)
        xs[i] = b->x[i] + h * k3[i];
    derivative(b, xs, b->t + h, k4);
    for (int i = 0; i < 2; i++)
        b->x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    b->t += h;
    double xdot[2];
    derivative(b, b->x, b->t, xdot);
    b->acceleration = xdot[1];
}
