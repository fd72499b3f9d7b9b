/* The stepper motors (vrobot_stepper.h). */
#include "vrobot_stepper.h"

#include <math.h>

#include <avr_ioport.h>

/* ATmega328P data-space addresses of the port registers. */
#define VROBOT_DDRB 0x24u
#define VROBOT_PORTB 0x25u
#define VROBOT_PORTD 0x2Bu
#define VROBOT_EN_BIT 0u          /* PB0 */

static double now(const avr_t *avr)
{
    return (double)avr->cycle / (double)avr->frequency;
}

/* A STEP pin changed: a rising edge is a microstep in the direction of DIR. */
static void step_pin_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_motor_t *m = (vrobot_motor_t *)param;
    const uint8_t level = (uint8_t)(value & 1u);
    (void)irq;
    if (level && !m->step_level) {
        const avr_t *avr = m->owner->avr;
        /* DIR's level is its PORT bit: driven when an output, the pull-up's when an input. */
        const uint8_t dir_level = (uint8_t)((avr->data[VROBOT_PORTD] >> m->dir_bit) & 1u);
        const int8_t dir = dir_level == m->dir_forward ? 1 : -1;
        const double t = now(avr);
        m->step_interval = dir == m->last_dir ? t - m->last_step_time : INFINITY;
        m->last_step_time = t;
        m->last_dir = dir;
        m->microsteps += dir;
    }
    m->step_level = level;
}

void vrobot_stepper_attach(vrobot_stepper_t *s, avr_t *avr, const vrobot_params_t *p, double position0)
{
    static const uint8_t step_bits[VROBOT_MOTORS] = {2u, 3u};
    static const uint8_t dir_bits[VROBOT_MOTORS] = {5u, 6u};
    static const uint8_t dir_forward[VROBOT_MOTORS] = {1u, 0u};
    s->avr = avr;
    s->microstep_angle = 2.0 * VROBOT_PI / ((double)p->steps_per_rev * (double)p->microsteps);
    s->microsteps_per_cycle = 4u * p->microsteps;
    s->pole_pairs = (double)p->steps_per_rev / 4.0;
    s->holding_torque = p->holding_torque;
    s->pull_out_speed = p->pull_out_speed;
    s->damping = p->motor_damping;
    s->wheel_radius = p->wheel_radius;
    s->theta0 = position0 / p->wheel_radius;
    s->enabled = 0;
    for (unsigned i = 0; i < VROBOT_MOTORS; i++) {
        vrobot_motor_t *m = &s->motor[i];
        m->owner = s;
        m->step_bit = step_bits[i];
        m->dir_bit = dir_bits[i];
        m->dir_forward = dir_forward[i];
        m->step_level = 0;
        m->microsteps = 0;
        m->last_dir = 0;
        m->last_step_time = 0.0;
        m->step_interval = INFINITY;
        m->slip_cycles = 0;
        m->lost_cycles = 0;
        m->lost_microsteps = 0;
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), m->step_bit), step_pin_changed, m);
    }
}

void vrobot_stepper_sample(vrobot_stepper_t *s)
{
    const uint8_t ddr = s->avr->data[VROBOT_DDRB], port = s->avr->data[VROBOT_PORTB];
    s->enabled = ((ddr >> VROBOT_EN_BIT) & 1u) && !((port >> VROBOT_EN_BIT) & 1u);
}

/* The commanded angle's speed (rad/s) at time t. */
static double commanded_speed(const vrobot_stepper_t *s, const vrobot_motor_t *m, double t)
{
    if (!isfinite(m->step_interval))
        return 0.0;
    const double since = t - m->last_step_time;
    return (double)m->last_dir * s->microstep_angle / fmax(m->step_interval, since);
}

static double load_angle(const vrobot_stepper_t *s, const vrobot_motor_t *m, double theta)
{
    const double theta_cmd = s->theta0 + (double)m->microsteps * s->microstep_angle;
    return s->pole_pairs * (theta_cmd - theta) - 2.0 * VROBOT_PI * (double)m->slip_cycles;
}

double vrobot_stepper_force(const vrobot_stepper_t *s, double position, double velocity, double t)
{
    if (!s->enabled)
        return 0.0;
    const double theta = position / s->wheel_radius, omega = velocity / s->wheel_radius;
    const double hold = s->holding_torque / (1.0 + fabs(omega) / s->pull_out_speed);
    double torque = 0.0;
    for (unsigned i = 0; i < VROBOT_MOTORS; i++) {
        const vrobot_motor_t *m = &s->motor[i];
        const double lag = s->damping * (omega - commanded_speed(s, m, t)) / hold;
        torque += hold * sin(load_angle(s, m, theta) - lag);
    }
    return torque / s->wheel_radius;
}

double vrobot_stepper_max_force(const vrobot_stepper_t *s)
{
    return (double)VROBOT_MOTORS * s->holding_torque / s->wheel_radius;
}

void vrobot_stepper_account(vrobot_stepper_t *s, double position)
{
    const double theta = position / s->wheel_radius;
    for (unsigned i = 0; i < VROBOT_MOTORS; i++) {
        vrobot_motor_t *m = &s->motor[i];
        double phi = load_angle(s, m, theta);
        while (phi > VROBOT_PI || phi <= -VROBOT_PI) {
            const int32_t slip = phi > VROBOT_PI ? 1 : -1;
            m->slip_cycles += slip;
            phi -= 2.0 * VROBOT_PI * (double)slip;
            if (s->enabled) {
                m->lost_cycles += slip;
                m->lost_microsteps += s->microsteps_per_cycle;
            }
        }
    }
}

double vrobot_stepper_commanded_position(const vrobot_stepper_t *s)
{
    double sum = 0.0;
    for (unsigned i = 0; i < VROBOT_MOTORS; i++)
        sum += (double)s->motor[i].microsteps;
    return (s->theta0 + sum / (double)VROBOT_MOTORS * s->microstep_angle) * s->wheel_radius;
}

uint32_t vrobot_stepper_lost(const vrobot_stepper_t *s)
{
    uint32_t lost = 0;
    for (unsigned i = 0; i < VROBOT_MOTORS; i++)
        lost += s->motor[i].lost_microsteps;
    return lost;
}

int64_t vrobot_stepper_slip(const vrobot_stepper_t *s, unsigned i)
{
    return (int64_t)s->motor[i].lost_cycles * (int64_t)s->microsteps_per_cycle;
}
