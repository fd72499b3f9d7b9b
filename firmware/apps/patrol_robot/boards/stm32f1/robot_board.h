/*
 * The patrol robot's STM32F103 (Blue Pill, 72 MHz) board constants for robot_hal.h.
 * The drivers are in robot_board_stm32f1.c, which lists the pins.
 */
#ifndef ROBOT_BOARD_H
#define ROBOT_BOARD_H

/* Step timer: TIM2 counting at 1 MHz (prescaled from the APB1 timer clock). */
#define ROBOT_STEP_TICK_HZ    1000000u
/* Shortest step interval: 100 us = 10 kHz per channel.  Each pulse costs the ISR ~3.5 us (the
 * STEP pulse is held high >= 2 us inside it), so both channels at this rate take ~7 % of the CPU. */
#define ROBOT_STEP_MIN_TICKS  100u

/* ADC1: 12 bits against VDDA = 3.3 V. */
#define ROBOT_ADC_BITS        12u
#define ROBOT_ADC_VREF_MV     3300u
#define ROBOT_ADC_RANGE_CH    0u     /* PA0 = ADC1_IN0: the position rangefinder */
#define ROBOT_ADC_OBSTACLE_CH 1u     /* PA1 = ADC1_IN1: the obstacle rangefinder */

/* IWDG timeout at the nominal 40 kHz LSI; the LSI's 30..60 kHz spread makes it 21..43 ms. */
#define ROBOT_WATCHDOG_MS     32u

#endif /* ROBOT_BOARD_H */
