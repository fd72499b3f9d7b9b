/*
 * Sharp infrared rangefinder (GP2Y0A02 class, 20-150 cm) on an ADC input: the
 * calibration curve (millivolts -> distance, from the config), a median filter
 * over the last samples, and the out-of-range flag.
 */
#ifndef SHARP_H
#define SHARP_H

#include <stdint.h>

#define SHARP_MEDIAN_MAX 7u

typedef struct {
    const uint16_t *cal_mv;   /* calibration points, millivolts, strictly decreasing (ROM on the AVR) */
    const int32_t *cal_um;    /* the distance of each point, micrometres, increasing (ROM) */
    uint8_t cal_n;            /* points, >= 2 */
    int32_t min_um, max_um;   /* the valid window; outside it the reading is out of range */
    uint8_t median;           /* samples in the median, odd, 1..SHARP_MEDIAN_MAX (fixed after init) */
    uint8_t adc_bits;         /* ROBOT_ADC_BITS, 1..16 */
    uint16_t vref_mv;         /* ROBOT_ADC_VREF_MV */
} sharp_cfg_t;

typedef struct {
    uint16_t window[SHARP_MEDIAN_MAX];   /* the last samples, millivolts, in arrival order (a ring) */
    uint16_t sorted[SHARP_MEDIAN_MAX];   /* the same samples in increasing order */
    uint8_t count, next;      /* samples held (up to cfg->median), the ring's next slot */
    int32_t distance_um;      /* the filtered distance (clamped to the window when out of range) */
    uint8_t out_of_range;     /* the filtered reading is beyond the calibrated span or outside
                               * [min_um, max_um] (1 after init: no reading yet) */
} sharp_t;

void sharp_init(sharp_t *s);
/* One ADC sample: into the median window, then the curve on the median.  Returns out_of_range. */
uint8_t sharp_update(sharp_t *s, const sharp_cfg_t *cfg, uint16_t counts);
/* The curve alone: distance in micrometres of a voltage (clamped to the curve's ends). */
int32_t sharp_distance_um(const sharp_cfg_t *cfg, uint16_t mv);

#endif /* SHARP_H */
