/*
 * MPU6050 on I2C (robot_hal.h): WHO_AM_I check, wake-up and configuration,
 * and the 14-byte burst of accelerometer, temperature and gyroscope from 0x3B.
 */
#ifndef MPU6050_H
#define MPU6050_H

#include <stdint.h>

#define MPU6050_ADDR        0x68u   /* AD0 low */
#define MPU6050_WHO_AM_I    0x75u   /* reads 0x68 */
#define MPU6050_PWR_MGMT_1  0x6Bu
#define MPU6050_SMPLRT_DIV  0x19u
#define MPU6050_CONFIG      0x1Au   /* DLPF_CFG */
#define MPU6050_GYRO_CONFIG 0x1Bu
#define MPU6050_ACCEL_CONFIG 0x1Cu
#define MPU6050_ACCEL_XOUT_H 0x3Bu
#define MPU6050_BURST_BYTES 14u

#define MPU6050_OK          0
#define MPU6050_ABSENT    (-10)     /* no answer at the address */
#define MPU6050_WRONG_ID  (-11)     /* WHO_AM_I is not 0x68 */
/* other negative values: the robot_i2c_* error */

typedef struct {
    uint8_t dlpf;             /* CONFIG.DLPF_CFG, 0..6 */
    uint8_t accel_fs;         /* ACCEL_CONFIG.AFS_SEL, 0..3 (+-2, 4, 8, 16 g) */
    uint8_t gyro_fs;          /* GYRO_CONFIG.FS_SEL, 0..3 (+-250 .. 2000 deg/s) */
    uint8_t sample_div;       /* SMPLRT_DIV */
} mpu6050_cfg_t;

typedef struct {
    int16_t accel[3];         /* raw counts, x y z */
    int16_t temp;
    int16_t gyro[3];
} mpu6050_sample_t;

/* Check WHO_AM_I, wake the part (PWR_MGMT_1: PLL on the gyro X clock), write the configuration and
 * read it back.  Blocking, bounded (robot_i2c_*). */
int8_t mpu6050_init(const mpu6050_cfg_t *cfg);
/* Start the burst read into raw (14 bytes); finish with robot_i2c_poll and mpu6050_decode. */
int8_t mpu6050_start_burst(uint8_t raw[MPU6050_BURST_BYTES]);
void mpu6050_decode(const uint8_t raw[MPU6050_BURST_BYTES], mpu6050_sample_t *out);

#endif /* MPU6050_H */
