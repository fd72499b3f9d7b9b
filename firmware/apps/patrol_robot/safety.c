/* The robot's fault latch: consecutive-period counters per check (safety.h). */
#include "safety.h"

static const uint16_t k_fault_of_check[SAFETY_CHECKS] = {
    ROBOT_FAULT_IMU, ROBOT_FAULT_RANGE, ROBOT_FAULT_LOST_STEPS, ROBOT_FAULT_OBSTACLE,
};

void safety_init(safety_t *s, uint8_t fault_periods)
{
    uint8_t i;
    s->faults = 0u;
    for (i = 0; i < SAFETY_CHECKS; i++) s->bad[i] = 0u;
    s->limit = fault_periods != 0u ? fault_periods : 1u;
}

void safety_check(safety_t *s, uint8_t check, uint8_t bad)
{
    if (check >= SAFETY_CHECKS) return;
    if (!bad) {
        s->bad[check] = 0u;
        return;
    }
    if (s->bad[check] < 0xFFu) s->bad[check]++;
    if (s->bad[check] >= s->limit) s->faults = (uint16_t)(s->faults | k_fault_of_check[check]);
}

void safety_raise(safety_t *s, uint16_t faults)
{
    s->faults = (uint16_t)(s->faults | faults);
}

uint8_t safety_must_stop(const safety_t *s)
{
    return (s->faults & ROBOT_FAULTS_THAT_STOP) != 0u ? 1u : 0u;
}
