/*
 * The MPU6050 on the AVR's TWI: a slave at 0x68 on simavr's avr_twi IRQs (the pattern of simavr's
 * i2c_eeprom part).  A write sets the register pointer (first byte) and writes the registers after
 * it; a read returns registers from the pointer on, auto-incrementing.  WHO_AM_I (0x75) reads 0x68;
 * PWR_MGMT_1 starts at 0x40 (asleep), its bit 7 resets the registers.
 *
 * The sensor registers 0x3B..0x48 (accelerometer x y z, temperature, gyroscope x y z, big-endian)
 * hold one sample, taken at the sample rate (gyro rate 8 kHz with DLPF_CFG 0 or 7, else 1 kHz,
 * divided by 1 + SMPLRT_DIV) when the master addresses the part to read, so a burst is one sample:
 *   accel x = (the body's acceleration + g sin(slope) + bias + noise) * 16384 / 2^AFS_SEL / g
 *             (the specific force along the robot's forward axis: IMU x = forward),
 *   accel y = noise, accel z = g cos(slope) + noise, gyro = noise (the robot drives straight),
 *   temperature 25 C; asleep: no new samples.  Not modelled: the DLPF's filtering, INT_STATUS
 *   (reads 0: no DATA_RDY), the FIFO, the self-tests.
 * From the imu fault on the part answers nothing: no ACK (a master sees NACK at its address),
 * 0xFF for a read already under way.
 */
#ifndef VROBOT_MPU6050_H
#define VROBOT_MPU6050_H

#include <stdint.h>

#include <sim_avr.h>
#include <sim_irq.h>

#include "vrobot_noise.h"
#include "vrobot_params.h"

#define VROBOT_MPU6050_ADDR 0x68u

typedef struct {
    avr_t *avr;
    avr_irq_t *irq;               /* [0] to the TWI's input, [1] from its output */
    uint8_t reg[128];
    uint8_t pointer;              /* the register pointer */
    uint8_t selected;             /* addressed since the last START */
    uint8_t pointer_written;      /* the first byte of a write (the pointer) came */
    double lost_at;               /* s, the imu fault (INFINITY: none) */
    int64_t sample_index;         /* of the sample in reg[], -1 before the first */
    double acceleration;          /* m/s^2, the body's (set after each physics step) */
    double slope, accel_noise, accel_bias, gyro_noise;
    vrobot_noise_t noise;
    uint32_t transfers;           /* transactions addressed to the part (ACKed) */
} vrobot_mpu6050_t;

void vrobot_mpu6050_attach(vrobot_mpu6050_t *m, avr_t *avr, const vrobot_params_t *p, double lost_at);

#endif /* VROBOT_MPU6050_H */
