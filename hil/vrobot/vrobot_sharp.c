/* The rangefinders (vrobot_sharp.h). */
#include "vrobot_sharp.h"

#include <math.h>

#include <avr_adc.h>

double vrobot_sharp_volts(const vrobot_params_t *p, double distance)
{
    const double *v = p->calibration_volts, *d = p->calibration_metres;
    const uint32_t n = p->calibration_n;
    if (distance >= d[n - 1])
        return v[n - 1];
    if (distance >= d[0]) {
        uint32_t i = 1;
        while (distance > d[i])
            i++;
        return v[i - 1] + (v[i] - v[i - 1]) * (distance - d[i - 1]) / (d[i] - d[i - 1]);
    }
    const double peak_at = fmin(VROBOT_SHARP_PEAK_M, d[0]);
    const double slope = (v[1] - v[0]) / (d[1] - d[0]);          /* V/m, negative */
    const double peak = v[0] + slope * (peak_at - d[0]);
    if (distance >= peak_at)
        return v[0] + slope * (distance - d[0]);
    return distance > 0 ? peak * distance / peak_at : 0.0;
}

void vrobot_sharp_attach(vrobot_sharp_t *s, avr_t *avr, const vrobot_params_t *p, double range_lost_at,
                         double obstacle_at)
{
    s->adc_range = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    s->adc_obstacle = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1);
    s->p = p;
    s->wall_distance = p->wall_distance;
    s->noise_std = p->range_noise;
    s->range_lost_at = range_lost_at;
    s->obstacle_at = obstacle_at;
    s->obstacle_distance = fmax(VROBOT_SHARP_OBSTACLE_M, p->calibration_metres[0] + VROBOT_SHARP_OBSTACLE_INSIDE_M);
    vrobot_noise_init(&s->range_noise, p->seed, VROBOT_STREAM_RANGE);
    vrobot_noise_init(&s->obstacle_noise, p->seed, VROBOT_STREAM_OBSTACLE);
    s->range_volts = s->obstacle_volts = 0.0;
}

/* The millivolts given to simavr's ADC, which converts them as mV * 1023 / AREF: scaled by 1024/1023 so
 * that the count is the datasheet's Vin * 1024 / AREF (truncated), as on the part. */
static uint32_t millivolts(double volts)
{
    return (uint32_t)lround(fmin(fmax(volts, 0.0), VROBOT_SUPPLY_MV / 1000.0) * 1000.0 * 1024.0 / 1023.0);
}

void vrobot_sharp_update(vrobot_sharp_t *s, double position, double t)
{
    const double range_noise = s->noise_std * vrobot_noise_normal(&s->range_noise);
    const double obstacle_noise = s->noise_std * vrobot_noise_normal(&s->obstacle_noise);
    s->range_volts = t >= s->range_lost_at ? 0.0
                     : vrobot_sharp_volts(s->p, s->wall_distance - position) + range_noise;
    s->obstacle_volts = (t >= s->obstacle_at ? vrobot_sharp_volts(s->p, s->obstacle_distance) : VROBOT_SHARP_FAR_V)
                        + obstacle_noise;
    avr_raise_irq(s->adc_range, millivolts(s->range_volts));
    avr_raise_irq(s->adc_obstacle, millivolts(s->obstacle_volts));
}
