/*
 * Read-only tables of the robot application in flash.
 *
 * On the AVR a plain `const` array is copied to RAM at start-up (2 KB on the
 * ATmega328P), so the tables (robot_tables.c: the reference spline, the
 * rangefinder calibration) are placed in flash with ROBOT_ROM and every element
 * is read through ROBOT_ROM_U16/I16/I32 (the LPM instruction).  Elsewhere const
 * data already lives in flash and the macros are plain reads.
 *
 *   extern const uint16_t robot_range_cal_mv[] ROBOT_ROM;
 *   uint16_t mv = ROBOT_ROM_U16(&robot_range_cal_mv[i]);
 */
#ifndef ROBOT_ROM_H
#define ROBOT_ROM_H

#include <stdint.h>

#if defined(__AVR__)
#include <avr/pgmspace.h>
#define ROBOT_ROM PROGMEM
#define ROBOT_ROM_U16(p) ((uint16_t)pgm_read_word(p))
#define ROBOT_ROM_I16(p) ((int16_t)pgm_read_word(p))
#define ROBOT_ROM_I32(p) ((int32_t)pgm_read_dword(p))
#else
#define ROBOT_ROM
#define ROBOT_ROM_U16(p) ((uint16_t)*(const uint16_t *)(p))
#define ROBOT_ROM_I16(p) ((int16_t)*(const int16_t *)(p))
#define ROBOT_ROM_I32(p) ((int32_t)*(const int32_t *)(p))
#endif

#endif /* ROBOT_ROM_H */
