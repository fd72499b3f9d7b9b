/*
 * The two Sharp GP2Y0A02 rangefinders on the ADC (simavr's ADC inputs, in millivolts; the AVR
 * must convert against AVCC = 5 V: REFS0).
 *
 * ADC0, the position rangefinder facing the wall ahead: the distance wall_distance - position
 * through the config's calibration curve (linear between its points), plus gaussian noise
 * (range_noise V, a new draw each physics step).  Beyond the curve the GP2Y0A02's own shape:
 * farther than its far end the output flattens at the far end's voltage; nearer than its near
 * end it goes on rising along the first segment down to VROBOT_SHARP_PEAK_M (or the near end if
 * that is nearer), then falls linearly to 0 V at 0 m (a too-near object reads like a far one).
 * The range fault disconnects it: 0 V.
 * ADC1, the obstacle rangefinder: nothing in view (VROBOT_SHARP_FAR_V) until the obstacle fault
 * puts an object VROBOT_SHARP_OBSTACLE_M ahead (at least the curve's near end, so it reads on
 * the curve), plus the same noise.
 */
#ifndef VROBOT_SHARP_H
#define VROBOT_SHARP_H

#include <sim_avr.h>
#include <sim_irq.h>

#include "vrobot_noise.h"
#include "vrobot_params.h"

#define VROBOT_SHARP_PEAK_M 0.15      /* m, the GP2Y0A02's output peaks here */
#define VROBOT_SHARP_FAR_V 0.4        /* V, its output with nothing in range */
#define VROBOT_SHARP_OBSTACLE_M 0.10  /* m, the obstacle fault's object ... */
#define VROBOT_SHARP_OBSTACLE_INSIDE_M 0.02   /* ... at least this far inside the curve's near end (its noise) */
#define VROBOT_SUPPLY_MV 5000u        /* VCC = AVCC = AREF */

typedef struct {
    avr_irq_t *adc_range, *adc_obstacle;
    const vrobot_params_t *p;
    double wall_distance, noise_std;
    double range_lost_at, obstacle_at;    /* s, the faults (INFINITY: none) */
    double obstacle_distance;             /* m */
    vrobot_noise_t range_noise, obstacle_noise;
    double range_volts, obstacle_volts;   /* the last outputs, V */
} vrobot_sharp_t;

void vrobot_sharp_attach(vrobot_sharp_t *s, avr_t *avr, const vrobot_params_t *p, double range_lost_at,
                         double obstacle_at);
/* The noiseless output (V) at this distance (m). */
double vrobot_sharp_volts(const vrobot_params_t *p, double distance);
/* New outputs on ADC0 and ADC1 for this position (m) at time t (s). */
void vrobot_sharp_update(vrobot_sharp_t *s, double position, double t);

#endif /* VROBOT_SHARP_H */
