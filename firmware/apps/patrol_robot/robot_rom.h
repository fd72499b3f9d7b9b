/*
 * Constant tables in flash.  ROBOT_ROM qualifies a table's definition and its extern declaration;
 * ROBOT_ROM_U16/I16/I32(p) read the element at p.  On the AVR (separate program and data memory) a
 * plain const table would be copied into the 2 KB of RAM at start-up: there the tables are PROGMEM
 * and read with LPM (avr/pgmspace.h).  Elsewhere flash is ordinary memory, read through the pointer.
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
#define ROBOT_ROM_U16(p) (*(const uint16_t *)(p))
#define ROBOT_ROM_I16(p) (*(const int16_t *)(p))
#define ROBOT_ROM_I32(p) (*(const int32_t *)(p))
#endif

#endif /* ROBOT_ROM_H */
