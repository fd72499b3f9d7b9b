/*
 * A stand-in for avr-libc's <util/twi.h> on the host: the TWI status codes of a master
 * (ATmega328P datasheet, tables 22-2 and 22-3; checked against avr-libc's by
 * tests/test_robot_avr_board.py) and TW_STATUS, TWSR without the prescaler bits.
 */
#ifndef REGMODEL_UTIL_TWI_H
#define REGMODEL_UTIL_TWI_H

#include <avr/io.h>

#define TW_START        0x08
#define TW_REP_START    0x10
#define TW_MT_SLA_ACK   0x18
#define TW_MT_SLA_NACK  0x20
#define TW_MT_DATA_ACK  0x28
#define TW_MT_DATA_NACK 0x30
#define TW_MT_ARB_LOST  0x38
#define TW_MR_ARB_LOST  0x38
#define TW_MR_SLA_ACK   0x40
#define TW_MR_SLA_NACK  0x48
#define TW_MR_DATA_ACK  0x50
#define TW_MR_DATA_NACK 0x58
#define TW_NO_INFO      0xF8
#define TW_BUS_ERROR    0x00
#define TW_STATUS_MASK  0xF8
#define TW_STATUS       (TWSR & TW_STATUS_MASK)
#define TW_READ         1
#define TW_WRITE        0

#endif /* REGMODEL_UTIL_TWI_H */
