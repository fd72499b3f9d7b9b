/*
 * The reference on board: r, r', .., r^(n) of period k in the controller's Q formats.
 * A spline table in flash (the chaotic path of (49): too long to store as samples, too costly to
 * solve on the MCU), or a sine, a step through the prefilter or a constant computed here.
 * The kind and its constants come from robot_config.h (generated: codegen/robot.py).
 */
#ifndef REFERENCE_H
#define REFERENCE_H

#include <stdint.h>

#include "robot_config.h"         /* ROBOT_REF_N (= order + 1), the kind and its table */

/* r^(j)(k ts) for j = 0 .. ROBOT_REF_N - 1, each at the fractional bits ROBOT_REF_FRAC_j of the
 * controller's input (saturated).  After the reference's end (ROBOT_REF_END_PERIODS) r holds its
 * last value and the derivatives are 0. */
void reference_eval(uint32_t k, int32_t r[ROBOT_REF_N]);

#endif /* REFERENCE_H */
