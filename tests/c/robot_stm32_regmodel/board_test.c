/*
 * Unit tests of firmware/apps/patrol_robot/boards/stm32f1/robot_board_stm32f1.c (built unchanged
 * with -DROBOT_REG_MODEL) against the register model of regmodel.h.
 *
 *   board_test CASE     runs one case (a fresh process: the board's static state starts clean),
 *                       prints "PASS CASE" or one "FAIL CASE: line N: ..." per failed check; exit 0 / 1
 *   board_test --list   the case names
 *
 * Every case also fails on any error the model counted (an unexpected register, a clock off, an
 * I2C sequence out of order...).  tests/test_robot_stm32_board.py runs them all.
 */
#include <stdio.h>
#include <string.h>

#include "robot_hal.h"
#include "regmodel.h"

#include "../c_test.h"

#define HCLK        72000000u
#define LEFT        0u
#define RIGHT       1u
#define PIN_EN      5u
#define PIN_SCL     6u
#define PIN_SDA     7u
#define PIN_STEP(c) (12u + (c))
#define PIN_DIR(c)  (14u + (c))
#define MAX_RISES   4096u
#define NONE        UINT64_MAX
#define CSR_PIN     (1u << 26)
#define CSR_POR     (1u << 27)
#define CSR_SFT     (1u << 28)
#define CSR_IWDG    (1u << 29)
#define CSR_WWDG    (1u << 30)
#define CSR_LPWR    (1u << 31)


/* ---- time and pins ------------------------------------------------------------------------------- */

static uint64_t us(uint64_t n) { return regmodel_us_to_cycles(n); }

static uint64_t now(void)
{
    regmodel_sync();
    return regmodel.now;
}

static long to_us(uint64_t cycles) { return (long)(cycles / (regmodel.hclk / 1000000u)); }

/*
 * Step timing tolerances.  A pulse rises at its compare plus the ISR's latency; the latency varies
 * by the model's access granularity and by another ISR (the other channel's pulse, an ADC EOC)
 * running first: SPACING_JITTER.  The first pulse after a command also includes the command's own
 * accesses after it read the counter: FIRST_LATENCY.
 */
#define SPACING_JITTER  us(2)      /* the ADC ISR ahead: ~1.6 us in the model */
#define FIRST_LATENCY   (60u * REGMODEL_ACCESS_CYCLES + 24u)
#define PULSE_MIN       us(2)
#define PULSE_MAX       us(5)

static unsigned edges(unsigned pin, uint8_t level, uint64_t t0, uint64_t t1, uint64_t *out, unsigned max)
{
    unsigned i, n = 0u;
    for (i = 0u; i < regmodel.gpio.n_edges; i++) {
        const regmodel_edge_t *e = &regmodel.gpio.edges[i];
        if (e->pin != pin || e->level != level || e->t < t0 || e->t >= t1) continue;
        if (n < max && out) out[n] = e->t;
        n++;
    }
    return n;
}

/* The pin's level right after time t. */
static int level_at(unsigned pin, uint64_t t)
{
    unsigned i;
    int level = -1;
    for (i = 0u; i < regmodel.gpio.n_edges; i++) {
        const regmodel_edge_t *e = &regmodel.gpio.edges[i];
        if (e->pin != pin) continue;
        if (e->t <= t) {
            level = e->level;
        } else {
            if (level < 0) level = !e->level;
            break;
        }
    }
    return level < 0 ? regmodel.gpio.level[pin] : level;
}

static uint64_t edge_after(unsigned pin, uint64_t t)
{
    unsigned i;
    for (i = 0u; i < regmodel.gpio.n_edges; i++)
        if (regmodel.gpio.edges[i].pin == pin && regmodel.gpio.edges[i].t > t) return regmodel.gpio.edges[i].t;
    return NONE;
}

static uint64_t edge_before(unsigned pin, uint64_t t)
{
    unsigned i;
    uint64_t last = 0u;
    for (i = 0u; i < regmodel.gpio.n_edges; i++)
        if (regmodel.gpio.edges[i].pin == pin && regmodel.gpio.edges[i].t < t) last = regmodel.gpio.edges[i].t;
    return last;
}

static uint64_t dist(uint64_t a, uint64_t b) { return a > b ? a - b : b - a; }

/*
 * The pulses of channel ch in t[0..n): STEP high PULSE_MIN..PULSE_MAX, DIR at dir_level (any when
 * dir_level < 0) and unchanged from 2 us before to 2 us after each rise (the drivers' setup and hold).
 */
static void check_pulses(unsigned ch, const uint64_t *t, unsigned n, int dir_level)
{
    unsigned i;
    for (i = 0u; i < n; i++) {
        uint64_t fall = edge_after(PIN_STEP(ch), t[i]);
        CHECK(fall != NONE && fall - t[i] >= PULSE_MIN && fall - t[i] <= PULSE_MAX,
              "channel %u pulse %u: high %ld us", ch, i, fall == NONE ? -1L : to_us(fall - t[i]));
        CHECK(dir_level < 0 || level_at(PIN_DIR(ch), t[i]) == dir_level, "channel %u pulse %u: DIR %d, want %d",
              ch, i, level_at(PIN_DIR(ch), t[i]), dir_level);
        CHECK(t[i] - edge_before(PIN_DIR(ch), t[i]) > us(2) && edge_after(PIN_DIR(ch), t[i]) > t[i] + us(2),
              "channel %u pulse %u: DIR changed within 2 us of the STEP rise", ch, i);
    }
}

/* Pulse i+1 comes interval_us after pulse i, for all of t[from..n). */
static void check_spacing(unsigned ch, const uint64_t *t, unsigned from, unsigned n, uint32_t interval_us)
{
    unsigned i;
    for (i = from + 1u; i < n; i++)
        CHECK(dist(t[i] - t[i - 1u], us(interval_us)) <= SPACING_JITTER,
              "channel %u: pulses %u..%u %ld us apart, want %u", ch, i - 1u, i, to_us(t[i] - t[i - 1u]),
              (unsigned)interval_us);
}

/* The first pulse interval_us after the command issued at t_cmd: at the tick the command read plus
 * the interval (so up to one tick early) and the latency. */
static void check_first(unsigned ch, uint64_t first, uint64_t t_cmd, uint32_t interval_us)
{
    CHECK(first + us(1) >= t_cmd + us(interval_us) && first <= t_cmd + us(interval_us) + FIRST_LATENCY,
          "channel %u: first pulse %ld us after the command, want %u", ch, to_us(first - t_cmd), (unsigned)interval_us);
}

static void reset72(void)
{
    regmodel_reset(HCLK, REGMODEL_CFGR_72MHZ, CSR_POR | CSR_PIN);
}

/* ---- steppers ---------------------------------------------------------------------------------------- */

static void case_step_init(void)
{
    unsigned pin;
    uint32_t cnt0;
    reset72();
    robot_stepper_init();
    regmodel_sync();
    for (pin = 12u; pin <= 15u; pin++) {
        uint32_t mode = regmodel_pin_mode(1, pin);
        CHECK((mode & 3u) != 0u && (mode >> 2) == 0u, "PB%u mode 0x%X: not a push-pull output", pin, (unsigned)mode);
        CHECK(regmodel.gpio.level[pin] == 0u, "PB%u high after init", pin);
    }
    CHECK((regmodel_pin_mode(1, PIN_EN) & 3u) != 0u && (regmodel_pin_mode(1, PIN_EN) >> 2) == 0u,
          "EN (PB5) not a push-pull output");
    CHECK(regmodel.gpio.level[PIN_EN] == 1u, "EN low after init: drivers enabled");
    CHECK(edges(PIN_EN, 0u, 0u, NONE, NULL, 0u) == 0u, "EN went low during init");
    CHECK(regmodel.nvic_iser0 & (1u << 28), "TIM2 interrupt not enabled in the NVIC");
    CHECK(regmodel.tim2.ccer == 0u, "TIM2 CCER 0x%X: outputs enabled (PA0/PA1 are the ADC's)",
          (unsigned)regmodel.tim2.ccer);
    cnt0 = regmodel.tim2.cnt;
    regmodel_run_us(1000u);
    CHECK(dist((regmodel.tim2.cnt - cnt0) & 0xFFFFu, ROBOT_STEP_TICK_HZ / 1000u) <= 1u,
          "TIM2 counted %u in 1 ms, want %u", (unsigned)((regmodel.tim2.cnt - cnt0) & 0xFFFFu),
          (unsigned)(ROBOT_STEP_TICK_HZ / 1000u));
    regmodel_run_us(10000u);
    CHECK(edges(PIN_STEP(LEFT), 1u, 0u, NONE, NULL, 0u) + edges(PIN_STEP(RIGHT), 1u, 0u, NONE, NULL, 0u) == 0u,
          "pulses without a command");
    CHECK(regmodel.tim2.isr_calls == 0u, "%u TIM2 interrupts without a command", regmodel.tim2.isr_calls);
    CHECK(robot_stepper_position(LEFT) == 0 && robot_stepper_position(RIGHT) == 0, "positions not 0");
}

static void case_step_en_polarity(void)
{
    reset72();
    robot_stepper_init();
    robot_stepper_enable(1u);
    regmodel_sync();
    CHECK(regmodel.gpio.level[PIN_EN] == 0u, "enable(1): EN high, want low (active low)");
    robot_stepper_enable(0u);
    regmodel_sync();
    CHECK(regmodel.gpio.level[PIN_EN] == 1u, "enable(0): EN low, want high");
    robot_stepper_enable(1u);
    regmodel_sync();
    CHECK(regmodel.gpio.level[PIN_EN] == 0u, "enable(1) again: EN high");
    CHECK(edges(PIN_EN, 0u, 0u, NONE, NULL, 0u) == 2u, "EN fell %u times, want 2 (the two enables)",
          edges(PIN_EN, 0u, 0u, NONE, NULL, 0u));
}

/* Both channels at their own intervals, forwards or backwards. */
static void run_both(uint8_t reverse)
{
    static uint64_t tl[MAX_RISES], tr[MAX_RISES];
    uint64_t t0l, t0r, t1;
    unsigned nl, nr;
    int32_t sign = reverse ? -1 : 1;
    reset72();
    robot_stepper_init();
    robot_stepper_enable(1u);
    t0l = now();
    robot_stepper_command(LEFT, 500u, reverse);
    t0r = now();
    robot_stepper_command(RIGHT, 700u, reverse);
    regmodel_run_us(30200u);
    t1 = now();
    nl = edges(PIN_STEP(LEFT), 1u, t0l, t1, tl, MAX_RISES);
    nr = edges(PIN_STEP(RIGHT), 1u, t0r, t1, tr, MAX_RISES);
    CHECK(nl == 60u, "left: %u pulses in 30.2 ms at 500 us, want 60", nl);
    CHECK(nr == 43u, "right: %u pulses in 30.2 ms at 700 us, want 43", nr);
    if (nl == 0u || nr == 0u) return;
    check_first(LEFT, tl[0], t0l, 500u);
    check_first(RIGHT, tr[0], t0r, 700u);
    check_spacing(LEFT, tl, 0u, nl, 500u);
    check_spacing(RIGHT, tr, 0u, nr, 700u);
    /* DIR high = forward on the left; the right motor is mirrored: low = forward */
    check_pulses(LEFT, tl, nl, reverse ? 0 : 1);
    check_pulses(RIGHT, tr, nr, reverse ? 1 : 0);
    CHECK(robot_stepper_position(LEFT) == sign * (int32_t)nl, "left position %ld, want %ld",
          (long)robot_stepper_position(LEFT), (long)(sign * (int32_t)nl));
    CHECK(robot_stepper_position(RIGHT) == sign * (int32_t)nr, "right position %ld, want %ld",
          (long)robot_stepper_position(RIGHT), (long)(sign * (int32_t)nr));
}

static void case_step_forward(void) { run_both(0u); }
static void case_step_reverse(void) { run_both(1u); }

/* Intervals beyond 16 bits (and at the edge) on the left, one more on the right meanwhile. */
static void case_step_long_intervals(void)
{
    static const uint32_t intervals[] = {65535u, 65536u, 65537u, 100000u, 150000u};
    static uint64_t t[MAX_RISES];
    uint64_t t0r, ta, tb;
    unsigned i, n, total = 0u;
    reset72();
    robot_stepper_init();
    t0r = now();
    robot_stepper_command(RIGHT, 131073u, 0u);
    for (i = 0u; i < sizeof intervals / sizeof intervals[0]; i++) {
        ta = now();
        robot_stepper_command(LEFT, intervals[i], 0u);
        regmodel_run_us(3u * intervals[i] + intervals[i] / 2u);
        tb = now();
        n = edges(PIN_STEP(LEFT), 1u, ta, tb, t, MAX_RISES);
        CHECK(n == 3u, "interval %u: %u pulses in 3.5 intervals, want 3", (unsigned)intervals[i], n);
        if (n == 0u) continue;
        total += n;
        check_first(LEFT, t[0], ta, intervals[i]);
        check_spacing(LEFT, t, 0u, n, intervals[i]);
        robot_stepper_command(LEFT, 0u, 0u);
        regmodel_run_us(1000u);
    }
    CHECK(robot_stepper_position(LEFT) == (int32_t)total, "left position %ld, want %u",
          (long)robot_stepper_position(LEFT), total);
    n = edges(PIN_STEP(RIGHT), 1u, t0r, now(), t, MAX_RISES);
    CHECK(n == (unsigned)((now() - t0r) / us(131073u)), "right: %u pulses at 131073 us in %ld us", n,
          to_us(now() - t0r));
    if (n > 0u) {
        check_first(RIGHT, t[0], t0r, 131073u);
        check_spacing(RIGHT, t, 0u, n, 131073u);
    }
}

static void case_step_min_clamp(void)
{
    static uint64_t t[MAX_RISES];
    uint64_t t0;
    unsigned n;
    reset72();
    robot_stepper_init();
    t0 = now();
    robot_stepper_command(LEFT, 10u, 0u);
    robot_stepper_command(RIGHT, 1u, 1u);
    regmodel_run_us(5050u);
    n = edges(PIN_STEP(LEFT), 1u, t0, now(), t, MAX_RISES);
    CHECK(n == 5000u / ROBOT_STEP_MIN_TICKS, "left: %u pulses in 5 ms, want %u", n, 5000u / ROBOT_STEP_MIN_TICKS);
    check_spacing(LEFT, t, 0u, n, ROBOT_STEP_MIN_TICKS);
    check_pulses(LEFT, t, n, 1);
    n = edges(PIN_STEP(RIGHT), 1u, t0, now(), t, MAX_RISES);
    CHECK(n == 5000u / ROBOT_STEP_MIN_TICKS, "right: %u pulses in 5 ms, want %u", n, 5000u / ROBOT_STEP_MIN_TICKS);
    check_spacing(RIGHT, t, 0u, n, ROBOT_STEP_MIN_TICKS);
    check_pulses(RIGHT, t, n, 1);
    CHECK(robot_stepper_position(RIGHT) == -(int32_t)n, "right position %ld, want -%u",
          (long)robot_stepper_position(RIGHT), n);
}

/* ---- a new command while running (robot_hal.h): the next pulse one new interval after the last
 * pulse, at least ROBOT_STEP_MIN_TICKS after the command, in the new direction ---------------------- */

#define MIN_US ROBOT_STEP_MIN_TICKS          /* ticks are microseconds */
#define US72(n) ((uint64_t)(n) * (HCLK / 1000000u))   /* us() before the model is reset: cycles at 72 MHz */

typedef struct {
    uint64_t t0;                             /* the first command (forwards at `from`) */
    uint64_t last;                           /* the last rise before the command */
    uint64_t tc, tc_end;                     /* the command called, returned */
    unsigned n_before;                       /* rises before the command */
    unsigned dir_edges;                      /* DIR edges before the command */
} command_at_t;

/* LEFT forwards at `from` us (72 MHz); `after` cycles after its `pulses`-th rise the command (to, reverse). */
static command_at_t command_after_pulse(uint32_t from, unsigned pulses, uint64_t after, uint32_t to,
                                        uint8_t reverse)
{
    static uint64_t t[MAX_RISES];
    command_at_t k;
    unsigned n;
    reset72();
    robot_stepper_init();
    k.t0 = now();
    robot_stepper_command(LEFT, from, 0u);
    regmodel_run_us(pulses * from - 10u);
    while ((n = edges(PIN_STEP(LEFT), 1u, k.t0, NONE, t, MAX_RISES)) < pulses && now() - k.t0 < us(pulses * from + 20u))
        regmodel_run_cycles(REGMODEL_ACCESS_CYCLES);
    k.last = n > 0u ? t[n - 1u] : k.t0;
    if (now() < k.last + after) regmodel_run_cycles(k.last + after - now());
    k.dir_edges = edges(PIN_DIR(LEFT), 0u, k.t0, NONE, NULL, 0u) + edges(PIN_DIR(LEFT), 1u, k.t0, NONE, NULL, 0u);
    k.tc = now();
    robot_stepper_command(LEFT, to, reverse);
    k.tc_end = now();
    k.n_before = edges(PIN_STEP(LEFT), 1u, k.t0, k.tc, t, MAX_RISES);
    if (k.n_before > 0u) k.last = t[k.n_before - 1u];   /* the next pulse's too, had it come meanwhile */
    return k;
}

/* The contract's next pulse: last + to, or, when that is less than ROBOT_STEP_MIN_TICKS after the
 * command, ROBOT_STEP_MIN_TICKS after the command read the counter (in tc..tc_end, the tick read up to
 * one old); plus the ISR's latency. */
static int next_pulse_ok(const command_at_t *k, uint64_t rise, uint32_t to)
{
    uint64_t at = k->last + us(to);
    if (at >= k->tc_end + us(MIN_US) + SPACING_JITTER) return dist(rise, at) <= SPACING_JITTER;
    return rise + SPACING_JITTER >= at && rise + us(1) >= k->tc + us(MIN_US)
           && rise <= k->tc_end + us(MIN_US) + FIRST_LATENCY;
}

/* A command (from, after us, to, reverse) while running: the next pulse as the contract has it, the
 * ones after it `to` apart, all in the new direction (DIR changed once, at the command). */
static void check_retime(uint32_t from, uint32_t after_us, uint32_t to, uint8_t reverse, int line)
{
    static uint64_t t[MAX_RISES];
    command_at_t k = command_after_pulse(from, 3u, US72(after_us), to, reverse);
    uint64_t t1, dir_at;
    unsigned n, nb, dir_edges;
    if (to < MIN_US) to = MIN_US;
    regmodel_run_us(MIN_US + 4u * to + 50u);           /* the next pulse and 3 more at least, 4 more at most */
    t1 = now();
    n = edges(PIN_STEP(LEFT), 1u, k.t0, t1, t, MAX_RISES);
    nb = k.n_before;
    c_check(n >= nb + 4u && n <= nb + 5u, line, "from %u, %u us after a pulse, to %u: %u pulses after the command",
          (unsigned)from, (unsigned)after_us, (unsigned)to, n - nb);
    if (n < nb + 4u) return;
    c_check(next_pulse_ok(&k, t[nb], to), line,
          "from %u, %u us after a pulse, to %u: the next pulse %ld us after the last, the command %ld..%ld us after it",
          (unsigned)from, (unsigned)after_us, (unsigned)to, to_us(t[nb] - k.last), to_us(k.tc - k.last),
          to_us(k.tc_end - k.last));
    check_spacing(LEFT, t, 0u, nb, from);
    check_spacing(LEFT, t, nb, n, to);
    check_pulses(LEFT, t, nb, 1);
    check_pulses(LEFT, t + nb, n - nb, reverse ? 0 : 1);
    dir_edges = edges(PIN_DIR(LEFT), 0u, k.t0, t1, NULL, 0u) + edges(PIN_DIR(LEFT), 1u, k.t0, t1, NULL, 0u);
    c_check(dir_edges == k.dir_edges + (reverse ? 1u : 0u), line, "DIR changed %u times at the command",
          dir_edges - k.dir_edges);
    if (reverse) {
        dir_at = edge_after(PIN_DIR(LEFT), k.tc);
        c_check(dir_at >= k.tc && dir_at <= k.tc_end, line, "DIR not changed by the command");
        c_check(t[nb] - dir_at + (k.tc_end - k.tc) >= us(MIN_US), line, "DIR set up %ld us before the pulse",
              to_us(t[nb] - dir_at));
    }
    c_check(robot_stepper_position(LEFT) == (int32_t)nb + (reverse ? -1 : 1) * (int32_t)(n - nb), line,
          "position %ld, want %ld", (long)robot_stepper_position(LEFT),
          (long)((int32_t)nb + (reverse ? -1 : 1) * (int32_t)(n - nb)));
}

/* A shorter interval: the armed pulse re-timed to last + new, not earlier than MIN after the command
 * (within one compare, in the first 2^15 step of a long wait, in a later one, to a long interval),
 * and a second command timed from the pulses of the first (not from the re-timed interval). */
static void case_step_retime_shorter(void)
{
    static uint64_t t[MAX_RISES];
    command_at_t k;
    uint64_t last, tc;
    unsigned n;
    check_retime(20000u, 3000u, 6000u, 0u, __LINE__);      /* 14 ms earlier than armed */
    check_retime(20000u, 5950u, 6000u, 0u, __LINE__);      /* last + 6000 is 50 us after the command: MIN */
    check_retime(20000u, 12000u, 6000u, 0u, __LINE__);     /* last + 6000 has passed: MIN after the command */
    check_retime(20000u, 3000u, 10u, 0u, __LINE__);        /* raised to MIN, MIN after the command */
    check_retime(100000u, 20000u, 70000u, 0u, __LINE__);   /* in the first step of a long wait */
    check_retime(100000u, 60000u, 65000u, 0u, __LINE__);   /* in a later one */
    check_retime(300000u, 1000u, 131072u, 0u, __LINE__);   /* to a long interval, re-armed in steps */

    k = command_after_pulse(20000u, 2u, US72(12000u), 6000u, 0u);   /* its pulse MIN after it, then 6000 apart */
    regmodel_run_us(MIN_US + 6000u + 1000u);
    n = edges(PIN_STEP(LEFT), 1u, k.t0, now(), t, MAX_RISES);
    CHECK(n == k.n_before + 2u, "%u pulses after the first command, want 2", n - k.n_before);
    if (n != k.n_before + 2u) return;
    last = t[n - 1u];
    tc = now();
    robot_stepper_command(LEFT, 3000u, 0u);                 /* 1000 us after a pulse: the next one 2000 later */
    regmodel_run_us(2u * 3000u);
    n = edges(PIN_STEP(LEFT), 1u, tc, now(), t, MAX_RISES);
    CHECK(n == 2u, "%u pulses after the second command, want 2", n);
    if (n == 0u) return;
    CHECK(dist(t[0], last + us(3000u)) <= SPACING_JITTER, "the second command: the next pulse %ld us after the last, "
          "want 3000", to_us(t[0] - last));
    check_spacing(LEFT, t, 0u, n, 3000u);
}

/* A longer interval delays the armed pulse to last + new. */
static void case_step_retime_longer(void)
{
    check_retime(5000u, 2000u, 9000u, 0u, __LINE__);
    check_retime(5000u, 4950u, 5020u, 0u, __LINE__);       /* last + 5020: 70 us after the command, MIN */
    check_retime(5000u, 1000u, 200000u, 0u, __LINE__);     /* beyond 16 bits */
    check_retime(70000u, 50000u, 300000u, 0u, __LINE__);   /* from a long wait */
}

/* A direction change takes effect on the very next pulse (DIR set at the command, the pulse at least
 * MIN away), at the old interval, a shorter or a longer one, and from a long wait. */
static void case_step_retime_reverse(void)
{
    check_retime(5000u, 2000u, 5000u, 1u, __LINE__);
    check_retime(5000u, 4950u, 3000u, 1u, __LINE__);       /* MIN after the command */
    check_retime(5000u, 1000u, 8000u, 1u, __LINE__);
    check_retime(100000u, 40000u, 4000u, 1u, __LINE__);
}

/* A compare already due (its flag set, the interrupts masked) is not disturbed: its pulse comes at the
 * unmasking, in the old direction, the next one a new interval after it, in the new direction. */
static void case_step_retime_due(void)
{
    static const uint8_t reverse[] = {0u, 1u};
    static uint64_t t[MAX_RISES];
    unsigned i;
    for (i = 0u; i < sizeof reverse; i++) {
        command_at_t k = command_after_pulse(5000u, 3u, US72(10u), 5000u, 0u);   /* a no-change command */
        uint64_t tu, t1;
        uint32_t ccr;
        unsigned n, nb;
        regmodel.primask = 1u;                   /* the interrupts masked past the compare */
        regmodel_run_us(5000u + 200u - (uint32_t)to_us(now() - k.last));
        regmodel_sync();
        ccr = regmodel.tim2.ccr[LEFT];
        CHECK(regmodel.tim2.sr & (1u << 1), "test premise: the compare not due");
        k.tc = now();
        robot_stepper_command(LEFT, 2000u, reverse[i]);
        regmodel_sync();
        CHECK(regmodel.tim2.ccr[LEFT] == ccr, "reverse %u: the due compare moved by %d", reverse[i],
              (int)(int16_t)(uint16_t)(regmodel.tim2.ccr[LEFT] - ccr));
        CHECK(edges(PIN_DIR(LEFT), 0u, k.tc, NONE, NULL, 0u) == 0u, "reverse %u: DIR changed before the due pulse",
              reverse[i]);
        tu = now();
        regmodel.primask = 0u;
        regmodel_run_us(4u * 2000u + 50u);
        t1 = now();
        n = edges(PIN_STEP(LEFT), 1u, k.t0, t1, t, MAX_RISES);
        nb = edges(PIN_STEP(LEFT), 1u, k.t0, tu, NULL, 0u);
        CHECK(n == nb + 5u, "reverse %u: %u pulses after the unmasking, want 5", reverse[i], n - nb);
        if (n != nb + 5u) continue;
        CHECK(t[nb] - tu <= FIRST_LATENCY, "reverse %u: the due pulse %ld us after the unmasking", reverse[i],
              to_us(t[nb] - tu));
        CHECK(dist(t[nb + 1u], k.last + us(5000u + 2000u)) <= SPACING_JITTER,
              "reverse %u: the pulse after it %ld us after the due compare, want the new 2000", reverse[i],
              to_us(t[nb + 1u] - (k.last + us(5000u))));
        check_spacing(LEFT, t, nb + 1u, n, 2000u);
        check_pulses(LEFT, t, nb + 1u, 1);
        check_pulses(LEFT, t + nb + 1u, n - nb - 1u, reverse[i] ? 0 : 1);
        CHECK(robot_stepper_position(LEFT) == (int32_t)(nb + 1u) + (reverse[i] ? -4 : 4), "reverse %u: position %ld",
              reverse[i], (long)robot_stepper_position(LEFT));
    }
}

/* From a standstill with a long first interval (0.5 s), a short command pulses MIN after it, and a
 * ramp of commands every 5 ms follows each at once (before, the first 0.5 s of commands were lost). */
static void case_step_retime_from_standstill(void)
{
    static const uint32_t ramp[] = {2500u, 1200u, 700u, 400u, 250u, 150u};
    static uint64_t t[MAX_RISES];
    uint64_t tc, tc_end, t0;
    unsigned i, n, m;
    reset72();
    robot_stepper_init();
    robot_stepper_command(LEFT, 500000u, 0u);
    regmodel_run_us(10000u);
    tc = now();
    robot_stepper_command(LEFT, 400u, 0u);
    tc_end = now();
    regmodel_run_us(MIN_US + 5u * 400u + 50u);
    n = edges(PIN_STEP(LEFT), 1u, 0u, now(), t, MAX_RISES);
    CHECK(n == 6u, "%u pulses in MIN + 5 intervals of the command, want 6", n);
    CHECK(n > 0u && t[0] + us(1) >= tc + us(MIN_US) && t[0] <= tc_end + us(MIN_US) + FIRST_LATENCY,
          "the first pulse %ld us after the command, want MIN", n ? to_us(t[0] - tc) : -1L);
    check_spacing(LEFT, t, 0u, n, 400u);
    check_pulses(LEFT, t, n, 1);

    reset72();
    robot_stepper_init();
    robot_stepper_command(LEFT, 500000u, 0u);
    regmodel_run_us(5000u);
    t0 = now();
    for (i = 0u; i < sizeof ramp / sizeof ramp[0]; i++) {
        uint64_t ti = now();
        robot_stepper_command(LEFT, ramp[i], 0u);
        regmodel_run_us(5000u - (uint32_t)to_us(now() - ti));
        n = edges(PIN_STEP(LEFT), 1u, ti, now(), t, MAX_RISES);
        CHECK(n + 1u >= 5000u / ramp[i], "ramp %u: %u pulses in 5 ms at %u us", i, n, (unsigned)ramp[i]);
        for (m = 1u; m < n; m++)
            CHECK(t[m] - t[m - 1u] + SPACING_JITTER >= us(ramp[i]), "ramp %u: pulses %ld us apart, below %u", i,
                  to_us(t[m] - t[m - 1u]), (unsigned)ramp[i]);
    }
    n = edges(PIN_STEP(LEFT), 1u, t0, now(), t, MAX_RISES);
    CHECK(n > 0u && t[0] <= t0 + us(MIN_US) + FIRST_LATENCY, "the first pulse %ld us after the ramp's first command",
          n ? to_us(t[0] - t0) : -1L);
    check_pulses(LEFT, t, n, 1);
}

/* Every pulse counted as DIR showed at its rise (left: DIR high forwards). */
static int32_t position_by_dir(const uint64_t *t, unsigned n)
{
    int32_t position = 0;
    unsigned i;
    for (i = 0u; i < n; i++) position += level_at(PIN_DIR(LEFT), t[i]) ? 1 : -1;
    return position;
}

/* One command of the sweep, `after` cycles after a pulse: 1 re-timed, 2 due (as the contract has it), 0 neither. */
static int sweep_one(uint64_t after)
{
    static uint64_t t[MAX_RISES];
    command_at_t k = command_after_pulse(5000u, 3u, after, 3000u, 1u);
    unsigned n, nb = k.n_before;
    int retimed, due;
    regmodel_run_us(3u * 3000u + 200u);
    n = edges(PIN_STEP(LEFT), 1u, k.t0, now(), t, MAX_RISES);
    if (n < nb + 3u) {
        CHECK(0, "%lu cycles after a pulse: %u pulses after the command", (unsigned long)after, n - nb);
        return 0;
    }
    retimed = next_pulse_ok(&k, t[nb], 3000u) && dist(t[nb + 1u] - t[nb], us(3000u)) <= SPACING_JITTER
              && level_at(PIN_DIR(LEFT), t[nb]) == 0;
    due = t[nb] <= k.tc_end + FIRST_LATENCY && dist(t[nb + 1u], k.last + us(5000u + 3000u)) <= SPACING_JITTER
          && level_at(PIN_DIR(LEFT), t[nb]) == 1;
    check_pulses(LEFT, t, n, -1);
    CHECK(robot_stepper_position(LEFT) == position_by_dir(t, n), "%lu cycles after a pulse: position %ld, the pulses "
          "by DIR %ld", (unsigned long)after, (long)robot_stepper_position(LEFT), (long)position_by_dir(t, n));
    if ((retimed || due) && dist(t[nb + 2u] - t[nb + 1u], us(3000u)) <= SPACING_JITTER
        && level_at(PIN_DIR(LEFT), t[nb + 1u]) == 0)
        return retimed ? 1 : 2;
    CHECK(0, "%lu cycles after a pulse (the command %lu..%lu): pulses %lu, %lu, %lu cycles after the last, the first "
          "with DIR %d", (unsigned long)after, (unsigned long)(k.tc - k.last), (unsigned long)(k.tc_end - k.last),
          (unsigned long)(t[nb] - k.last), (unsigned long)(t[nb + 1u] - k.last), (unsigned long)(t[nb + 2u] - k.last),
          level_at(PIN_DIR(LEFT), t[nb]));
    return 0;
}

/* The command (3000 us, reversing, from 5000 us forwards) every 97 us after a pulse and at every cycle
 * of the 11 us around the armed compare: the next pulse as the contract has it (re-timed, reversed),
 * or, the compare due as the command masked the interrupts, at the unmasking in the old direction and
 * the one after it a new interval after the due compare; never a mix (a stale compare flag: the
 * re-timed compare with the old one's interrupt). */
static void case_step_retime_sweep(void)
{
    uint64_t after;
    unsigned outcome[3] = {0u, 0u, 0u};
    for (after = US72(100u); after < US72(5300u) && outcome[0] < 8u; after += US72(97u)) outcome[sweep_one(after)]++;
    for (after = US72(4990u); after < US72(5001u) && outcome[0] < 8u; after++) outcome[sweep_one(after)]++;
    CHECK(outcome[0] == 0u, "%u commands off the contract (the sweep stops at 8)", outcome[0]);
    CHECK(outcome[1] > 0u && outcome[2] > 0u, "test premise: %u commands re-timed, %u on a due compare", outcome[1],
          outcome[2]);
}

/* Stop at once (the armed pulse dropped), then a restart one interval after its command. */
static void case_step_stop(void)
{
    static uint64_t t[MAX_RISES], tr[MAX_RISES];
    uint64_t t0, t0r, ts, trs, t1;
    unsigned n, nr;
    reset72();
    robot_stepper_init();
    t0r = now();
    robot_stepper_command(RIGHT, 300u, 0u);
    t0 = now();
    robot_stepper_command(LEFT, 400u, 0u);
    regmodel_run_us(2100u);                  /* 400 .. 2000: 5 pulses */
    ts = now();
    robot_stepper_command(LEFT, 0u, 0u);
    CHECK(robot_stepper_position(LEFT) == 5, "position %ld at the stop, want 5", (long)robot_stepper_position(LEFT));
    regmodel_run_us(10000u);
    CHECK(edges(PIN_STEP(LEFT), 1u, ts, now(), NULL, 0u) == 0u, "pulses after the stop");
    CHECK(robot_stepper_position(LEFT) == 5, "position %ld after the stop, want 5", (long)robot_stepper_position(LEFT));
    CHECK(regmodel.gpio.level[PIN_STEP(LEFT)] == 0u, "STEP left high after the stop");
    trs = now();
    robot_stepper_command(LEFT, 700u, 1u);
    regmodel_run_us(3600u);                  /* 700 .. 3500: 5 pulses backwards */
    t1 = now();
    n = edges(PIN_STEP(LEFT), 1u, trs, t1, t, MAX_RISES);
    CHECK(n == 5u, "%u pulses after the restart, want 5", n);
    if (n > 0u) check_first(LEFT, t[0], trs, 700u);
    check_spacing(LEFT, t, 0u, n, 700u);
    check_pulses(LEFT, t, n, 0);
    CHECK(robot_stepper_position(LEFT) == 5 - (int32_t)n, "position %ld, want %ld",
          (long)robot_stepper_position(LEFT), (long)(5 - (int32_t)n));
    nr = edges(PIN_STEP(RIGHT), 1u, t0r, t1, tr, MAX_RISES);   /* the other channel never noticed */
    CHECK(nr == (unsigned)((t1 - t0r) / us(300u)), "right: %u pulses in %ld us at 300", nr, to_us(t1 - t0r));
    check_spacing(RIGHT, tr, 0u, nr, 300u);
    (void)t0;
}

/* On the HSI fallback (8 MHz, APB1 /1: no timer clock doubling) the tick is still 1 us. */
static void case_step_hsi_clock(void)
{
    static uint64_t t[MAX_RISES];
    uint64_t t0;
    unsigned n;
    regmodel_reset(8000000u, REGMODEL_CFGR_HSI, CSR_POR | CSR_PIN);
    robot_stepper_init();
    t0 = now();
    robot_stepper_command(LEFT, 1000u, 0u);
    regmodel_run_us(10500u);
    n = edges(PIN_STEP(LEFT), 1u, t0, now(), t, MAX_RISES);
    CHECK(n == 10u, "%u pulses in 10.5 ms at 1000 us, want 10", n);
    if (n == 0u) return;
    check_first(LEFT, t[0], t0, 1000u);
    check_spacing(LEFT, t, 0u, n, 1000u);
    check_pulses(LEFT, t, n, 1);
}

/* Pulses keep their times while the ADC converts and the main loop polls I2C bursts. */
static void case_step_under_load(void)
{
    static uint64_t t[MAX_RISES];
    uint8_t buf[14];
    uint64_t t0;
    unsigned i, k, n;
    reset72();
    robot_stepper_init();
    robot_i2c_init();
    robot_adc_start(0x03u);
    t0 = now();
    robot_stepper_command(LEFT, 200u, 0u);
    robot_stepper_command(RIGHT, 230u, 1u);
    for (i = 0u; i < 20u; i++) {
        int8_t rc = robot_i2c_read_reg(0x68u, 0x3Bu, buf, 14u);
        CHECK(rc == ROBOT_I2C_OK, "burst %u: rc %d", i, rc);
        for (k = 0u; k < 14u; k++)
            CHECK(buf[k] == regmodel.i2c.regs[0x3Bu + k], "burst %u byte %u: 0x%02X, want 0x%02X", i, k, buf[k],
                  regmodel.i2c.regs[0x3Bu + k]);
        regmodel_run_us(150u);
    }
    n = edges(PIN_STEP(LEFT), 1u, t0, now(), t, MAX_RISES);
    CHECK(n == (unsigned)((now() - t0) / us(200u)), "left: %u pulses in %ld us at 200", n, to_us(now() - t0));
    check_spacing(LEFT, t, 0u, n, 200u);
    check_pulses(LEFT, t, n, 1);
    n = edges(PIN_STEP(RIGHT), 1u, t0, now(), t, MAX_RISES);
    check_spacing(RIGHT, t, 0u, n, 230u);
    check_pulses(RIGHT, t, n, 1);
    CHECK(regmodel.adc.isr_calls > 100u, "only %u ADC interrupts meanwhile", regmodel.adc.isr_calls);
}

/* ---- I2C ------------------------------------------------------------------------------------------------ */

/* 400 kHz or the fastest below it, TRISE for 300 ns, PB6/PB7 alternate open-drain. */
static void check_i2c_setup(void)
{
    uint32_t apb1 = regmodel.hclk / ((regmodel.rcc.cfgr & (4u << 8)) ? 2u : 1u);
    uint32_t mhz = apb1 / 1000000u, trise = regmodel.i2c.trise;
    uint64_t scl = regmodel_i2c_scl_cycles(), unit = 3u * (regmodel.hclk / apb1);   /* one CCR step */
    unsigned pin;
    for (pin = PIN_SCL; pin <= PIN_SDA; pin++)
        CHECK((regmodel_pin_mode(1, pin) >> 2) == 3u && (regmodel_pin_mode(1, pin) & 3u) != 0u,
              "PB%u mode 0x%X: not alternate open-drain", pin, (unsigned)regmodel_pin_mode(1, pin));
    CHECK(regmodel.i2c.ccr & (1u << 15), "I2C not in fast mode");
    CHECK(scl > 0u && regmodel.hclk / scl <= 400000u && regmodel.hclk / (scl - unit) > 400000u,
          "SCL %lu Hz: not the fastest rate <= 400 kHz", scl ? (unsigned long)(regmodel.hclk / scl) : 0ul);
    CHECK((trise - 1u) * 1000u <= 300u * mhz && trise * 1000u > 300u * mhz,
          "TRISE %u at %u MHz: not the 300 ns of fast mode", (unsigned)trise, (unsigned)mhz);
    CHECK(regmodel.i2c.cr1 & 1u, "I2C not enabled (PE)");
}

static void case_i2c_setup(void)
{
    reset72();
    robot_i2c_init();
    regmodel_sync();
    check_i2c_setup();
    CHECK(regmodel.i2c.swrst == 1u, "%u SWRST at init, want 1", regmodel.i2c.swrst);
}

static void case_i2c_setup_hsi(void)
{
    regmodel_reset(8000000u, REGMODEL_CFGR_HSI, CSR_POR | CSR_PIN);
    robot_i2c_init();
    regmodel_sync();
    check_i2c_setup();
}

/* One read: rc OK, the data, the slave sent exactly len bytes and only the last was NACKed, a STOP. */
static void check_read(uint8_t reg, uint8_t len)
{
    uint8_t buf[40];
    unsigned i, stops = regmodel.i2c.stops;
    uint64_t t0;
    int8_t rc;
    memset(buf, 0xEE, sizeof buf);
    t0 = now();
    rc = robot_i2c_read_reg(0x68u, reg, buf, len);
    regmodel_sync();
    CHECK(rc == ROBOT_I2C_OK, "read %u from 0x%02X: rc %d", len, reg, rc);
    for (i = 0u; i < len; i++)
        CHECK(buf[i] == regmodel.i2c.regs[(uint8_t)(reg + i)], "read %u: byte %u 0x%02X, want 0x%02X", len, i, buf[i],
              regmodel.i2c.regs[(uint8_t)(reg + i)]);
    for (i = len; i < sizeof buf; i++) CHECK(buf[i] == 0xEEu, "read %u: byte %u written", len, i);
    CHECK(regmodel.i2c.rd_sent == len, "read %u: the slave sent %u bytes", len, regmodel.i2c.rd_sent);
    CHECK(regmodel.i2c.rd_nacked_at == (int)len - 1, "read %u: first NACK at byte %d, want %d", len,
          regmodel.i2c.rd_nacked_at, (int)len - 1);
    CHECK(regmodel.i2c.rd_acked_after_nack == 0u, "read %u: a byte ACKed after the NACK", len);
    CHECK(regmodel.i2c.stops == stops + 1u, "read %u: %u STOPs, want 1", len, regmodel.i2c.stops - stops);
    CHECK(!regmodel.i2c.master && regmodel.i2c.ev == 0, "read %u: the bus not released", len);
    CHECK((regmodel.i2c.cr1 & (1u << 11)) == 0u, "read %u: POS left set", len);
    /* START, address, register, repeated START, address, len bytes, STOP at 9 clocks a byte, + 1 ms: not the timeout */
    CHECK(now() - t0 < (uint64_t)(3u + 9u * (3u + len)) * regmodel_i2c_scl_cycles() + us(100),
          "read %u took %ld us", len, to_us(now() - t0));
}

static void case_i2c_who_am_i(void)
{
    uint8_t id = 0u;
    reset72();
    robot_i2c_init();
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, &id, 1u) == ROBOT_I2C_OK && id == 0x68u, "WHO_AM_I 0x%02X", id);
    check_read(0x75u, 1u);
}

static void case_i2c_read_1(void)
{
    reset72();
    robot_i2c_init();
    check_read(0x3Bu, 1u);
}

static void case_i2c_read_2(void)
{
    reset72();
    robot_i2c_init();
    check_read(0x3Bu, 2u);
}

static void case_i2c_read_14(void)
{
    reset72();
    robot_i2c_init();
    check_read(0x3Bu, 14u);
}

static void case_i2c_read_lengths(void)
{
    uint8_t len;
    reset72();
    robot_i2c_init();
    for (len = 1u; len <= 32u; len++) check_read((uint8_t)(0x20u + len), len);
}

static void case_i2c_write(void)
{
    static const uint8_t wake[] = {0x6Bu, 0x01u}, cfg[] = {0x19u, 7u, 3u, 0x18u};
    uint8_t back[3] = {0u, 0u, 0u}, before[256];
    reset72();
    robot_i2c_init();
    CHECK(robot_i2c_write(0x68u, wake, 2u) == ROBOT_I2C_OK, "write PWR_MGMT_1");
    CHECK(regmodel.i2c.regs[0x6B] == 0x01u, "PWR_MGMT_1 0x%02X, want 0x01", regmodel.i2c.regs[0x6B]);
    CHECK(robot_i2c_write(0x68u, cfg, 4u) == ROBOT_I2C_OK, "write SMPLRT_DIV..GYRO_CONFIG");
    CHECK(regmodel.i2c.regs[0x19] == 7u && regmodel.i2c.regs[0x1A] == 3u && regmodel.i2c.regs[0x1B] == 0x18u,
          "registers 0x19..0x1B: %u %u %u", regmodel.i2c.regs[0x19], regmodel.i2c.regs[0x1A], regmodel.i2c.regs[0x1B]);
    CHECK(robot_i2c_read_reg(0x68u, 0x19u, back, 3u) == ROBOT_I2C_OK && memcmp(back, cfg + 1, 3u) == 0,
          "read back %u %u %u", back[0], back[1], back[2]);
    memcpy(before, regmodel.i2c.regs, sizeof before);
    CHECK(robot_i2c_write(0x68u, NULL, 0u) == ROBOT_I2C_OK, "address probe (no data)");
    regmodel_sync();
    CHECK(memcmp(before, regmodel.i2c.regs, sizeof before) == 0, "the probe changed a register");
    CHECK(!regmodel.i2c.master && regmodel.i2c.ev == 0, "the bus not released");
}

/* NACK: fast (no timeout), a STOP, the bus released; absent device and wrong address alike. */
static void case_i2c_nack(void)
{
    uint8_t b = 0u, buf[14];
    static const uint8_t wake[] = {0x6Bu, 0x01u};
    unsigned stops;
    uint64_t t0;
    reset72();
    robot_i2c_init();
    regmodel.i2c.present = 0u;
    stops = regmodel.i2c.stops;
    t0 = now();
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, &b, 1u) == ROBOT_I2C_NACK, "absent: read not NACK");
    CHECK(now() - t0 < 12u * regmodel_i2c_scl_cycles() + us(20), "absent: NACK after %ld us", to_us(now() - t0));
    CHECK(regmodel.i2c.stops == stops + 1u && !regmodel.i2c.master, "absent: no STOP after the NACK");
    CHECK((regmodel.i2c.sr1 & (1u << 10)) == 0u, "AF not cleared");
    CHECK(robot_i2c_write(0x68u, wake, 2u) == ROBOT_I2C_NACK, "absent: write not NACK");
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, buf, 14u) == ROBOT_I2C_OK && robot_i2c_poll() == ROBOT_I2C_NACK,
          "absent: start_read + poll not NACK");
    CHECK(regmodel.i2c.addr_nacks == 3u, "%u address NACKs, want 3", regmodel.i2c.addr_nacks);
    regmodel.i2c.present = 1u;
    CHECK(robot_i2c_read_reg(0x69u, 0x75u, &b, 1u) == ROBOT_I2C_NACK, "wrong address: read not NACK");
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, &b, 1u) == ROBOT_I2C_OK && b == 0x68u, "after the NACKs: WHO_AM_I");
}

static void case_i2c_data_nack(void)
{
    static const uint8_t wake[] = {0x6Bu, 0x01u};
    uint8_t before;
    reset72();
    robot_i2c_init();
    before = regmodel.i2c.regs[0x6B];
    regmodel.i2c.nack_data_after = 1u;       /* the register number ACKed, the data byte not */
    CHECK(robot_i2c_write(0x68u, wake, 2u) == ROBOT_I2C_NACK, "data NACK: write not NACK");
    regmodel_sync();
    CHECK(regmodel.i2c.data_nacks == 1u && regmodel.i2c.regs[0x6B] == before, "the data byte was taken");
    CHECK(!regmodel.i2c.master && regmodel.i2c.ev == 0, "the bus not released");
    regmodel.i2c.nack_data_after = 0u;
    CHECK(robot_i2c_write(0x68u, wake, 2u) == ROBOT_I2C_OK && regmodel.i2c.regs[0x6B] == 0x01u, "write after it");
}

/* A wait bounded by ~1 ms, then the recovery (~0.15 ms): TIMEOUT within 1.5 ms. */
static void check_timeout_call(int8_t rc, uint64_t t0, const char *what)
{
    CHECK(rc == ROBOT_I2C_TIMEOUT, "%s: rc %d, want TIMEOUT", what, rc);
    CHECK(now() - t0 >= us(1000) && now() - t0 <= us(1500), "%s: returned after %ld us, want 1000..1500", what,
          to_us(now() - t0));
    CHECK((regmodel_pin_mode(1, PIN_SCL) >> 2) == 3u && (regmodel_pin_mode(1, PIN_SDA) >> 2) == 3u,
          "%s: PB6/PB7 not back to alternate function", what);
}

static void case_i2c_stuck_sb(void)
{
    uint32_t cr2, ccr, trise;
    unsigned swrst;
    uint8_t id = 0u;
    uint64_t t0;
    reset72();
    robot_i2c_init();
    cr2 = regmodel.i2c.cr2, ccr = regmodel.i2c.ccr, trise = regmodel.i2c.trise, swrst = regmodel.i2c.swrst;
    regmodel_i2c_stick(REGMODEL_STUCK_SB, 0u);
    t0 = now();
    check_timeout_call(robot_i2c_read_reg(0x68u, 0x75u, &id, 1u), t0, "SB never");
    CHECK(regmodel.i2c.gpio_starts == 1u && regmodel.i2c.gpio_stops == 1u, "%u START, %u STOP on the pins, want 1, 1",
          regmodel.i2c.gpio_starts, regmodel.i2c.gpio_stops);
    CHECK(regmodel.i2c.swrst == swrst + 1u, "%u SWRST after the timeout, want 1", regmodel.i2c.swrst - swrst);
    CHECK(regmodel.i2c.cr2 == cr2 && regmodel.i2c.ccr == ccr && regmodel.i2c.trise == trise
              && (regmodel.i2c.cr1 & 1u),
          "I2C not set up again after the reset");
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, &id, 1u) == ROBOT_I2C_OK && id == 0x68u, "after the recovery: WHO_AM_I");
}

static void case_i2c_stuck_sda(void)
{
    unsigned swrst;
    uint8_t id = 0u;
    uint64_t t0;
    reset72();
    robot_i2c_init();
    swrst = regmodel.i2c.swrst;
    regmodel_i2c_stick(REGMODEL_STUCK_SDA, 5u);
    t0 = now();
    check_timeout_call(robot_i2c_read_reg(0x68u, 0x75u, &id, 1u), t0, "SDA held");
    /* 5 clocks until the slave let SDA go, then 1 between the START and the STOP on the pins */
    CHECK(regmodel.i2c.gpio_clocks == 5u + 1u, "%u SCL clocks, want 5 + 1", regmodel.i2c.gpio_clocks);
    CHECK(regmodel.i2c.gpio_starts == 1u && regmodel.i2c.gpio_stops == 1u, "%u START, %u STOP on the pins, want 1, 1",
          regmodel.i2c.gpio_starts, regmodel.i2c.gpio_stops);
    CHECK(regmodel.i2c.swrst == swrst + 1u, "%u SWRST, want 1", regmodel.i2c.swrst - swrst);
    check_i2c_setup();
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, &id, 1u) == ROBOT_I2C_OK && id == 0x68u, "after the recovery: WHO_AM_I");
}

/* A bus that stays stuck: every call ends (TIMEOUT, bounded), 9 clocks each recovery. */
static void case_i2c_stuck_forever(void)
{
    static const uint8_t wake[] = {0x6Bu, 0x01u};
    uint8_t buf[14];
    uint64_t t0;
    reset72();
    robot_i2c_init();
    regmodel_i2c_stick(REGMODEL_STUCK_SDA, 0u);
    t0 = now();
    check_timeout_call(robot_i2c_read_reg(0x68u, 0x3Bu, buf, 14u), t0, "read");
    t0 = now();
    check_timeout_call(robot_i2c_write(0x68u, wake, 2u), t0, "write");
    t0 = now();
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, buf, 14u) == ROBOT_I2C_OK, "start_read");
    check_timeout_call(robot_i2c_poll(), t0, "start_read + poll");
    /* each recovery: 9 clocks, then 1 between the START and the STOP it tries */
    CHECK(regmodel.i2c.gpio_clocks == 3u * (9u + 1u), "%u SCL clocks in 3 recoveries, want 3 x (9 + 1)",
          regmodel.i2c.gpio_clocks);
}

/* A slave left holding SDA by a reset: robot_i2c_init frees the bus, the first read works. */
static void case_i2c_boot_recovery(void)
{
    uint8_t id = 0u;
    reset72();
    regmodel_i2c_stick(REGMODEL_STUCK_SDA, 3u);
    robot_i2c_init();
    regmodel_sync();
    CHECK(regmodel.i2c.gpio_clocks == 3u + 1u, "%u SCL clocks at init, want 3 + 1 (START-STOP)",
          regmodel.i2c.gpio_clocks);
    CHECK(regmodel.i2c.swrst == 2u, "%u SWRST at init, want 2 (set-up, recovery)", regmodel.i2c.swrst);
    check_i2c_setup();
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, &id, 1u) == ROBOT_I2C_OK && id == 0x68u, "WHO_AM_I after init");
}

/* start_read does the transfer at once; poll returns its result once; BUS while one is pending. */
static void case_i2c_async(void)
{
    static const uint8_t wake[] = {0x6Bu, 0x01u};
    uint8_t buf[14], b;
    unsigned k;
    reset72();
    robot_i2c_init();
    memset(buf, 0, sizeof buf);
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, buf, 14u) == ROBOT_I2C_OK, "start_read");
    for (k = 0u; k < 14u; k++) CHECK(buf[k] == regmodel.i2c.regs[0x3Bu + k], "byte %u", k);
    CHECK(regmodel.i2c.rd_sent == 14u && regmodel.i2c.rd_nacked_at == 13, "the burst's bytes and NACK");
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, buf, 14u) == ROBOT_I2C_BUS, "second start_read while pending");
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, &b, 1u) == ROBOT_I2C_BUS, "read_reg while pending");
    CHECK(robot_i2c_write(0x68u, wake, 2u) == ROBOT_I2C_BUS, "write while pending");
    CHECK(robot_i2c_poll() == ROBOT_I2C_OK, "poll: the result");
    CHECK(robot_i2c_poll() == ROBOT_I2C_BUS, "poll again: idle");
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, buf, 14u) == ROBOT_I2C_OK, "start_read after the poll");
    robot_i2c_abort();
    CHECK(robot_i2c_poll() == ROBOT_I2C_BUS, "poll after abort: idle");
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, buf, 0u) == ROBOT_I2C_BUS, "start_read of 0 bytes");
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, buf, 33u) == ROBOT_I2C_BUS, "start_read of 33 bytes");
    CHECK(robot_i2c_read_reg(0x68u, 0x3Bu, buf, 0u) == ROBOT_I2C_BUS, "read_reg of 0 bytes");
    CHECK(robot_i2c_poll() == ROBOT_I2C_BUS, "the refused calls left nothing pending");
}

/* ---- ADC ----------------------------------------------------------------------------------------------------- */

/* robot_adc_latest against the model: the conversions the ISR took since the last call, the last value. */
static void check_latest(uint8_t ch, unsigned *serviced_before)
{
    uint16_t counts = 0xFFFFu;
    uint8_t n = robot_adc_latest(ch, &counts);
    unsigned want = regmodel.adc.serviced[ch] - serviced_before[ch];
    CHECK(n == (want > 255u ? 255u : want), "channel %u: %u conversions, want %u", ch, n, want);
    if (want > 0u)
        CHECK(counts == regmodel.adc.last_value[ch], "channel %u: latest %u, want %u", ch, counts,
              regmodel.adc.last_value[ch]);
    serviced_before[ch] = regmodel.adc.serviced[ch];
}

static void case_adc_round_robin(void)
{
    unsigned before[8] = {0u}, i, n;
    reset72();
    robot_adc_start((1u << ROBOT_ADC_RANGE_CH) | (1u << ROBOT_ADC_OBSTACLE_CH));
    regmodel_sync();
    CHECK(regmodel_pin_mode(0, 0u) == 0u && regmodel_pin_mode(0, 1u) == 0u, "PA0/PA1 not analog");
    CHECK(regmodel.gpio.crh[0] == 0x444444B4u, "GPIOA_CRH changed (USART1 pins)");
    CHECK(regmodel.adc.rstcal_done && regmodel.adc.calibrated, "no calibration");
    CHECK(regmodel.nvic_iser0 & (1u << 18), "ADC interrupt not enabled in the NVIC");
    regmodel_run_us(2000u);
    CHECK(regmodel.adc.serviced[0] >= 30u && regmodel.adc.serviced[1] >= 30u, "%u, %u conversions in 2 ms",
          regmodel.adc.serviced[0], regmodel.adc.serviced[1]);
    CHECK(dist(regmodel.adc.serviced[0], regmodel.adc.serviced[1]) <= 1u, "not in turn: %u, %u",
          regmodel.adc.serviced[0], regmodel.adc.serviced[1]);
    n = regmodel.adc.n_seq < REGMODEL_ADC_SEQ ? regmodel.adc.n_seq : REGMODEL_ADC_SEQ;
    for (i = 0u; i < n; i++)
        CHECK(regmodel.adc.seq[i] == i % 2u, "conversion %u on channel %u", i, regmodel.adc.seq[i]);
    check_latest(0u, before);
    check_latest(1u, before);
    regmodel_run_us(1000u);
    check_latest(0u, before);
    check_latest(1u, before);
    check_latest(0u, before);                /* again at once: 0 */
    CHECK(regmodel.adc.overwritten == 0u, "%u conversions overwritten unread", regmodel.adc.overwritten);
}

static void case_adc_saturation(void)
{
    unsigned before[8] = {0u};
    uint16_t counts;
    reset72();
    robot_adc_start(1u << ROBOT_ADC_RANGE_CH);
    regmodel_run_us(20000u);
    CHECK(regmodel.adc.serviced[0] > 255u, "only %u conversions in 20 ms", regmodel.adc.serviced[0]);
    CHECK(robot_adc_latest(0u, &counts) == 255u, "count not saturated at 255");
    before[0] = regmodel.adc.serviced[0];
    regmodel_run_us(500u);
    check_latest(0u, before);
}

static void case_adc_single_channel(void)
{
    unsigned before[8] = {0u}, i, n;
    reset72();
    robot_adc_start(1u << ROBOT_ADC_OBSTACLE_CH);
    regmodel_run_us(1000u);
    regmodel_sync();
    CHECK(regmodel_pin_mode(0, 0u) == 4u, "PA0 changed (not in the mask)");
    n = regmodel.adc.n_seq < REGMODEL_ADC_SEQ ? regmodel.adc.n_seq : REGMODEL_ADC_SEQ;
    CHECK(n > 10u, "%u conversions in 1 ms", n);
    for (i = 0u; i < n; i++) CHECK(regmodel.adc.seq[i] == 1u, "conversion %u on channel %u", i, regmodel.adc.seq[i]);
    check_latest(0u, before);
    check_latest(1u, before);
}

/* A new mask: the old channels stop, the counts restart, no conversion is started over another. */
static void case_adc_restart(void)
{
    unsigned before[8] = {0u}, conv1;
    uint16_t counts;
    reset72();
    robot_adc_start(0x03u);
    regmodel_run_us(1000u);
    robot_adc_start(0x01u);
    regmodel_sync();
    CHECK(robot_adc_latest(1u, &counts) == 0u && robot_adc_latest(0u, &counts) == 0u, "counts not restarted");
    before[0] = regmodel.adc.serviced[0];
    before[1] = regmodel.adc.serviced[1];
    conv1 = regmodel.adc.conversions[1];
    regmodel_run_us(2000u);
    CHECK(regmodel.adc.conversions[1] == conv1, "channel 1 still converted");
    CHECK(regmodel.adc.serviced[0] > before[0], "channel 0 stopped");
    check_latest(0u, before);
    check_latest(1u, before);
    robot_adc_start(0u);
    regmodel_sync();
    conv1 = regmodel.adc.conversions[0];
    regmodel_run_us(1000u);
    CHECK(regmodel.adc.conversions[0] == conv1, "mask 0: still converting");
}

/* A calibration that never ends: robot_adc_start returns (bounded), no conversions (count 0). */
static void case_adc_calibration_stuck(void)
{
    uint16_t counts;
    uint64_t t0;
    reset72();
    regmodel.adc.cal_stuck = 1u;
    t0 = now();
    robot_adc_start(0x03u);
    CHECK(now() - t0 <= us(3000), "robot_adc_start took %ld us", to_us(now() - t0));
    regmodel_run_us(2000u);
    CHECK(robot_adc_latest(0u, &counts) == 0u && robot_adc_latest(1u, &counts) == 0u, "conversions counted");
}

/* ---- reset cause, watchdog, UART ------------------------------------------------------------------------------ */

static void reset_case(uint32_t csr, uint8_t want)
{
    uint8_t got;
    regmodel_reset(HCLK, REGMODEL_CFGR_72MHZ, csr | 3u);   /* LSION, LSIRDY */
    got = robot_reset_cause();
    regmodel_sync();
    CHECK(got == want, "CSR 0x%08X: cause 0x%02X, want 0x%02X", (unsigned)csr, got, want);
    CHECK((regmodel.rcc.csr & 0xFF000000u) == 0u, "reset flags not cleared: CSR 0x%08X", (unsigned)regmodel.rcc.csr);
    CHECK((regmodel.rcc.csr & 1u) == 1u, "LSION cleared");
    regmodel.rcc.csr |= CSR_POR | CSR_PIN;   /* the first call's answer is kept */
    CHECK(robot_reset_cause() == want, "second call: 0x%02X, want 0x%02X", robot_reset_cause(), want);
}

static void case_reset_power(void) { reset_case(CSR_POR | CSR_PIN, ROBOT_RESET_POWER); }
static void case_reset_pin(void) { reset_case(CSR_PIN, ROBOT_RESET_EXTERNAL); }
static void case_reset_watchdog(void) { reset_case(CSR_IWDG | CSR_PIN, ROBOT_RESET_WATCHDOG); }
static void case_reset_wwdg(void) { reset_case(CSR_WWDG | CSR_PIN, ROBOT_RESET_WATCHDOG); }
static void case_reset_software(void) { reset_case(CSR_SFT | CSR_PIN, 0u); }
static void case_reset_low_power(void) { reset_case(CSR_LPWR | CSR_PIN, 0u); }

/* The reset ROBOT_WATCHDOG_MS after the last reload (at the model's nominal 40 kHz LSI, to one
 * prescaled LSI period: the counter's phase). */
static void check_watchdog_fires(uint64_t t_reload)
{
    regmodel_run_us(ROBOT_WATCHDOG_MS * 1000u + 5000u);
    CHECK(regmodel.iwdg.reset_at != 0u, "no watchdog reset");
    if (regmodel.iwdg.reset_at != 0u)
        CHECK(dist(regmodel.iwdg.reset_at - t_reload, us(ROBOT_WATCHDOG_MS * 1000u)) <= us(100),
              "watchdog reset %ld us after the reload, want %u", to_us(regmodel.iwdg.reset_at - t_reload),
              (unsigned)(ROBOT_WATCHDOG_MS * 1000u));
}

static void case_watchdog_timeout(void)
{
    reset72();
    robot_watchdog_start();
    CHECK(regmodel.iwdg.running, "watchdog not started");
    CHECK(regmodel.iwdg.ignored_writes == 0u, "PR/RLR written while locked");
    check_watchdog_fires(now());
}

static void case_watchdog_kick(void)
{
    unsigned i;
    reset72();
    robot_watchdog_start();
    for (i = 0u; i < 25u; i++) {
        regmodel_run_us(ROBOT_WATCHDOG_MS * 1000u * 2u / 3u);
        robot_watchdog_kick();
    }
    CHECK(regmodel.iwdg.reset_at == 0u, "watchdog reset while kicked");
    check_watchdog_fires(now());
}

static void case_uart(void)
{
    uint16_t n, i;
    reset72();
    n = robot_uart_free();
    CHECK(n >= 32u, "robot_uart_free %u: not a telemetry frame", n);
    for (i = 0u; i < n; i++) robot_uart_put((uint8_t)(i * 7u + 1u));
    CHECK(regmodel.n_uart == n, "%u bytes sent, want %u", regmodel.n_uart, n);
    for (i = 0u; i < n && i < REGMODEL_UART; i++)
        CHECK(regmodel.uart[i] == (uint8_t)(i * 7u + 1u), "byte %u: 0x%02X", i, regmodel.uart[i]);
    CHECK(robot_uart_free() == n, "robot_uart_free changed after the bytes went out");
}

/* ---- SPI1 and the radio's pins ----------------------------------------------------------------- */

static void case_spi_init(void)
{
    reset72();
    robot_spi_init();
    regmodel_sync();
    CHECK((regmodel.spi.cr1 & 0xFFFFu) == ((1u << 2) | (2u << 3) | (1u << 6) | (3u << 8)),
          "CR1 0x%04X: not master, mode 0, MSB first, 8 bits, 72 MHz / 8, software NSS, on", (unsigned)regmodel.spi.cr1);
    CHECK(regmodel_pin_mode(0, 4u) == 0x3u && regmodel_pin_mode(0, 5u) == 0xBu && regmodel_pin_mode(0, 7u) == 0xBu,
          "PA4 0x%X PA5 0x%X PA7 0x%X: CSN output, SCK and MOSI alternate push-pull",
          (unsigned)regmodel_pin_mode(0, 4u), (unsigned)regmodel_pin_mode(0, 5u), (unsigned)regmodel_pin_mode(0, 7u));
    CHECK(regmodel_pin_mode(0, 6u) == 0x4u, "PA6 (MISO) 0x%X: not an input", (unsigned)regmodel_pin_mode(0, 6u));
    CHECK(regmodel_pin_mode(1, 0u) == 0x2u && regmodel_pin_mode(1, 1u) == 0x8u && (regmodel.gpio.odr[1] & 2u),
          "PB0 0x%X (CE output), PB1 0x%X (IRQ input with pull-up, ODR %u)", (unsigned)regmodel_pin_mode(1, 0u),
          (unsigned)regmodel_pin_mode(1, 1u), (unsigned)((regmodel.gpio.odr[1] >> 1) & 1u));
    CHECK(regmodel.spi.csn_high && regmodel.spi.csn_falls == 0u, "CSN not high throughout (falls %u)",
          regmodel.spi.csn_falls);
    CHECK(!regmodel.spi.ce_high && regmodel.spi.ce_rises == 0u, "CE not low");
    CHECK(regmodel.gpio.level[PIN_EN] == 1u, "the stepper drivers enabled by the SPI set-up");
}

static void case_spi_hsi_clock(void)
{
    regmodel_reset(8000000u, REGMODEL_CFGR_HSI, CSR_POR | CSR_PIN);
    robot_spi_init();
    regmodel_sync();
    CHECK(((regmodel.spi.cr1 >> 3) & 7u) == 0u, "BR %u at 8 MHz: not /2 = 4 MHz", (unsigned)((regmodel.spi.cr1 >> 3) & 7u));
}

static void case_spi_transfer(void)
{
    static const uint8_t tx[6] = {0x20u, 0x0Eu, 0x00u, 0xFFu, 0x81u, 0x3Cu};
    uint8_t rx[6];
    unsigned i;
    uint64_t t0, took;
    int8_t r;
    reset72();
    robot_spi_init();
    t0 = now();
    r = robot_spi_transfer(tx, rx, 6u);
    took = now() - t0;
    CHECK(r == ROBOT_SPI_OK, "transfer returned %d", r);
    CHECK(regmodel.spi.bytes == 6u && memcmp(regmodel.spi.sent, tx, 6u) == 0, "%u bytes sent, or not these",
          regmodel.spi.bytes);
    for (i = 0u; i < 6u; i++)
        CHECK(rx[i] == (uint8_t)(tx[i] ^ REGMODEL_SPI_ANSWER), "byte %u: read 0x%02X", i, rx[i]);
    CHECK(regmodel.spi.csn_falls == 1u && regmodel.spi.csn_rises == 1u && regmodel.spi.csn_high,
          "CSN framing: %u falls, %u rises", regmodel.spi.csn_falls, regmodel.spi.csn_rises);
    CHECK(regmodel.spi.bytes_csn_high == 0u && regmodel.spi.overruns == 0u, "%u bytes with CSN high, %u overruns",
          regmodel.spi.bytes_csn_high, regmodel.spi.overruns);
    CHECK(regmodel.spi.byte_cycles == 64u, "a byte took %lu cycles, not 64 (9 MHz)", (unsigned long)regmodel.spi.byte_cycles);
    CHECK(took < us(30), "6 bytes took %ld us", to_us(took));
    r = robot_spi_transfer(0, 0, 2u);
    regmodel_sync();
    CHECK(r == ROBOT_SPI_OK && regmodel.spi.bytes == 8u && regmodel.spi.sent[6] == 0xFFu && regmodel.spi.sent[7] == 0xFFu,
          "NULL tx: %d", r);
    CHECK(regmodel.spi.csn_falls == 2u && regmodel.spi.csn_rises == 2u, "a second frame: %u falls", regmodel.spi.csn_falls);
    memcpy(rx, tx, 6u);                             /* one buffer out and in */
    r = robot_spi_transfer(rx, rx, 6u);
    for (i = 0u; i < 6u; i++)
        CHECK(r == ROBOT_SPI_OK && rx[i] == (uint8_t)(tx[i] ^ REGMODEL_SPI_ANSWER) && regmodel.spi.sent[8u + i] == tx[i],
              "tx = rx: byte %u sent 0x%02X, read 0x%02X", i, regmodel.spi.sent[8u + i], rx[i]);
}

static void case_spi_stuck(void)
{
    static const uint8_t tx[3] = {0x07u, 0x12u, 0x34u};
    uint8_t rx[3] = {0u, 0u, 0u};
    uint64_t t0, took;
    int8_t r;
    reset72();
    robot_spi_init();
    regmodel.spi.stuck = 1u;
    t0 = now();
    r = robot_spi_transfer(tx, rx, 3u);
    took = now() - t0;
    CHECK(r == ROBOT_SPI_TIMEOUT, "a stuck SPI returned %d", r);
    CHECK(took >= us(20) && took < us(40), "the bounded wait took %ld us, not ~20", to_us(took));
    CHECK(regmodel.spi.csn_high && regmodel.spi.csn_rises == 1u, "CSN not released after the timeout");
    CHECK(regmodel.spi.bytes == 0u, "%u bytes written to a stuck SPI", regmodel.spi.bytes);
    regmodel.spi.stuck = 0u;
    r = robot_spi_transfer(tx, rx, 3u);
    CHECK(r == ROBOT_SPI_OK && rx[2] == (uint8_t)(0x34u ^ REGMODEL_SPI_ANSWER), "after the SPI came free: %d", r);
}

static void case_radio_ce(void)
{
    reset72();
    robot_spi_init();
    robot_radio_ce(1u);
    regmodel_sync();
    CHECK(regmodel.spi.ce_high && regmodel.spi.ce_rises == 1u, "CE not high");
    robot_radio_ce(0u);
    regmodel_sync();
    CHECK(!regmodel.spi.ce_high, "CE not low");
    CHECK(regmodel.spi.csn_falls == 0u, "CE moved CSN");
}

static void case_radio_irq(void)
{
    uint8_t v;
    reset72();
    robot_spi_init();
    v = robot_radio_irq();
    CHECK(v == 0u, "IRQ released (pulled up): %u", v);
    regmodel.spi.irq_low = 1u;
    v = robot_radio_irq();
    CHECK(v == 1u, "IRQ low: %u", v);
    regmodel.spi.irq_low = 0u;
    v = robot_radio_irq();
    CHECK(v == 0u, "IRQ released again: %u", v);
}

/* The model's own error checks count (so "no model error" in every case means something). */
static void case_model_errors(void)
{
    reset72();
    (void)ROBOT_REG(0x40020000u);            /* DMA1: not the board's */
    regmodel_sync();
    CHECK(regmodel.errors == 1u, "unexpected register: %u errors", regmodel.errors);
    (void)ROBOT_REG(0x40005400u);            /* I2C1 with its clock off */
    regmodel_sync();
    CHECK(regmodel.errors == 2u, "clock off: %u errors", regmodel.errors);
    regmodel.errors = 0u;
}

/* ---- main ----------------------------------------------------------------------------------------------------- */

#define CASE(n) {#n, case_##n}
static const c_test_t cases[] = {
    CASE(step_init), CASE(step_en_polarity), CASE(step_forward), CASE(step_reverse),
    CASE(step_long_intervals), CASE(step_min_clamp), CASE(step_retime_shorter), CASE(step_retime_longer),
    CASE(step_retime_reverse), CASE(step_retime_due), CASE(step_retime_from_standstill), CASE(step_retime_sweep),
    CASE(step_stop),
    CASE(step_hsi_clock), CASE(step_under_load),
    CASE(i2c_setup), CASE(i2c_setup_hsi), CASE(i2c_who_am_i), CASE(i2c_read_1), CASE(i2c_read_2),
    CASE(i2c_read_14), CASE(i2c_read_lengths), CASE(i2c_write), CASE(i2c_nack), CASE(i2c_data_nack),
    CASE(i2c_stuck_sb), CASE(i2c_stuck_sda), CASE(i2c_stuck_forever), CASE(i2c_boot_recovery), CASE(i2c_async),
    CASE(adc_round_robin), CASE(adc_saturation), CASE(adc_single_channel), CASE(adc_restart),
    CASE(adc_calibration_stuck),
    CASE(reset_power), CASE(reset_pin), CASE(reset_watchdog), CASE(reset_wwdg), CASE(reset_software),
    CASE(reset_low_power), CASE(watchdog_timeout), CASE(watchdog_kick), CASE(uart), CASE(model_errors),
    CASE(spi_init), CASE(spi_hsi_clock), CASE(spi_transfer), CASE(spi_stuck), CASE(radio_ce), CASE(radio_irq),
};

/* After each case: what the register model saw (an access it does not allow). */
static void model_errors(void)
{
    regmodel_sync();
    CHECK(regmodel.errors == 0u, "model: %u errors, the first: %s", regmodel.errors, regmodel.first_error);
}

int main(int argc, char **argv)
{
    return c_test_main(cases, sizeof cases / sizeof cases[0], model_errors, argc, argv);
}
