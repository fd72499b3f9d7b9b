/*
 * it3r_double.h - the double-precision runtime of the generated controller (double mode, the
 * numbers of the host's compiled simulation engine, codegen/engine.py): clamp, |x|, the
 * projected update, tanh.
 *
 * The operations are the float reference's (codegen/controller.py): the update is a plain sum
 * clamped to its box, like np.clip(theta + g zeta) (double needs no compensation: param_lo
 * stays 0), and tanh is libm's, like math.tanh, so the engine's closed loop follows the
 * reference's to rounding. it3gen copies the lines between the two marker comments into
 * <prefix>_controller.c with it3r_ / IT3R_ renamed to the prefix (codegen/c_runtime.py).
 */
#ifndef IT3R_DOUBLE_H
#define IT3R_DOUBLE_H

#include <stdint.h>

/* it3gen: begin runtime */
#include <math.h>

/* a function that only some designs call (the adaptive laws' update): no warning where unused */
#if defined(__GNUC__)
#define IT3R_MAYBE_UNUSED __attribute__((unused))
#else
#define IT3R_MAYBE_UNUSED
#endif

static double it3r_clampf(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static double it3r_absf(double v)
{
    return v < 0.0 ? -v : v;
}

/* value += delta, kept in [low, high] (lo, the compensation of the float mode, stays 0). */
IT3R_MAYBE_UNUSED static void it3r_acc_add(double *hi, double *lo, double delta, double low, double high)
{
    (void)lo;
    *hi = it3r_clampf(*hi + delta, low, high);
}

static double it3r_tanh(double x)
{
    return tanh(x);
}
/* it3gen: end runtime */

#endif /* IT3R_DOUBLE_H */
