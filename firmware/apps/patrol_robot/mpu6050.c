/*
 * MPU6050 (mpu6050.h): identity check, wake-up, configuration with read-back, and the
 * 14-byte burst from ACCEL_XOUT_H (accel x y z, temperature, gyro x y z, big-endian int16).
 * Every transfer goes through the bounded robot_i2c_* calls (robot_hal.h).
 */
#include "mpu6050.h"

#include "robot_hal.h"

#define MPU6050_ID          0x68u   /* WHO_AM_I's value (the address bits 6..1, whatever AD0 is) */
#define MPU6050_CLOCK_PLL_X 0x01u   /* PWR_MGMT_1: SLEEP cleared, CLKSEL = PLL on the gyro X */
#define MPU6050_SETTINGS    5u

int8_t mpu6050_init(const mpu6050_cfg_t *cfg)
{
    /* register, value: each written, then all read back; the values are masked to their fields */
    const uint8_t setting[MPU6050_SETTINGS][2] = {
        { MPU6050_PWR_MGMT_1, MPU6050_CLOCK_PLL_X },
        { MPU6050_SMPLRT_DIV, cfg->sample_div },
        { MPU6050_CONFIG, (uint8_t)(cfg->dlpf & 0x07u) },
        { MPU6050_GYRO_CONFIG, (uint8_t)((cfg->gyro_fs & 0x03u) << 3) },
        { MPU6050_ACCEL_CONFIG, (uint8_t)((cfg->accel_fs & 0x03u) << 3) },
    };
    uint8_t value;
    uint8_t i;
    int8_t rc = robot_i2c_read_reg(MPU6050_ADDR, MPU6050_WHO_AM_I, &value, 1);

    if (rc == ROBOT_I2C_NACK) {
        return MPU6050_ABSENT;
    }
    if (rc != ROBOT_I2C_OK) {
        return rc;
    }
    if (value != MPU6050_ID) {
        return MPU6050_WRONG_ID;
    }
    for (i = 0; i < MPU6050_SETTINGS; i++) {
        rc = robot_i2c_write(MPU6050_ADDR, setting[i], 2);
        if (rc != ROBOT_I2C_OK) {
            return rc;
        }
    }
    for (i = 0; i < MPU6050_SETTINGS; i++) {
        rc = robot_i2c_read_reg(MPU6050_ADDR, setting[i][0], &value, 1);
        if (rc != ROBOT_I2C_OK) {
            return rc;
        }
        if (value != setting[i][1]) {
            return MPU6050_WRONG_ID;     /* answers at 0x68 but does not keep the configuration */
        }
    }
    return MPU6050_OK;
}

int8_t mpu6050_start_burst(uint8_t raw[MPU6050_BURST_BYTES])
{
    return robot_i2c_start_read(MPU6050_ADDR, MPU6050_ACCEL_XOUT_H, raw, MPU6050_BURST_BYTES);
}

/* A big-endian two's complement int16 (without relying on an implementation-defined conversion). */
static int16_t be_int16(const uint8_t *b)
{
    const uint16_t bits = (uint16_t)(((uint16_t)b[0] << 8) | b[1]);
    return bits < 0x8000u ? (int16_t)bits : (int16_t)(-(int16_t)(0xFFFFu - bits) - 1);
}

void mpu6050_decode(const uint8_t raw[MPU6050_BURST_BYTES], mpu6050_sample_t *out)
{
    uint8_t i;

    for (i = 0; i < 3u; i++) {
        out->accel[i] = be_int16(&raw[2u * i]);
        out->gyro[i] = be_int16(&raw[8u + 2u * i]);
    }
    out->temp = be_int16(&raw[6]);
}
