/* The MPU6050 TWI slave (vrobot_mpu6050.h). */
#include "vrobot_mpu6050.h"

#include <math.h>
#include <string.h>

#include <avr_twi.h>

#define REG_SMPLRT_DIV 0x19u
#define REG_CONFIG 0x1Au
#define REG_GYRO_CONFIG 0x1Bu
#define REG_ACCEL_CONFIG 0x1Cu
#define REG_INT_STATUS 0x3Au
#define REG_DATA_FIRST 0x3Bu      /* ACCEL_XOUT_H */
#define REG_DATA_LAST 0x48u       /* GYRO_ZOUT_L */
#define REG_PWR_MGMT_1 0x6Bu
#define REG_WHO_AM_I 0x75u
#define PWR_SLEEP 0x40u
#define PWR_DEVICE_RESET 0x80u
#define TEMPERATURE_C 25.0

static double now(const avr_t *avr)
{
    return (double)avr->cycle / (double)avr->frequency;
}

static void reset_registers(vrobot_mpu6050_t *m)
{
    memset(m->reg, 0, sizeof m->reg);
    m->reg[REG_PWR_MGMT_1] = PWR_SLEEP;
    m->reg[REG_WHO_AM_I] = VROBOT_MPU6050_ADDR;
    m->sample_index = -1;
}

static int read_only(uint8_t reg)
{
    return reg == REG_WHO_AM_I || reg == REG_INT_STATUS || (reg >= REG_DATA_FIRST && reg <= REG_DATA_LAST);
}

static void put16(uint8_t *at, double counts)
{
    const double clamped = fmax(-32768.0, fmin(32767.0, round(counts)));
    const uint16_t v = (uint16_t)(int16_t)clamped;
    at[0] = (uint8_t)(v >> 8);
    at[1] = (uint8_t)(v & 0xFFu);
}

/* The sample of the current sample period into the data registers (unless asleep). */
static void sample(vrobot_mpu6050_t *m)
{
    if (m->reg[REG_PWR_MGMT_1] & PWR_SLEEP)
        return;
    const uint8_t dlpf = m->reg[REG_CONFIG] & 7u;
    const double gyro_rate = (dlpf == 0u || dlpf == 7u) ? 8000.0 : 1000.0;
    const double period = (1.0 + (double)m->reg[REG_SMPLRT_DIV]) / gyro_rate;
    const int64_t index = (int64_t)floor(now(m->avr) / period);
    if (index == m->sample_index)
        return;
    m->sample_index = index;
    const double accel_lsb = 16384.0 / (double)(1u << ((m->reg[REG_ACCEL_CONFIG] >> 3) & 3u)) / VROBOT_G;
    const double gyro_lsb = 131.0 / (double)(1u << ((m->reg[REG_GYRO_CONFIG] >> 3) & 3u)) * 180.0 / VROBOT_PI;
    const double accel[3] = {
        m->acceleration + VROBOT_G * sin(m->slope) + m->accel_bias + m->accel_noise * vrobot_noise_normal(&m->noise),
        m->accel_noise * vrobot_noise_normal(&m->noise),
        VROBOT_G * cos(m->slope) + m->accel_noise * vrobot_noise_normal(&m->noise),
    };
    uint8_t *data = &m->reg[REG_DATA_FIRST];
    for (int i = 0; i < 3; i++)
        put16(&data[2 * i], accel[i] * accel_lsb);
    put16(&data[6], (TEMPERATURE_C - 36.53) * 340.0);
    for (int i = 0; i < 3; i++)
        put16(&data[8 + 2 * i], m->gyro_noise * vrobot_noise_normal(&m->noise) * gyro_lsb);
}

static void write_register(vrobot_mpu6050_t *m, uint8_t value)
{
    const uint8_t reg = m->pointer;
    m->pointer = (uint8_t)((m->pointer + 1u) & 0x7Fu);
    if (read_only(reg))
        return;
    if (reg == REG_PWR_MGMT_1 && (value & PWR_DEVICE_RESET)) {
        reset_registers(m);
        return;
    }
    m->reg[reg] = value;
}

/* A message from the TWI master (START with the address byte, a data byte, STOP). */
static void twi_message(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_mpu6050_t *m = (vrobot_mpu6050_t *)param;
    avr_twi_msg_irq_t msg;
    (void)irq;
    msg.u.v = value;
    const int present = now(m->avr) < m->lost_at;

    if (msg.u.twi.msg & TWI_COND_STOP)
        m->selected = 0;
    if (msg.u.twi.msg & TWI_COND_START) {
        m->selected = 0;
        if ((msg.u.twi.addr >> 1) == VROBOT_MPU6050_ADDR && present) {
            m->selected = 1;
            m->pointer_written = 0;
            m->transfers++;
            if (msg.u.twi.addr & 1u)
                sample(m);
            avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, msg.u.twi.addr, 1));
        }
    }
    if (!m->selected)
        return;
    if (msg.u.twi.msg & TWI_COND_WRITE) {
        if (!present)
            return;                                   /* not acknowledged */
        avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, msg.u.twi.addr, 1));
        if (!m->pointer_written) {
            m->pointer = (uint8_t)(msg.u.twi.data & 0x7Fu);
            m->pointer_written = 1;
        } else {
            write_register(m, msg.u.twi.data);
        }
    }
    if (msg.u.twi.msg & TWI_COND_READ) {
        uint8_t byte = 0xFFu;                         /* a lost part: SDA stays high */
        if (present) {
            byte = m->reg[m->pointer];
            m->pointer = (uint8_t)((m->pointer + 1u) & 0x7Fu);
        }
        avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, msg.u.twi.addr, byte));
    }
}

void vrobot_mpu6050_attach(vrobot_mpu6050_t *m, avr_t *avr, const vrobot_params_t *p, double lost_at)
{
    static const char *names[2] = {"8>mpu6050.out", "32<mpu6050.in"};
    memset(m, 0, sizeof *m);
    m->avr = avr;
    m->lost_at = lost_at;
    m->slope = p->slope;
    m->accel_noise = p->imu_accel_noise;
    m->accel_bias = p->imu_accel_bias;
    m->gyro_noise = p->imu_gyro_noise;
    vrobot_noise_init(&m->noise, p->seed, VROBOT_STREAM_IMU);
    reset_registers(m);
    m->irq = avr_alloc_irq(&avr->irq_pool, 0, 2, names);
    avr_irq_register_notify(m->irq + TWI_IRQ_OUTPUT, twi_message, m);
    avr_connect_irq(m->irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
    avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), m->irq + TWI_IRQ_OUTPUT);
}
