/*
 * The patrol robot (Example 1 of the paper, section 6; docs/robot.md).
 *
 * At power-up: the reset cause, a self-test of every device, the IMU's rest
 * bias; then, with nothing failed, one control period every ROBOT_TS_US:
 *   1. the sensors: the IMU burst started last period, the rangefinders' latest
 *      conversions (median-filtered), the step count;
 *   2. y (measure.h: rangefinder, odometry or both fused with the IMU) and the
 *      reference r, r', .., r^(n) of this period (reference.h);
 *   3. the generated controller's step (IT3_STEP);
 *   4. u -> acceleration -> velocity -> step rate (stepper_profile.h) -> the step timer;
 *   5. the fault checks (safety.h); a fault ends the run in a controlled stop;
 *   6. robot_status for the trace, and a TELEM frame every ROBOT_TELEMETRY_EVERY periods: on the
 *      UART, or with [radio] over the NRF24L01, which also brings the laptop's commands
 *      (radio_link.h; robot_command below).
 * No host is needed: the run starts by itself (or, with [radio] start = "command", on START) and
 * ends when the reference ends.
 */
#include <stdint.h>

#include "it3_hal.h"
#include "it3_controller_api.h"
#include "robot_hal.h"
#include "robot_config.h"
#include "measure.h"
#include "mpu6050.h"
#include "reference.h"
#include "safety.h"
#include "sharp.h"
#include "stepper_profile.h"
#include "telemetry.h"
#if ROBOT_RADIO
#include "it3_protocol.h"
#include "nrf24l01.h"
#include "param_image.h"
#include "radio_link.h"
#endif

#if ROBOT_REF_FRAC_0 < 20 || ROBOT_REF_FRAC_0 > 37 || ROBOT_EHAT1_FRAC < 20 || ROBOT_EHAT1_FRAC > 37
#error "q_to_um takes 20 .. 37 fractional bits"
#endif
#if ROBOT_TELEMETRY_EVERY % 2 != 0
#error "ROBOT_TELEMETRY_EVERY must be even: the obstacle rangefinder has the odd periods"
#endif

#define BIAS_SAMPLES 32u          /* IMU readings averaged at rest for the accelerometer's bias */
#define ORIGIN_SHIFT 7u           /* 2^7 rangefinder sweeps averaged at rest for odometry's origin */
#define ADC_WAIT_MS 20u           /* the self-test's bound on the first conversions */
#define IMU_EVERY (ROBOT_MEASUREMENT == MEASURE_FUSED ? 1u : 4u)   /* periods between IMU bursts */
#define GAP_SHIFT 5u              /* the lost-steps check low-passes odometry - rangefinder over 2^5 periods */
#define AMPLITUDE_ONE 0x10000L    /* SET_AMPLITUDE's scale 1.0 (Q16) */

/* ---- configuration from robot_config.h -------------------------------------------- */

static const stepper_profile_cfg_t k_drive = {
    ROBOT_ACCEL_PER_U_Q16, ROBOT_U_FRAC, ROBOT_MAX_STEP_RATE, ROBOT_MAX_ACCEL, ROBOT_TS_US, ROBOT_STEP_TICK_HZ,
};
static const mpu6050_cfg_t k_imu = { ROBOT_IMU_DLPF, ROBOT_IMU_ACCEL_FS, ROBOT_IMU_GYRO_FS, ROBOT_IMU_SAMPLE_DIV };
static const sharp_cfg_t k_range = {
    robot_range_cal_mv, robot_range_cal_um, ROBOT_RANGE_CAL_N, ROBOT_RANGE_MIN_UM, ROBOT_RANGE_MAX_UM,
    ROBOT_RANGE_MEDIAN, ROBOT_ADC_BITS, ROBOT_ADC_VREF_MV,
};
/* The obstacle rangefinder: the same curve; a reading is "far" only beyond the curve's span (an object
 * nearer than the position window is exactly what it looks for). */
static const sharp_cfg_t k_obstacle = {
    robot_range_cal_mv, robot_range_cal_um, ROBOT_RANGE_CAL_N, 0, ROBOT_RANGE_MAX_UM,
    ROBOT_RANGE_MEDIAN, ROBOT_ADC_BITS, ROBOT_ADC_VREF_MV,
};
static const measure_cfg_t k_measure = {
    ROBOT_MEASUREMENT, ROBOT_WALL_UM, ROBOT_UM_PER_STEP_Q16, ROBOT_IMU_ACCEL_UM_PER_LSB_Q8, ROBOT_IMU_AXIS,
    ROBOT_FUSED_K1_Q16, ROBOT_FUSED_K2_Q16, ROBOT_TS_US,
};

/* ---- state ------------------------------------------------------------------------ */

robot_status_t robot_status;      /* the period's outcome: telemetry and the virtual robot's trace */

static IT3_STATE_T g_ctl;
static IT3_INPUTS_T g_in;
static IT3_OUTPUTS_T g_out;
static safety_t g_safety;
static stepper_profile_t g_drive;
static sharp_t g_range, g_obstacle;
static measure_t g_measure;
static robot_extra_t g_extra;
static uint8_t g_imu_raw[MPU6050_BURST_BYTES];
static mpu6050_sample_t g_imu;
static int32_t g_odometry_origin_um;  /* the rangefinder's y at boot: odometry counts from there */
static int32_t g_gap_um;              /* odometry y - rangefinder y, low-passed (the rangefinder's noise) */
static uint32_t g_overflows;
static uint32_t g_run_start;          /* the period the run started in: the reference's period 0 */
static uint8_t g_start;               /* START came (READY): the run starts with the next period */
static int32_t g_amplitude_q16 = AMPLITUDE_ONE;   /* the reference's scale (SET_AMPLITUDE) */

/* ---- helpers ----------------------------------------------------------------------- */

/* A controller number (frac fractional bits, 20 .. 37) in micrometres, within 2 um: q 10^6 / 2^frac =
 * q 15625 / 2^(frac - 6), in two 32-bit halves q = hi 2^14 + lo (|hi| < 2^17, 0 <= lo < 2^14). */
static int32_t q_to_um(int32_t q, int8_t frac)
{
    const int32_t hi = q >> 14, lo = q & 0x3FFF;
    const int8_t shift = (int8_t)(frac - 6);
    return ((hi * 15625L) >> (shift - 14)) + ((lo * 15625L) >> shift);
}

/* Both wheels' microsteps, summed: their mean in half microsteps (halving it here would round a
 * one-step difference between the wheels away, a bias of up to half a microstep). */
static int32_t steps_of_both(void)
{
    return robot_stepper_position(0) + robot_stepper_position(1);
}

static void drive(const stepper_profile_t *p)
{
    uint8_t reverse;
    const uint32_t interval = stepper_profile_interval(p, &k_drive, &reverse);
    uint8_t ch;
    for (ch = 0; ch < ROBOT_STEPPERS; ch++) robot_stepper_command(ch, interval, reverse);
}

static void stop_drivers(void)
{
    uint8_t ch;
    for (ch = 0; ch < ROBOT_STEPPERS; ch++) robot_stepper_command(ch, 0u, 0u);
    robot_stepper_enable(0u);
}

/* r * a / 2^16 for a in Q16 (0 .. 4.0), in 32-bit products: r = rh 2^16 + rl, a = ah 2^16 + al. */
static int32_t scaled(int32_t r, int32_t a)
{
    const int32_t rh = r >> 16, ah = a >> 16;
    const uint32_t rl = (uint32_t)r & 0xFFFFu, al = (uint32_t)a & 0xFFFFu;
    return rh * a + (int32_t)rl * ah + (int32_t)((rl * al) >> 16);
}

static void start_run(uint32_t first_period)
{
    g_run_start = first_period;
    robot_status.state = ROBOT_STATE_RUNNING;
    (void)mpu6050_start_burst(g_imu_raw);
}

#if ROBOT_RADIO
static uint32_t magnitude(int32_t v)
{
    return v < 0 ? 0u - (uint32_t)v : (uint32_t)v;
}

/* The radio slot of an even period: the commands, then the answer or (telemetry periods) TELEM. */
static void radio_slot(uint8_t with_telemetry)
{
    it3rp_telem_t t;
    int32_t theta_max = 0;            /* the theta_a of the largest magnitude */
    uint8_t i;
    param_image_slot_begin();
    if (!with_telemetry) {
        radio_link_slot(0);
        param_image_slot_end();
        return;
    }
    for (i = 0; i < ROBOT_THETA_A_COUNT; i++) {
        const int32_t v = g_ctl.param_hi[ROBOT_THETA_A_OFFSET + i];
        if (magnitude(v) > magnitude(theta_max)) theta_max = v;
    }
    t.period = robot_status.period;
    t.r_um = robot_status.r_um;
    t.y_um = robot_status.y_um;
    t.u_mN = robot_status.u_mN;
    t.e1hat_um = q_to_um(g_ctl.c0_ehat[0], ROBOT_EHAT1_FRAC);
    t.theta_a_max_f16 = it3rp_f16_of_fixed(theta_max, ROBOT_THETA_A_FRAC);
    t.ja_hat_f16 = ROBOT_JA_COUNT ? it3rp_f16_of_fixed(g_ctl.param_hi[ROBOT_JA_OFFSET], ROBOT_JA_FRAC) : 0u;
    t.delta_hat_f16 = ROBOT_DELTA_COUNT ? it3rp_f16_of_fixed(g_ctl.param_hi[ROBOT_DELTA_OFFSET], ROBOT_DELTA_FRAC) : 0u;
    t.rate = robot_status.rate;
    t.faults = (uint16_t)(robot_status.faults & IT3RP_TELEM_FAULTS_MAX);
    t.misses = robot_status.misses;
    radio_link_slot(&t);
    robot_status.telemetry_sent = radio_link_counters()->telemetry;
    param_image_slot_end();
}

/* The laptop's commands (docs/radio.md).  START and SET_AMPLITUDE only while READY; the learned
 * parameters are read at any time (from the snapshot) and written only while the controller is not
 * running.  0: no answer yet (a read of bytes not exported yet). */
uint8_t robot_command(const it3rp_msg_t *c, it3rp_msg_t *answer)
{
    const uint8_t state = robot_status.state;
    const uint8_t idle = state != ROBOT_STATE_RUNNING && state != ROBOT_STATE_STOPPING;
    const it3rp_param_t *p = &c->body.param;
    uint8_t status = IT3P_ACK_OK;
    switch (c->type) {
    case IT3RP_START:
        if (state == ROBOT_STATE_READY) g_start = 1u;
        else status = IT3P_ACK_BAD_STATE;
        break;
    case IT3RP_STOP:
        /* the controlled stop; from READY, at rest, it ends (DONE) in the next period */
        if (state == ROBOT_STATE_RUNNING || state == ROBOT_STATE_READY) robot_status.state = ROBOT_STATE_STOPPING;
        else status = IT3P_ACK_BAD_STATE;
        break;
    case IT3RP_SET_AMPLITUDE:
        if (state == ROBOT_STATE_READY) g_amplitude_q16 = (int32_t)c->body.amplitude_q16;
        else status = IT3P_ACK_BAD_STATE;
        break;
    case IT3RP_PARAM_READ:
        status = param_image_read(&g_ctl, p->offset, p->len, answer->body.param.data);
        if (status == PARAM_IMAGE_NOT_YET) return 0u;
        if (status == IT3P_ACK_OK) {
            answer->type = IT3RP_PARAM_DATA;
            answer->body.param.offset = p->offset;
            answer->body.param.len = p->len;
            return 1u;
        }
        break;
    case IT3RP_PARAM_WRITE:
        status = idle ? param_image_write(p->offset, p->len, p->data) : IT3P_ACK_BAD_STATE;
        break;
    case IT3RP_PARAM_COMMIT:
        status = idle ? param_image_commit(&g_ctl) : IT3P_ACK_BAD_STATE;
        break;
    default:
        status = IT3P_ACK_UNKNOWN_TYPE;
        break;
    }
    answer->type = IT3RP_ACK;
    answer->body.ack.acked_type = c->type;
    answer->body.ack.acked_seq = c->seq;
    answer->body.ack.status = status;
    return 1u;
}
#else
static uint16_t g_telem_seq;

static void send_telemetry(void)
{
    if (telemetry_send(g_telem_seq, &robot_status, &g_extra)) {
        g_telem_seq++;
    } else if (g_extra.dropped < 0xFFFFu) {
        g_extra.dropped++;
    }
}
#endif

/* ---- boot ---------------------------------------------------------------------------- */

/* The first conversions of the rangefinders, bounded; 0 when they did not come. */
static uint8_t wait_rangefinders(void)
{
    const uint32_t per_ms = hal_cpu_hz() / 1000u;
    const uint32_t t0 = hal_cycles();
    uint16_t counts;
    uint8_t seen = 0u;
    while ((uint32_t)(hal_cycles() - t0) < ADC_WAIT_MS * per_ms) {
        if (robot_adc_latest(ROBOT_ADC_RANGE_CH, &counts)) {
            seen = 1u;
            (void)sharp_update(&g_range, &k_range, counts);
        }
        robot_adc_sweep();
        if (seen && g_range.count >= ROBOT_RANGE_MEDIAN) return 1u;
    }
    return seen;
}

/* The rangefinder's y at rest, averaged over 2^ORIGIN_SHIFT conversions (one reading's noise is about a
 * centimetre at a metre; odometry's absolute position is only as good as this). */
static int32_t origin_um(void)
{
    const uint32_t per_ms = hal_cpu_hz() / 1000u;
    uint32_t sum = 0u, t0 = hal_cycles();
    uint16_t counts, n = 0u;
    while (n < (1u << ORIGIN_SHIFT) && (uint32_t)(hal_cycles() - t0) < 4u * ADC_WAIT_MS * per_ms) {
        if (robot_adc_latest(ROBOT_ADC_RANGE_CH, &counts)) {
            sum += counts;
            n++;
        }
        robot_adc_sweep();                       /* the next sweep once this one has ended */
        robot_watchdog_kick();
    }
    if (n == 0u) return measure_range_y(&k_measure, g_range.distance_um);
    /* the mean count + 1/2: code k stands for inputs in [k, k + 1) LSB; the noise dithers the mean */
    return measure_range_y(&k_measure, sharp_distance_um(&k_range, (uint16_t)(((2u * sum + n) * ROBOT_ADC_VREF_MV
                                                                                 / (2u * n)) >> ROBOT_ADC_BITS)));
}

/* The accelerometer's reading at rest along the drive axis (the robot stands still at boot). */
static int8_t imu_bias(int32_t *bias)
{
    int32_t sum = 0;
    uint8_t i;
    for (i = 0; i < BIAS_SAMPLES; i++) {
        int8_t rc = robot_i2c_read_reg(MPU6050_ADDR, MPU6050_ACCEL_XOUT_H, g_imu_raw, MPU6050_BURST_BYTES);
        if (rc != ROBOT_I2C_OK) return rc;
        mpu6050_decode(g_imu_raw, &g_imu);
        sum += g_imu.accel[ROBOT_IMU_AXIS];
        robot_watchdog_kick();
    }
    *bias = sum / (int32_t)BIAS_SAMPLES;
    return ROBOT_I2C_OK;
}

/* Every device checked once; the faults found are latched. */
static void self_test(void)
{
    int32_t bias = 0;
    uint16_t counts;
    if (mpu6050_init(&k_imu) != MPU6050_OK || imu_bias(&bias) != ROBOT_I2C_OK)
        safety_raise(&g_safety, (uint16_t)(ROBOT_FAULT_IMU | ROBOT_FAULT_SELFTEST));
    if (!wait_rangefinders() || g_range.out_of_range)
        safety_raise(&g_safety, (uint16_t)(ROBOT_FAULT_RANGE | ROBOT_FAULT_SELFTEST));
#if ROBOT_OBSTACLE_UM > 0
    if (!robot_adc_latest(ROBOT_ADC_OBSTACLE_CH, &counts))
        safety_raise(&g_safety, (uint16_t)(ROBOT_FAULT_OBSTACLE | ROBOT_FAULT_SELFTEST));
#else
    (void)counts;
#endif
    measure_init(&g_measure, bias);
    g_odometry_origin_um = origin_um();
}

/* ---- one period ------------------------------------------------------------------------ */

/* The sensors of period k.  Besides the position rangefinder, read every period, the loads take turns
 * so that no period carries two of them (together they would crowd the AVR's 2.5 ms): the obstacle
 * rangefinder in the odd periods, the IMU in periods 2 mod 4 (every period when y is fused with
 * it), the telemetry in periods 0 mod ROBOT_TELEMETRY_EVERY (even).  Each check counts its own
 * periods. */
static void read_sensors(uint32_t k)
{
    uint16_t counts;
    if (k % IMU_EVERY == IMU_EVERY / 2u) {
        int8_t imu = robot_i2c_poll();              /* the burst started IMU_EVERY periods ago */
        if (imu == ROBOT_I2C_BUSY) robot_i2c_abort();
        if (imu == ROBOT_I2C_OK) mpu6050_decode(g_imu_raw, &g_imu);
        safety_check(&g_safety, SAFETY_IMU, imu != ROBOT_I2C_OK);
        if (mpu6050_start_burst(g_imu_raw) != ROBOT_I2C_OK) robot_i2c_abort();
    }

    if (robot_adc_latest(ROBOT_ADC_RANGE_CH, &counts)) {    /* the sweep started last period */
        safety_check(&g_safety, SAFETY_RANGE, sharp_update(&g_range, &k_range, counts));
    } else {
        safety_check(&g_safety, SAFETY_RANGE, 1u);  /* no conversion: a stuck ADC */
    }
#if ROBOT_OBSTACLE_UM > 0
    if ((k & 1u) && robot_adc_latest(ROBOT_ADC_OBSTACLE_CH, &counts)) {
        uint8_t far = sharp_update(&g_obstacle, &k_obstacle, counts);
        safety_check(&g_safety, SAFETY_OBSTACLE, !far && g_obstacle.distance_um < (int32_t)ROBOT_OBSTACLE_UM);
    }
#endif
    robot_adc_sweep();                                      /* for the next period */
}

static void control(uint32_t run_k)
{
    int32_t r[ROBOT_REF_N];
    const int32_t both = steps_of_both();
    const int32_t odometry = g_odometry_origin_um + measure_odometry_y(&k_measure, both) / 2;
    const int32_t ranged = measure_range_y(&k_measure, g_range.distance_um);
    /* y as configured: odometry's and the rangefinder's are formed above for the lost-steps check */
    const int32_t y = ROBOT_MEASUREMENT == MEASURE_ODOMETRY ? odometry
                      : ROBOT_MEASUREMENT == MEASURE_RANGE ? ranged
                      : measure_update(&g_measure, &k_measure, g_range.distance_um, both / 2, g_imu.accel);
    uint8_t j;
    g_gap_um += (odometry - ranged - g_gap_um) / (1L << GAP_SHIFT);
    safety_check(&g_safety, SAFETY_LOST_STEPS, g_gap_um > (int32_t)ROBOT_LOST_STEPS_UM ||
                                               g_gap_um < -(int32_t)ROBOT_LOST_STEPS_UM);
    reference_eval(run_k, r);
    if (g_amplitude_q16 != AMPLITUDE_ONE) {
        for (j = 0; j < ROBOT_REF_N; j++) r[j] = scaled(r[j], g_amplitude_q16);
    }
    g_in.y[0] = measure_um_to_q(y, ROBOT_Y_FRAC);
    for (j = 0; j < ROBOT_REF_N; j++) g_in.ref[j] = r[j];
    IT3_STEP(&g_ctl, &g_in, &g_out);
    stepper_profile_update(&g_drive, &k_drive, g_out.u[0]);
    drive(&g_drive);

    robot_status.r_um = q_to_um(r[0], ROBOT_REF_FRAC_0);
    robot_status.y_um = y;
    robot_status.u_mN = (int32_t)(((g_out.u[0] >> (ROBOT_U_FRAC - 10)) * 1000L) >> 10);
    g_extra.odometry_um = odometry;
    g_extra.range_um = g_range.distance_um;
    g_extra.accel_x = g_imu.accel[ROBOT_IMU_AXIS];
    if (IT3_OVERFLOWS(&g_ctl) != g_overflows) {
        g_overflows = IT3_OVERFLOWS(&g_ctl);
        safety_raise(&g_safety, ROBOT_FAULT_OVERFLOW);
    }
}

/* One period of whatever state the robot is in. */
static void period(uint32_t k)
{
    switch (robot_status.state) {
    case ROBOT_STATE_RUNNING:
        read_sensors(k);
        control(k - g_run_start);
        if (safety_must_stop(&g_safety)) {
#if ROBOT_ON_FAULT == ROBOT_ON_FAULT_DISABLE
            stop_drivers();
            robot_status.state = ROBOT_STATE_STOPPED;
#else
            robot_status.state = ROBOT_STATE_STOPPING;
#endif
        } else if (k - g_run_start + 1u >= (uint32_t)ROBOT_REF_END_PERIODS) {
            robot_status.state = ROBOT_STATE_STOPPING;   /* the reference ended */
        }
        break;
    case ROBOT_STATE_STOPPING:
        if (stepper_profile_brake(&g_drive, &k_drive)) {
            stop_drivers();
            robot_status.state = safety_must_stop(&g_safety) ? ROBOT_STATE_STOPPED : ROBOT_STATE_DONE;
        } else {
            drive(&g_drive);
        }
        break;
    default:                                         /* ready, stopped or done: only telemetry */
        break;
    }
    robot_status.rate = g_drive.rate_q16 / 65536L;
}

int main(void)
{
    hal_sched_t sched;
    uint32_t k = 0;
    uint32_t period_cycles;
    uint8_t cause;

    hal_init();
    period_cycles = (hal_cpu_hz() / 1000000u) * (uint32_t)ROBOT_TS_US;
    cause = robot_reset_cause();
    safety_init(&g_safety, ROBOT_FAULT_PERIODS);
#if ROBOT_RADIO
    robot_spi_init();                                /* before the watchdog: up to 100 ms with no radio */
    if (radio_link_init() != NRF24L01_OK) safety_raise(&g_safety, (uint16_t)(ROBOT_FAULT_RADIO | ROBOT_FAULT_SELFTEST));
#endif
    robot_watchdog_start();
    robot_stepper_init();
    robot_i2c_init();
    robot_adc_start((uint8_t)((1u << ROBOT_ADC_RANGE_CH) | (ROBOT_OBSTACLE_UM > 0 ? 1u << ROBOT_ADC_OBSTACLE_CH : 0u)));
    sharp_init(&g_range);
    sharp_init(&g_obstacle);
    stepper_profile_init(&g_drive);
    robot_status.state = ROBOT_STATE_BOOT;
    if (cause & ROBOT_RESET_WATCHDOG) safety_raise(&g_safety, ROBOT_FAULT_WATCHDOG);
    self_test();
    robot_watchdog_kick();
    IT3_INIT(&g_ctl);
    g_overflows = IT3_OVERFLOWS(&g_ctl);
#if ROBOT_RADIO
    param_image_init(&g_ctl);                        /* a PARAM_READ that does not start at 0 reads this */
#endif
    if (safety_must_stop(&g_safety)) {
        robot_status.state = ROBOT_STATE_STOPPED;    /* the drivers were never enabled */
    } else {
        robot_stepper_enable(1u);                    /* holding at rest from here */
        if (ROBOT_START_ON_COMMAND) robot_status.state = ROBOT_STATE_READY;
        else start_run(0u);
    }
    robot_status.faults = g_safety.faults;
#if ROBOT_RADIO
    radio_slot(1u);
#else
    send_telemetry();
#endif

    hal_sched_start(&sched, hal_cycles(), period_cycles);
    for (;;) {
        uint32_t t0, work;
        uint8_t controlling;
        if (!hal_sched_poll(&sched, hal_cycles())) continue;
        t0 = hal_cycles();
        if (g_start && robot_status.state == ROBOT_STATE_READY) start_run(k);    /* START came last period */
        /* the deadline is the control's: a period of READY, DONE or STOPPED may overrun (a PARAM_COMMIT
         * takes ~6 ms on the AVR) without a miss, and is not the longest period's work */
        controlling = robot_status.state == ROBOT_STATE_RUNNING || robot_status.state == ROBOT_STATE_STOPPING;
        period(k);
        robot_status.faults = g_safety.faults;
#if ROBOT_RADIO
        if ((k & 1u) == 0u) radio_slot(k % (uint32_t)ROBOT_TELEMETRY_EVERY == 0u);
#else
        if (k % (uint32_t)ROBOT_TELEMETRY_EVERY == 0u) send_telemetry();
#endif
        robot_watchdog_kick();
        work = hal_cycles() - t0;
        if (controlling && work > robot_status.work_cycles_max) robot_status.work_cycles_max = work;
        if (controlling && (sched.missed || work > period_cycles)) {   /* it overran, or one was skipped */
            if (robot_status.misses < 0xFFFFu) robot_status.misses++;
            safety_raise(&g_safety, ROBOT_FAULT_DEADLINE);
        }
        sched.missed = 0u;
        k++;
        robot_status.period = k;                     /* last: a reader sees a whole period */
    }
}
