/*
 * The patrol robot's ATmega328P board (16 MHz, Arduino Uno/Nano, a CNC-shield-like
 * layout): the constants robot_hal.h asks every board for.  The drivers are in
 * robot_board_atmega328p.c; docs/robot.md has the pins:
 *   left stepper  STEP D2 = PD2, DIR D5 = PD5 (DIR high = forwards)
 *   right stepper STEP D3 = PD3, DIR D6 = PD6 (mounted mirrored: DIR low = forwards)
 *   EN of both    D8 = PB0, active low (an external pull-up keeps the drivers off in reset)
 *   MPU6050       SDA A4 = PC4, SCL A5 = PC5;  rangefinders A0 = ADC0 (wall), A1 = ADC1 (obstacle)
 */
#ifndef ROBOT_BOARD_H
#define ROBOT_BOARD_H

#define ROBOT_STEP_TICK_HZ    16000000UL  /* Timer1 at clk/1, free-running (hal_init), shared with hal_cycles */
#define ROBOT_STEP_MIN_TICKS  1600u       /* the shortest step interval the compare interrupts keep: 10 kHz */
#define ROBOT_ADC_BITS        10u
#define ROBOT_ADC_VREF_MV     5000u       /* AVcc */
#define ROBOT_WATCHDOG_MS     30u         /* WDTO_30MS (4096 cycles of the 128 kHz watchdog oscillator) */
#define ROBOT_ADC_RANGE_CH    0u          /* A0: the rangefinder facing the wall */
#define ROBOT_ADC_OBSTACLE_CH 1u          /* A1: the obstacle rangefinder */

/* Saves and clears the reset flags (MCUSR) and stops a watchdog left running by a watchdog
 * reset.  avr-libc's start-up code runs it from .init3, before .data and .bss are set up and
 * long before main; the application never calls it (the host register-model tests do). */
void robot_board_save_reset_flags(void);

#endif /* ROBOT_BOARD_H */
