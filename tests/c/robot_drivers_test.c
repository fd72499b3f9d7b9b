/*
 * Test program of the patrol robot's portable drivers (firmware/apps/patrol_robot:
 * stepper_profile, mpu6050, sharp, measure), driven by tests/test_robot_drivers.py.
 *
 * On the host it reads commands from stdin, one a line, and answers each with one line, so
 * the Python side can feed inputs and compare the outputs with its own model (numpy):
 *
 *   stepper_cfg ACCEL_PER_U U_FRAC MAX_RATE MAX_ACCEL TS_US TICK_HZ   (profile reset)  -> ok
 *   stepper_update U      -> rate_q16 accel saturated interval reverse
 *   stepper_brake         -> done rate_q16 accel saturated interval reverse
 *   stepper_set RATE_Q16  -> interval reverse
 *   sharp_cfg N MIN_UM MAX_UM MEDIAN ADC_BITS VREF_MV MV_0..MV_N-1 UM_0..UM_N-1  (reset) -> ok
 *   sharp_update COUNTS   -> out_of_range distance_um
 *   sharp_curve MV        -> distance_um
 *   measure_cfg MODE WALL_UM UM_PER_STEP_Q16 ACCEL_Q8 AXIS K1_Q16 K2_Q16 TS_US BIAS   -> ok
 *   measure_update RANGE_UM STEPS AX AY AZ -> y_um
 *   measure_odometry STEPS / measure_range RANGE_UM / um_to_q UM FRAC     -> value
 *   mpu KIND DLPF ACCEL_FS GYRO_FS SAMPLE_DIV -> rc, then the part's registers and its log
 *        KIND: ok | absent | wrong_id | forgetful (ignores writes to ACCEL_CONFIG) | stuck (bus
 *        timeout on every transfer)
 *   mpu_burst B0..B13     -> the start's rc, the polls that answered busy, the started read's
 *                            register and length, the decoded sample
 *   bench                 -> the fixed scenario below, its results
 *
 * The same source built for the ATmega328P runs the fixed scenario under simavr and prints each
 * call's cycles (Timer1 at the CPU clock) beside its results, which the Python side compares
 * with the host's: the AVR computes the same numbers (ROM tables included) within its budget.
 *
 * The I2C calls of robot_hal.h the driver uses are a byte-level model of an MPU6050: 128 registers, a register
 * pointer set by a write's first byte and advanced by every byte, WHO_AM_I read-only, the
 * power-on state (PWR_MGMT_1 = 0x40: asleep), an absent part (every address NACKed), a part of
 * another identity, and the started read finishing after a few polls.
 */
#include <stdint.h>

#include "measure.h"
#include "mpu6050.h"
#include "robot_hal.h"
#include "robot_rom.h"
#include "sharp.h"
#include "stepper_profile.h"

/* ---- the MPU6050 model behind robot_i2c_* ------------------------------------------------- */

#define FAKE_LOG_MAX 24u

static struct {
    uint8_t present;             /* answers at MPU6050_ADDR */
    uint8_t reg[128];
    uint8_t pointer;             /* the register the next data byte goes to / comes from */
    uint8_t ignored_reg;         /* a register whose writes are dropped (0: none) */
    int8_t fail_rc;              /* every transfer fails with this (0: none) */
    uint8_t busy_polls;          /* polls a started read answers BUSY before it finishes */
    uint8_t *pending;            /* the started read's destination (0: none running) */
    uint8_t pending_len;
    char log_kind[FAKE_LOG_MAX]; /* W write, R read, S started read */
    uint8_t log_reg[FAKE_LOG_MAX], log_len[FAKE_LOG_MAX];
    uint8_t log_n;
} fake;

static void fake_reset(uint8_t present, uint8_t who_am_i)
{
    uint16_t i;

    for (i = 0; i < sizeof fake.reg; i++) {
        fake.reg[i] = 0;
    }
    fake.present = present;
    fake.reg[MPU6050_WHO_AM_I] = who_am_i;
    fake.reg[MPU6050_PWR_MGMT_1] = 0x40u;
    fake.pointer = 0;
    fake.ignored_reg = 0;
    fake.fail_rc = 0;
    fake.busy_polls = 0;
    fake.pending = 0;
    fake.pending_len = 0;
    fake.log_n = 0;
}

static void fake_log(char kind, uint8_t reg, uint8_t len)
{
    if (fake.log_n < FAKE_LOG_MAX) {
        fake.log_kind[fake.log_n] = kind;
        fake.log_reg[fake.log_n] = reg;
        fake.log_len[fake.log_n] = len;
        fake.log_n++;
    }
}

/* The address phase: 0 when the part acknowledges addr. */
static int8_t fake_address(uint8_t addr)
{
    if (fake.fail_rc != 0) {
        return fake.fail_rc;
    }
    return fake.present && addr == MPU6050_ADDR ? ROBOT_I2C_OK : ROBOT_I2C_NACK;
}

static void fake_read_bytes(uint8_t *data, uint8_t len)
{
    uint8_t i;

    for (i = 0; i < len; i++) {
        data[i] = fake.reg[fake.pointer & 0x7Fu];
        fake.pointer++;
    }
}

int8_t robot_i2c_write(uint8_t addr, const uint8_t *data, uint8_t len)
{
    const int8_t rc = fake_address(addr);
    uint8_t i;

    if (rc != ROBOT_I2C_OK) {
        return rc;
    }
    fake_log('W', len ? data[0] : 0, len);
    for (i = 0; i < len; i++) {
        if (i == 0) {
            fake.pointer = data[0];
            continue;
        }
        if (fake.pointer != MPU6050_WHO_AM_I && fake.pointer != fake.ignored_reg) {
            fake.reg[fake.pointer & 0x7Fu] = data[i];
        }
        fake.pointer++;
    }
    return ROBOT_I2C_OK;
}

int8_t robot_i2c_read_reg(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len)
{
    const int8_t rc = fake_address(addr);

    if (rc != ROBOT_I2C_OK) {
        return rc;
    }
    fake_log('R', reg, len);
    fake.pointer = reg;
    fake_read_bytes(data, len);
    return ROBOT_I2C_OK;
}

int8_t robot_i2c_start_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t len)
{
    const int8_t rc = fake.pending ? ROBOT_I2C_BUS : fake_address(addr);

    if (rc != ROBOT_I2C_OK) {
        return rc;
    }
    fake_log('S', reg, len);
    fake.pointer = reg;
    fake.pending = data;
    fake.pending_len = len;
    return ROBOT_I2C_OK;
}

int8_t robot_i2c_poll(void)
{
    if (!fake.pending) {
        return ROBOT_I2C_OK;
    }
    if (fake.busy_polls > 0) {
        fake.busy_polls--;
        return ROBOT_I2C_BUSY;
    }
    fake_read_bytes(fake.pending, fake.pending_len);      /* the bytes land when it finishes */
    fake.pending = 0;
    return ROBOT_I2C_OK;
}

/* ---- output: stdio on the host, the USART polled on the AVR -------------------------------- */

#if defined(__AVR__)
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>

static void out_char(char c)
{
    while (!(UCSR0A & (1u << UDRE0))) {
    }
    UDR0 = (uint8_t)c;
}
#else
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void out_char(char c)
{
    putchar(c);
}
#endif

static void out_str(const char *s)
{
    while (*s) {
        out_char(*s++);
    }
}

static void out_int(int32_t v)
{
    char digits[11];
    uint8_t n = 0;
    uint32_t m = v < 0 ? 0u - (uint32_t)v : (uint32_t)v;

    out_char(' ');
    if (v < 0) {
        out_char('-');
    }
    do {
        digits[n++] = (char)('0' + (char)(m % 10u));
        m /= 10u;
    } while (m);
    while (n) {
        out_char(digits[--n]);
    }
}

static void out_end(void)
{
    out_char('\n');
}

/* ---- the fixed scenario: worst cases of every per-period call ------------------------------ */

#define BENCH_CAL_N 16u
static const uint16_t bench_cal_mv[BENCH_CAL_N] ROBOT_ROM = {
    2800, 2500, 2200, 1900, 1700, 1500, 1300, 1150, 1000, 900, 800, 700, 600, 500, 450, 400 };
static const int32_t bench_cal_um[BENCH_CAL_N] ROBOT_ROM = {
    150000, 200000, 250000, 300000, 350000, 400000, 500000, 600000,
    700000, 800000, 900000, 1000000, 1100000, 1250000, 1400000, 1500000 };

/* the three readers of robot_rom.h, at values whose sign bit is set */
static const int16_t bench_rom_i16[2] ROBOT_ROM = { -12345, 32767 };
static const uint16_t bench_rom_u16[2] ROBOT_ROM = { 65535, 40000 };
static const int32_t bench_rom_i32[2] ROBOT_ROM = { -2000000000, 123456789 };

#if defined(__AVR__)
/* Timer1 counts CPU cycles (clk/1); a call of up to 65535 cycles fits its 16 bits. */
#define TIMED(name, call) do {                          \
        uint16_t t0_, t1_;                              \
        t0_ = TCNT1;                                    \
        call;                                           \
        t1_ = TCNT1;                                    \
        out_str("C " name);                             \
        out_int((int32_t)(uint16_t)(t1_ - t0_));        \
        out_end();                                      \
    } while (0)
#else
#define TIMED(name, call) do { call; } while (0)
#endif

static void bench_stepper(void)
{
    /* Example 1's drive: 10681 microsteps/s^2 per N, +-2^31 at u_frac 26 = +-32 N */
    const stepper_profile_cfg_t cfg = { 700000000u, 26, 10000u, 100000u, 2000u, 16000000u };
    const int32_t u[3] = { 335544320, INT32_MAX, INT32_MIN };      /* 5 N, +32 N, -32 N */
    stepper_profile_t p;
    uint32_t interval = 0;
    uint8_t reverse = 0, done = 0, k;

    stepper_profile_init(&p);
    for (k = 0; k < 3u; k++) {
        TIMED("stepper_profile_update", stepper_profile_update(&p, &cfg, u[k]));
        TIMED("stepper_profile_interval", interval = stepper_profile_interval(&p, &cfg, &reverse));
        out_str("R stepper");
        out_int(p.rate_q16);
        out_int(p.accel);
        out_int(p.saturated);
        out_int((int32_t)interval);
        out_int(reverse);
        out_end();
    }
    TIMED("stepper_profile_brake", done = stepper_profile_brake(&p, &cfg));
    out_str("R brake");
    out_int(done);
    out_int(p.rate_q16);
    out_end();
}

static void bench_sharp(void)
{
    const sharp_cfg_t cfg = { bench_cal_mv, bench_cal_um, BENCH_CAL_N, 200000, 1450000, 7, 10, 5000 };
    sharp_t s;
    uint8_t k, out = 0;

    sharp_init(&s);
    /* falling counts: each new sample sorts below all the others, the oldest leaves from the top,
     * and the median walks down the 16-point curve */
    for (k = 0; k < 9u; k++) {
        TIMED("sharp_update", out = sharp_update(&s, &cfg, (uint16_t)(120u - 5u * k)));
        out_str("R sharp");
        out_int(out);
        out_int(s.distance_um);
        out_end();
    }
}

static void bench_measure(void)
{
    /* 62.5 um per microstep; 2 g full scale (598.6 um/s^2 per count); crossover ~6 rad/s */
    measure_cfg_t cfg = { MEASURE_FUSED, 1000000, 4096000u, 153252, 0, 1164, 4719, 2000u };
    const int16_t accel[3] = { 1234, -20, 16000 };
    const int32_t range_um[4] = { 500000, 501000, 499000, 502500 };
    measure_t m;
    int32_t y = 0;
    uint8_t k;

    measure_init(&m, 10);
    for (k = 0; k < 4u; k++) {
        TIMED("measure_update_fused", y = measure_update(&m, &cfg, range_um[k], 0, accel));
        out_str("R fused");
        out_int(y);
        out_int(m.pos_q8);
        out_int(m.vel_q8);
        out_end();
    }
    cfg.mode = MEASURE_ODOMETRY;
    TIMED("measure_update_odometry", y = measure_update(&m, &cfg, 0, -16777216, accel));
    out_str("R odometry");
    out_int(y);
    out_end();
    cfg.mode = MEASURE_RANGE;
    TIMED("measure_update_range", y = measure_update(&m, &cfg, 612345, 0, accel));
    out_str("R range");
    out_int(y);
    out_end();
    TIMED("measure_um_to_q", y = measure_um_to_q(-1234567, 28));
    out_str("R um_to_q");
    out_int(y);
    out_end();
}

static void bench_mpu(void)
{
    static const uint8_t raw_in[MPU6050_BURST_BYTES] = {
        0x12, 0x34, 0xFF, 0xFE, 0x80, 0x00, 0x7F, 0xFF, 0x00, 0x01, 0xC0, 0x00, 0x00, 0x00 };
    const mpu6050_cfg_t cfg = { 3, 0, 1, 0 };
    uint8_t raw[MPU6050_BURST_BYTES];
    mpu6050_sample_t sample;
    int8_t rc;
    uint8_t i;

    fake_reset(1, 0x68u);
    rc = mpu6050_init(&cfg);
    for (i = 0; i < MPU6050_BURST_BYTES; i++) {
        fake.reg[MPU6050_ACCEL_XOUT_H + i] = raw_in[i];
    }
    (void)mpu6050_start_burst(raw);
    while (robot_i2c_poll() == ROBOT_I2C_BUSY) {
    }
    TIMED("mpu6050_decode", mpu6050_decode(raw, &sample));
    out_str("R mpu");
    out_int(rc);
    for (i = 0; i < 3u; i++) {
        out_int(sample.accel[i]);
    }
    out_int(sample.temp);
    for (i = 0; i < 3u; i++) {
        out_int(sample.gyro[i]);
    }
    out_end();
}

static void bench_rom(void)
{
    uint8_t i;

    out_str("R rom");
    for (i = 0; i < 2u; i++) {
        out_int(ROBOT_ROM_I16(&bench_rom_i16[i]));
        out_int(ROBOT_ROM_U16(&bench_rom_u16[i]));
        out_int(ROBOT_ROM_I32(&bench_rom_i32[i]));
    }
    out_end();
}

static void bench(void)
{
    bench_rom();
    bench_stepper();
    bench_sharp();
    bench_measure();
    bench_mpu();
    out_str("DONE");
    out_end();
}

#if defined(__AVR__)

int main(void)
{
    UCSR0B = (uint8_t)(1u << TXEN0);
    TCCR1A = 0;
    TCCR1B = (uint8_t)(1u << CS10);
    bench();
    cli();
    sleep_cpu();                 /* simavr stops here */
    return 0;
}

#else /* the host's command interpreter */

#define ARGS_MAX 80

static stepper_profile_cfg_t g_stepper_cfg;
static stepper_profile_t g_stepper;
static uint16_t g_cal_mv[ARGS_MAX];
static int32_t g_cal_um[ARGS_MAX];
static sharp_cfg_t g_sharp_cfg;
static sharp_t g_sharp;
static measure_cfg_t g_measure_cfg;
static measure_t g_measure;

static void fail(const char *what, const char *line)
{
    fprintf(stderr, "robot_drivers_test: %s: %s\n", what, line);
    exit(2);
}

static void out_stepper_motion(void)
{
    uint8_t reverse = 0;
    const uint32_t interval = stepper_profile_interval(&g_stepper, &g_stepper_cfg, &reverse);

    out_int(g_stepper.rate_q16);
    out_int(g_stepper.accel);
    out_int(g_stepper.saturated);
    out_int((int32_t)interval);
    out_int(reverse);
}

static void run_mpu(const char *kind, const long long *a)
{
    const mpu6050_cfg_t cfg = { (uint8_t)a[0], (uint8_t)a[1], (uint8_t)a[2], (uint8_t)a[3] };
    static const uint8_t shown[] = { MPU6050_PWR_MGMT_1, MPU6050_SMPLRT_DIV, MPU6050_CONFIG,
                                     MPU6050_GYRO_CONFIG, MPU6050_ACCEL_CONFIG };
    uint8_t i;

    fake_reset(strcmp(kind, "absent") != 0, strcmp(kind, "wrong_id") == 0 ? 0x70u : 0x68u);
    if (strcmp(kind, "forgetful") == 0) {
        fake.ignored_reg = MPU6050_ACCEL_CONFIG;
    } else if (strcmp(kind, "stuck") == 0) {
        fake.fail_rc = ROBOT_I2C_TIMEOUT;
    }
    out_int(mpu6050_init(&cfg));
    out_str(" regs");
    for (i = 0; i < sizeof shown; i++) {
        out_int(fake.reg[shown[i]]);
    }
    out_str(" log");
    for (i = 0; i < fake.log_n; i++) {
        printf(" %c:%02X:%u", fake.log_kind[i], fake.log_reg[i], fake.log_len[i]);
    }
}

static void run_burst(const long long *a)
{
    uint8_t raw[MPU6050_BURST_BYTES] = { 0 };
    mpu6050_sample_t sample;
    uint8_t i, busy = 0;
    int8_t rc;

    fake_reset(1, 0x68u);
    for (i = 0; i < MPU6050_BURST_BYTES; i++) {
        fake.reg[MPU6050_ACCEL_XOUT_H + i] = (uint8_t)a[i];
    }
    fake.busy_polls = 3;
    rc = mpu6050_start_burst(raw);
    while (rc == ROBOT_I2C_OK && robot_i2c_poll() == ROBOT_I2C_BUSY && busy < 100u) {
        busy++;
    }
    mpu6050_decode(raw, &sample);
    out_int(rc);
    out_int(busy);
    out_int(fake.log_n ? fake.log_reg[0] : -1);
    out_int(fake.log_n ? fake.log_len[0] : -1);
    for (i = 0; i < 3u; i++) {
        out_int(sample.accel[i]);
    }
    out_int(sample.temp);
    for (i = 0; i < 3u; i++) {
        out_int(sample.gyro[i]);
    }
}

int main(void)
{
    char line[2048];

    while (fgets(line, sizeof line, stdin)) {
        char cmd[32], kind[32] = "";
        long long a[ARGS_MAX];
        int n = 0, used = 0;
        const char *p = line;

        if (sscanf(p, "%31s%n", cmd, &used) != 1) {
            continue;
        }
        p += used;
        if (strcmp(cmd, "mpu") == 0) {
            if (sscanf(p, "%31s%n", kind, &used) != 1) {
                fail("mpu needs a kind", line);
            }
            p += used;
        }
        while (n < ARGS_MAX && sscanf(p, "%lld%n", &a[n], &used) == 1) {
            p += used;
            n++;
        }
        out_str(cmd);
        if (strcmp(cmd, "stepper_cfg") == 0 && n == 6) {
            g_stepper_cfg.accel_per_u = (uint32_t)a[0];
            g_stepper_cfg.u_frac = (int8_t)a[1];
            g_stepper_cfg.max_rate = (uint32_t)a[2];
            g_stepper_cfg.max_accel = (uint32_t)a[3];
            g_stepper_cfg.ts_us = (uint32_t)a[4];
            g_stepper_cfg.tick_hz = (uint32_t)a[5];
            stepper_profile_init(&g_stepper);
            out_str(" ok");
        } else if (strcmp(cmd, "stepper_update") == 0 && n == 1) {
            stepper_profile_update(&g_stepper, &g_stepper_cfg, (int32_t)a[0]);
            out_stepper_motion();
        } else if (strcmp(cmd, "stepper_brake") == 0 && n == 0) {
            out_int(stepper_profile_brake(&g_stepper, &g_stepper_cfg));
            out_stepper_motion();
        } else if (strcmp(cmd, "stepper_set") == 0 && n == 1) {
            uint8_t reverse = 0;
            g_stepper.rate_q16 = (int32_t)a[0];
            out_int((int32_t)stepper_profile_interval(&g_stepper, &g_stepper_cfg, &reverse));
            out_int(reverse);
        } else if (strcmp(cmd, "sharp_cfg") == 0 && n >= 6 && a[0] >= 2 && n == 6 + 2 * a[0]) {
            int i;
            g_sharp_cfg.cal_n = (uint8_t)a[0];
            for (i = 0; i < a[0]; i++) {
                g_cal_mv[i] = (uint16_t)a[6 + i];
                g_cal_um[i] = (int32_t)a[6 + a[0] + i];
            }
            g_sharp_cfg.cal_mv = g_cal_mv;
            g_sharp_cfg.cal_um = g_cal_um;
            g_sharp_cfg.min_um = (int32_t)a[1];
            g_sharp_cfg.max_um = (int32_t)a[2];
            g_sharp_cfg.median = (uint8_t)a[3];
            g_sharp_cfg.adc_bits = (uint8_t)a[4];
            g_sharp_cfg.vref_mv = (uint16_t)a[5];
            sharp_init(&g_sharp);
            out_str(" ok");
        } else if (strcmp(cmd, "sharp_update") == 0 && n == 1) {
            out_int(sharp_update(&g_sharp, &g_sharp_cfg, (uint16_t)a[0]));
            out_int(g_sharp.distance_um);
        } else if (strcmp(cmd, "sharp_curve") == 0 && n == 1) {
            out_int(sharp_distance_um(&g_sharp_cfg, (uint16_t)a[0]));
        } else if (strcmp(cmd, "measure_cfg") == 0 && n == 9) {
            g_measure_cfg.mode = (uint8_t)a[0];
            g_measure_cfg.wall_um = (int32_t)a[1];
            g_measure_cfg.um_per_step_q16 = (uint32_t)a[2];
            g_measure_cfg.accel_um_per_lsb_q8 = (int32_t)a[3];
            g_measure_cfg.imu_axis = (uint8_t)a[4];
            g_measure_cfg.k1_q16 = (uint16_t)a[5];
            g_measure_cfg.k2_q16 = (uint16_t)a[6];
            g_measure_cfg.ts_us = (uint32_t)a[7];
            measure_init(&g_measure, (int32_t)a[8]);
            out_str(" ok");
        } else if (strcmp(cmd, "measure_update") == 0 && n == 5) {
            const int16_t accel[3] = { (int16_t)a[2], (int16_t)a[3], (int16_t)a[4] };
            out_int(measure_update(&g_measure, &g_measure_cfg, (int32_t)a[0], (int32_t)a[1], accel));
        } else if (strcmp(cmd, "measure_odometry") == 0 && n == 1) {
            out_int(measure_odometry_y(&g_measure_cfg, (int32_t)a[0]));
        } else if (strcmp(cmd, "measure_range") == 0 && n == 1) {
            out_int(measure_range_y(&g_measure_cfg, (int32_t)a[0]));
        } else if (strcmp(cmd, "um_to_q") == 0 && n == 2) {
            out_int(measure_um_to_q((int32_t)a[0], (int8_t)a[1]));
        } else if (strcmp(cmd, "mpu") == 0 && n == 4) {
            run_mpu(kind, a);
        } else if (strcmp(cmd, "mpu_burst") == 0 && n == (int)MPU6050_BURST_BYTES) {
            run_burst(a);
        } else if (strcmp(cmd, "bench") == 0 && n == 0) {
            out_end();
            bench();
            continue;
        } else {
            fail("unknown command or wrong argument count", line);
        }
        out_end();
    }
    return 0;
}

#endif
