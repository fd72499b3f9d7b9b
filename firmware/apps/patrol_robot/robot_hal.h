/*
 * The patrol robot's board layer: the devices the robot application drives.
 *
 * The portable application (robot_app.c and the drivers beside it) reaches the
 * hardware only through these functions and through core/it3_hal.h (hal_init,
 * hal_cycles, hal_cpu_hz, hal_uart_getc).  Each board implements them at register
 * level in boards/<board>/robot_board_<board>.c and gives its constants in
 * boards/<board>/robot_board.h.  docs/robot.md has the pins of every device.
 *
 * Every wait is bounded: a missing or stuck device returns an error code, never
 * hangs.  C99, no heap.
 */
#ifndef ROBOT_HAL_H
#define ROBOT_HAL_H

#include <stdint.h>

#include "robot_board.h"   /* ROBOT_STEP_TICK_HZ, ROBOT_ADC_BITS, ROBOT_ADC_VREF_MV, ROBOT_WATCHDOG_MS */

/* ---- steppers: two STEP/DIR channels (0 left, 1 right) and one shared EN --------------- */

#define ROBOT_STEPPERS 2u

/* Pins as outputs, drivers disabled, no pulses, positions zero, the compare interrupts set up. */
void robot_stepper_init(void);
/* 1: drivers enabled (EN asserted); 0: disabled (the motors are free, no holding torque). */
void robot_stepper_enable(uint8_t on);
/* Pulses on channel ch every interval_ticks ticks of ROBOT_STEP_TICK_HZ, backwards when
 * reverse != 0; interval_ticks == 0 stops the pulses.  Intervals below ROBOT_STEP_MIN_TICKS are
 * raised to it.  A running channel's next pulse comes one new interval after its last pulse (at
 * least ROBOT_STEP_MIN_TICKS from now), in the new direction; a stopped one starts one interval
 * from now; 0 stops at once (no further pulse).  Main-loop context. */
void robot_stepper_command(uint8_t ch, uint32_t interval_ticks, uint8_t reverse);
/* Microsteps pulsed on channel ch since init, + forwards (read atomically against the ISR). */
int32_t robot_stepper_position(uint8_t ch);

/* ---- I2C (TWI) master at 400 kHz ------------------------------------------------------- */

#define ROBOT_I2C_OK       0
#define ROBOT_I2C_BUSY     1      /* robot_i2c_poll: the transfer is still running */
#define ROBOT_I2C_NACK    (-1)    /* no device answered the address, or a data byte was not acknowledged */
#define ROBOT_I2C_TIMEOUT (-2)    /* a bus state did not come within its bound (stuck SCL/SDA) */
#define ROBOT_I2C_BUS     (-3)    /* arbitration lost, bus error, or a transfer already running */

void robot_i2c_init(void);
/* Blocking, bounded: write len bytes to the 7-bit address addr. */
int8_t robot_i2c_write(uint8_t addr, const uint8_t *data, uint8_t len);
/* Blocking, bounded: write reg, repeated start, read len (1..32) bytes into data. */
int8_t robot_i2c_read_reg(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len);
/* The same read without waiting (interrupt driven where the board can): 0 started, <0 error.
 * data must stay valid until robot_i2c_poll returns something other than ROBOT_I2C_BUSY. */
int8_t robot_i2c_start_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len);
/* ROBOT_I2C_BUSY while running, then once ROBOT_I2C_OK or the error; idle afterwards. */
int8_t robot_i2c_poll(void);
/* End a running transfer (a STOP, the bus released, the driver idle). */
void robot_i2c_abort(void);

/* ---- ADC: the rangefinders -------------------------------------------------------------- */

/* The channels of channel_mask (bit k: ADC input k), counts zeroed, and a first sweep started. */
void robot_adc_start(uint8_t channel_mask);
/* Convert each channel of the mask once more in the background (a sweep already running goes on
 * instead); a board may convert more often.  The application starts one sweep per period. */
void robot_adc_sweep(void);
/* The latest conversion of channel ch in *counts (0 .. 2^ROBOT_ADC_BITS - 1) and how many
 * conversions of it finished since the last call (saturating at 255; 0: none, a stuck ADC). */
uint8_t robot_adc_latest(uint8_t ch, uint16_t *counts);

/* ---- reset cause and watchdog ------------------------------------------------------------ */

#define ROBOT_RESET_POWER    0x01u
#define ROBOT_RESET_EXTERNAL 0x02u
#define ROBOT_RESET_BROWNOUT 0x04u
#define ROBOT_RESET_WATCHDOG 0x08u

/* Why the MCU last reset (ROBOT_RESET_* bits), read once at boot and the flags cleared; on the
 * AVR this also stops a watchdog left running by the reset. */
uint8_t robot_reset_cause(void);
/* Start the watchdog with the timeout ROBOT_WATCHDOG_MS; once started it cannot be stopped. */
void robot_watchdog_start(void);
void robot_watchdog_kick(void);

/* ---- UART transmit queue (telemetry) ----------------------------------------------------- */

/* Bytes that robot_uart_put can take now without waiting. */
uint16_t robot_uart_free(void);
/* Queue one byte (drained by the transmit interrupt, or sent polled where the board has time);
 * a byte beyond robot_uart_free() is dropped. */
void robot_uart_put(uint8_t byte);

/* ---- SPI master: the NRF24L01 radio (CSN, CE, IRQ) -------------------------------------- */

#define ROBOT_SPI_OK       0
#define ROBOT_SPI_TIMEOUT (-1)    /* a byte did not finish within its bound (a stuck SPI); CSN released */

/* SPI mode 0, MSB first (AVR clk/4 = 4 MHz, STM32 at most 9 MHz); CSN high, CE low, IRQ an input
 * with a pull-up. */
void robot_spi_init(void);
/* Blocking, bounded: CSN low, len bytes out of tx (NULL: 0xFF) and in to rx (NULL: dropped), CSN
 * high; tx and rx may be the same buffer (a byte is sent before its answer is stored).
 * ROBOT_SPI_OK, or ROBOT_SPI_TIMEOUT when a byte's wait ran out. */
int8_t robot_spi_transfer(const uint8_t *tx, uint8_t *rx, uint8_t len);
/* The radio's CE pin: 1 high, 0 low. */
void robot_radio_ce(uint8_t on);
/* 1 while the radio's IRQ pin is low (an unmasked RX_DR, TX_DS or MAX_RT), else 0. */
uint8_t robot_radio_irq(void);

#endif /* ROBOT_HAL_H */
