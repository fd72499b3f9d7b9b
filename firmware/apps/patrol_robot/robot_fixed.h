/* Integer helpers the robot's drivers share. */
#ifndef ROBOT_FIXED_H
#define ROBOT_FIXED_H

#include <stdint.h>

/* Keeps a 16-bit half of a 32-bit value in a 16-bit register: avr-gcc 5 otherwise widens it
 * back and multiplies with its 32x32 routine, 4 times slower (P_HALF, docs/fixed-point.md). */
#if defined(__AVR__)
#define ROBOT_HALF(v) __asm__("" : "+r"(v))
#else
#define ROBOT_HALF(v) ((void)0)
#endif

/* The period in seconds, Q32: ts_us * 2^32 / 10^6 = ts_us * 4294.967 taken as ts_us * 4295, 7.6 ppm
 * long (less than the clock crystal's own tolerance), for ts_us < 500000. */
static inline int32_t robot_ts_seconds_q32(uint32_t ts_us)
{
    return (int32_t)(ts_us * 4295u);
}

#endif /* ROBOT_FIXED_H */
