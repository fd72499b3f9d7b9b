/*
 * Host tests of the ATmega328P robot board layer (robot_board_atmega328p.c, compiled
 * unchanged against the stand-in avr headers) on the register model (regmodel.h).
 *
 *   robot_board_test             every test
 *   robot_board_test NAME...     the named tests
 *   robot_board_test --list      the test names
 *
 * Each test prints "ok NAME" or one "FAIL NAME: line N: ..." per failed check; the exit
 * status is 1 if any check failed.  Run by tests/test_robot_avr_board.py.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define REGMODEL_ADDRESSES              /* a register's name is its address (regmodel_peek) */
#include <avr/io.h>

#include "regmodel.h"
#include "robot_hal.h"

#include "../c_test.h"

#define TICKS_PER_MS 16000u
#define BIT(n) ((uint8_t)(1u << (n)))

#define HAL_CYCLES_COST 40u              /* cycles a hal_cycles() call takes on the AVR, about */

/* The board's only other dependency: hal_cycles, the CPU cycles (the model's clock).  A call
 * takes time (its TCNT1 and TIFR1 accesses and arithmetic), in which interrupts are taken. */
uint32_t hal_cycles(void)
{
    regmodel_run(HAL_CYCLES_COST);
    return regmodel_now();
}

void regmodel_hung(void)
{
    printf("FAIL %s: the model's clock passed %lu cycles: a wait without end\n", c_test_name,
           (unsigned long)REGMODEL_CLOCK_LIMIT);
    exit(1);
}


/* The state after reset and hal_init: Timer1 clk/1 with its overflow interrupt, USART0 on. */
static void boot(void)
{
    regmodel_reset();
    regmodel_poke(TCCR1B, BIT(CS10));
    regmodel_poke(TIMSK1, BIT(TOIE1));
    regmodel_poke(UCSR0A, (uint8_t)(regmodel_peek(UCSR0A) | BIT(U2X0)));
    regmodel_poke(UCSR0B, (uint8_t)(BIT(RXEN0) | BIT(TXEN0) | BIT(RXCIE0)));
    regmodel_poke(SREG, 0x80u);
}

/* Run until channel ch has pulsed `pulses` times in all (bounded). */
static void run_to_pulses(uint8_t ch, uint32_t pulses, uint32_t max_ticks)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[ch];
    uint32_t t0 = regmodel_now();
    while (c->pulses < pulses && regmodel_now() - t0 < max_ticks) regmodel_run(1u);
}

/* Every interval between the logged rises from index `from` is `interval`. */
static void check_intervals(uint8_t ch, uint32_t from, uint32_t interval, int line)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[ch];
    uint32_t k;
    for (k = from + 1u; k < c->n; k++) {
        c_check(c->rise[k] - c->rise[k - 1u] == interval, line, "ch %u: rise %lu after %lu cycles, not %lu",
              (unsigned)ch, (unsigned long)k, (unsigned long)(c->rise[k] - c->rise[k - 1u]), (unsigned long)interval);
    }
}

/* ==== steppers ==== */

static void test_stepper_init(void)
{
    const regmodel_pins_t *p = regmodel_pins();
    uint8_t pins = (uint8_t)(BIT(PD2) | BIT(PD3) | BIT(PD5) | BIT(PD6));
    boot();
    robot_stepper_init();
    regmodel_sync();
    CHECK((regmodel_peek(DDRD) & pins) == pins, "STEP/DIR not outputs: DDRD %02X", regmodel_peek(DDRD));
    CHECK(!(regmodel_peek(PORTD) & (BIT(PD2) | BIT(PD3))), "a STEP pin high after init");
    CHECK(p->ch[0].dir_level == 1u && p->ch[1].dir_level == 0u, "DIR not forwards (left high, right low)");
    CHECK(regmodel_peek(DDRB) & BIT(PB0), "EN not an output");
    CHECK(regmodel_peek(PORTB) & BIT(PB0), "EN low (drivers enabled) after init");
    CHECK(p->en_low_edges == 0u, "EN went low during init (%lu times)", (unsigned long)p->en_low_edges);
    CHECK(regmodel_peek(TIMSK1) == BIT(TOIE1), "TIMSK1 %02X: compare interrupts on, or hal_init's overflow lost",
          regmodel_peek(TIMSK1));
    regmodel_run(300000u);
    CHECK(p->ch[0].pulses == 0u && p->ch[1].pulses == 0u, "pulses without a command");
    CHECK(robot_stepper_position(0) == 0 && robot_stepper_position(1) == 0, "positions not zero");
}

static void test_stepper_enable(void)
{
    const regmodel_pins_t *p = regmodel_pins();
    boot();
    robot_stepper_init();
    robot_stepper_enable(1u);
    regmodel_sync();
    CHECK(p->en_low == 1u, "enable(1) did not drive EN low");
    robot_stepper_enable(0u);
    regmodel_sync();
    CHECK(p->en_low == 0u, "enable(0) left EN low");
    CHECK(regmodel_peek(PORTB) & BIT(PB0), "enable(0): PB0 not high");
    robot_stepper_enable(1u);
    regmodel_sync();
    CHECK(p->en_low == 1u && p->en_low_edges == 2u, "EN low edges %lu, not 2", (unsigned long)p->en_low_edges);
}

static void test_stepper_forward_left(void)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    uint32_t t0, k;
    boot();
    robot_stepper_init();
    robot_stepper_enable(1u);
    t0 = regmodel_now();
    robot_stepper_command(0u, 4000u, 0u);
    regmodel_run(100u * 4000u + 2000u);
    CHECK(c->pulses == 100u, "%lu pulses in 100.5 intervals, not 100", (unsigned long)c->pulses);
    CHECK(c->n > 0u && c->rise[0] - t0 >= 4000u && c->rise[0] - t0 < 4000u + 64u,
          "first pulse %lu cycles after the command, not one interval", (unsigned long)(c->rise[0] - t0));
    check_intervals(0u, 0u, 4000u, __LINE__);
    for (k = 0u; k < c->n; k++) {
        CHECK(c->dir_high[k] == 1u, "pulse %lu: DIR low (left forwards is high)", (unsigned long)k);
        CHECK(c->enabled[k] == 1u, "pulse %lu with the drivers disabled", (unsigned long)k);
    }
    CHECK(c->min_width >= 32u, "STEP high %lu cycles, below 2 us", (unsigned long)c->min_width);
    CHECK(robot_stepper_position(0) == (int32_t)c->pulses, "position %ld, pulses %lu",
          (long)robot_stepper_position(0), (unsigned long)c->pulses);
    CHECK(regmodel_pins()->ch[1].pulses == 0u && robot_stepper_position(1) == 0, "the right channel pulsed");
}

static void test_stepper_reverse_right(void)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[1];
    uint32_t k;
    boot();
    robot_stepper_init();
    robot_stepper_command(1u, 3000u, 1u);
    regmodel_run(50u * 3000u + 1000u);
    CHECK(c->pulses == 50u, "%lu pulses, not 50", (unsigned long)c->pulses);
    check_intervals(1u, 0u, 3000u, __LINE__);
    for (k = 0u; k < c->n; k++) {
        CHECK(c->dir_high[k] == 1u, "pulse %lu: DIR low (the mirrored right motor backwards is high)",
              (unsigned long)k);
    }
    CHECK(c->min_width >= 32u, "STEP high %lu cycles, below 2 us", (unsigned long)c->min_width);
    CHECK(robot_stepper_position(1) == -(int32_t)c->pulses, "position %ld, pulses %lu",
          (long)robot_stepper_position(1), (unsigned long)c->pulses);
    CHECK(regmodel_pins()->ch[0].pulses == 0u, "the left channel pulsed");
}

/* Intervals around and beyond the 16-bit counter, and one raised to the minimum. */
static void test_stepper_intervals(void)
{
    static const uint32_t asked[] = {1600u, 4000u, 65535u, 65536u, 65537u, 70000u, 131072u, 200000u, 100u};
    size_t i;
    for (i = 0u; i < sizeof asked / sizeof asked[0]; i++) {
        const regmodel_steps_t *c = &regmodel_pins()->ch[0];
        uint32_t want = asked[i] < ROBOT_STEP_MIN_TICKS ? ROBOT_STEP_MIN_TICKS : asked[i];
        uint32_t t0;
        boot();
        robot_stepper_init();
        t0 = regmodel_now();
        robot_stepper_command(0u, asked[i], 0u);
        regmodel_run(5u * want + want / 2u);
        CHECK(c->pulses == 5u, "interval %lu: %lu pulses in 5.5 intervals", (unsigned long)asked[i],
              (unsigned long)c->pulses);
        CHECK(c->n > 0u && c->rise[0] - t0 >= want && c->rise[0] - t0 < want + 64u,
              "interval %lu: first pulse after %lu cycles", (unsigned long)asked[i], (unsigned long)(c->rise[0] - t0));
        check_intervals(0u, 0u, want, __LINE__);
    }
}

/* ==== a new command while running (robot_hal.h): the next pulse one new interval after the last
 * pulse, at least ROBOT_STEP_MIN_TICKS after the command, in the new direction ==== */

#define RISE_LATENCY 64u                 /* a compare written by the command to its rise, at most */

typedef struct {
    uint32_t last;                       /* the last rise before the command took the channel */
    uint32_t tc, tc_end;                 /* the command called, returned */
    uint32_t n0;                         /* log index of the first rise after the command */
    uint32_t dir_changes;                /* DIR edges before the command */
} command_at_t;

/* Channel 0 forwards at `from` ticks; `after` cycles after its `pulses`-th rise the command (to, reverse). */
static command_at_t command_after_pulse(uint32_t from, uint32_t pulses, uint32_t after, uint32_t to,
                                        uint8_t reverse)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    command_at_t k;
    boot();
    robot_stepper_init();
    robot_stepper_command(0u, from, 0u);
    run_to_pulses(0u, pulses, (pulses + 1u) * from);
    k.last = c->last_rise;
    if (regmodel_now() - k.last < after) regmodel_run(after - (regmodel_now() - k.last));
    k.dir_changes = c->dir_changes;
    k.tc = regmodel_now();
    robot_stepper_command(0u, to, reverse);
    k.tc_end = regmodel_now();
    k.last = c->last_rise;                          /* a compare taken before the command locked */
    k.n0 = c->n;
    return k;
}

/* The contract's next pulse: last + to, or, when that is less than ROBOT_STEP_MIN_TICKS after the
 * command, ROBOT_STEP_MIN_TICKS after the moment the command read the counter (in tc..tc_end). */
static int next_pulse_ok(const command_at_t *k, uint32_t rise, uint32_t to)
{
    uint32_t at = k->last + to;
    if ((int32_t)(at - (k->tc_end + ROBOT_STEP_MIN_TICKS)) >= 0) return rise == at;
    return (int32_t)(rise - at) >= 0 && (int32_t)(rise - (k->tc + ROBOT_STEP_MIN_TICKS)) >= 0
           && (int32_t)(rise - (k->tc_end + ROBOT_STEP_MIN_TICKS + RISE_LATENCY)) < 0;
}

/* Every pulse counted as DIR showed at its rise (left: DIR high forwards). */
static void check_position_by_dir(int line)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    int32_t want = 0;
    uint32_t k;
    for (k = 0u; k < c->n; k++) want += c->dir_high[k] ? 1 : -1;
    c_check(c->n == c->pulses && robot_stepper_position(0) == want, line, "position %ld, the pulses by DIR %ld",
          (long)robot_stepper_position(0), (long)want);
}

/* A command (from, after, to, reverse) while running: the next pulse as the contract has it, the
 * ones after it `to` apart, all in the new direction, DIR changed at the command only. */
static void check_retime(uint32_t from, uint32_t after, uint32_t to, uint8_t reverse, int line)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    command_at_t k = command_after_pulse(from, 3u, after, to, reverse);
    uint32_t i, setup;
    if (to < ROBOT_STEP_MIN_TICKS) to = ROBOT_STEP_MIN_TICKS;
    run_to_pulses(0u, k.n0 + 4u, 5u * (to + from));
    regmodel_run(100u);
    c_check(c->n == k.n0 + 4u, line, "from %lu, %lu after a pulse, to %lu: %lu pulses after the command, not 4",
          (unsigned long)from, (unsigned long)after, (unsigned long)to, (unsigned long)(c->n - k.n0));
    if (c->n != k.n0 + 4u) return;
    c_check(next_pulse_ok(&k, c->rise[k.n0], to), line,
          "from %lu, %lu after a pulse, to %lu: the next pulse %lu after the last, the command %lu..%lu after it",
          (unsigned long)from, (unsigned long)after, (unsigned long)to, (unsigned long)(c->rise[k.n0] - k.last),
          (unsigned long)(k.tc - k.last), (unsigned long)(k.tc_end - k.last));
    check_intervals(0u, k.n0, to, line);
    for (i = 0u; i < c->n; i++) {
        uint8_t want = i < k.n0 ? 1u : (uint8_t)!reverse;
        c_check(c->dir_high[i] == want, line, "from %lu, %lu after a pulse, to %lu: pulse %lu with DIR %u",
              (unsigned long)from, (unsigned long)after, (unsigned long)to, (unsigned long)i, (unsigned)c->dir_high[i]);
    }
    c_check(c->dir_changes == k.dir_changes + (reverse ? 1u : 0u), line, "DIR changed %lu times at the command",
          (unsigned long)(c->dir_changes - k.dir_changes));
    if (reverse) {
        setup = c->rise[k.n0] - c->last_dir_change;
        c_check(c->last_dir_change >= k.tc && c->last_dir_change <= k.tc_end, line, "DIR not changed by the command");
        c_check(setup + (k.tc_end - k.tc) >= ROBOT_STEP_MIN_TICKS, line, "DIR set up %lu cycles before the pulse",
              (unsigned long)setup);
    }
    c_check(c->dir_while_high == 0u, line, "DIR changed while STEP was high");
    c_check(robot_stepper_position(0) == (int32_t)k.n0 - (reverse ? 4 : -4), line, "position %ld, not %ld",
          (long)robot_stepper_position(0), (long)((int32_t)k.n0 - (reverse ? 4 : -4)));
}

/* A shorter interval: the pending pulse re-timed to last + new, not earlier than MIN after the command
 * (within one compare step, in the first step of a long interval, in its half-wrap waits, to a long one),
 * and a second command timed from the pulses of the first (not from the re-timed interval). */
static void test_stepper_retime_shorter(void)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    command_at_t k;
    check_retime(20000u, 3000u, 6000u, 0u, __LINE__);      /* 14000 cycles earlier than armed */
    check_retime(20000u, 5000u, 6000u, 0u, __LINE__);      /* last + 6000 is 1000 after the command: MIN */
    check_retime(20000u, 12000u, 6000u, 0u, __LINE__);     /* last + 6000 has passed: MIN after the command */
    check_retime(20000u, 3000u, 1000u, 0u, __LINE__);      /* raised to MIN, MIN after the command */
    check_retime(100000u, 20000u, 70000u, 0u, __LINE__);   /* in the first compare step of a long interval */
    check_retime(100000u, 60000u, 65000u, 0u, __LINE__);   /* in its half-wrap waits */
    check_retime(300000u, 1000u, 131072u, 0u, __LINE__);   /* to a long interval, re-armed in half wraps */

    k = command_after_pulse(20000u, 2u, 12000u, 6000u, 0u); /* its pulse MIN after it, then 6000 apart */
    run_to_pulses(0u, k.n0 + 2u, 20000u);
    CHECK(c->n == k.n0 + 2u, "%lu pulses after the first command, not 2", (unsigned long)(c->n - k.n0));
    if (c->n != k.n0 + 2u) return;
    k.last = c->last_rise;
    regmodel_run(1000u - (regmodel_now() - k.last));
    k.tc = regmodel_now();
    robot_stepper_command(0u, 3000u, 0u);                   /* 1000 after a pulse: the next one 2000 later */
    k.tc_end = regmodel_now();
    k.n0 = c->n;
    run_to_pulses(0u, k.n0 + 2u, 10000u);
    CHECK(c->n == k.n0 + 2u, "%lu pulses after the second command, not 2", (unsigned long)(c->n - k.n0));
    if (c->n != k.n0 + 2u) return;
    CHECK(next_pulse_ok(&k, c->rise[k.n0], 3000u), "the second command: the next pulse %lu after the last, not 3000",
          (unsigned long)(c->rise[k.n0] - k.last));
    check_intervals(0u, k.n0, 3000u, __LINE__);
}

/* A longer interval delays the pending pulse to last + new. */
static void test_stepper_retime_longer(void)
{
    check_retime(5000u, 2000u, 9000u, 0u, __LINE__);
    check_retime(5000u, 4500u, 6000u, 0u, __LINE__);       /* last + 6000: 1500 after the command, MIN */
    check_retime(5000u, 1000u, 200000u, 0u, __LINE__);     /* beyond 16 bits */
    check_retime(70000u, 50000u, 300000u, 0u, __LINE__);   /* from the waits of a long one */
}

/* A direction change takes effect on the very next pulse (DIR written at the command, the pulse at
 * least MIN away), at the old interval, a shorter or a longer one. */
static void test_stepper_retime_reverse(void)
{
    check_retime(5000u, 2000u, 5000u, 1u, __LINE__);
    check_retime(5000u, 4900u, 3000u, 1u, __LINE__);       /* MIN after the command */
    check_retime(5000u, 1000u, 8000u, 1u, __LINE__);
    check_retime(100000u, 40000u, 4000u, 1u, __LINE__);
}

/* A compare already due (its flag set, the interrupt held off) is not disturbed: its pulse comes at
 * once, the next one a new interval after it; each pulse counted as DIR showed. */
static void test_stepper_retime_due(void)
{
    static const uint8_t reverse[] = {0u, 1u};
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    size_t i;
    for (i = 0u; i < sizeof reverse; i++) {
        uint32_t last, tc_end, n0;
        uint16_t ocr;
        boot();
        robot_stepper_init();
        robot_stepper_command(0u, 5000u, 0u);
        run_to_pulses(0u, 3u, 20000u);
        last = c->last_rise;
        regmodel_poke(SREG, 0u);                    /* the interrupts held off past the compare */
        regmodel_run(5000u + 200u - (regmodel_now() - last));
        ocr = regmodel_peek16(OCR1A);
        CHECK(regmodel_peek(TIFR1) & BIT(OCF1A), "test premise: the compare not due");
        robot_stepper_command(0u, 2000u, reverse[i]);
        tc_end = regmodel_now();
        CHECK(regmodel_peek16(OCR1A) == ocr, "reverse %u: the due compare moved by %d", (unsigned)reverse[i],
              (int)(int16_t)(uint16_t)(regmodel_peek16(OCR1A) - ocr));
        n0 = c->n;
        regmodel_poke(SREG, 0x80u);
        run_to_pulses(0u, n0 + 4u, 20000u);
        regmodel_run(100u);
        CHECK(c->n == n0 + 4u, "reverse %u: %lu pulses after the command", (unsigned)reverse[i],
              (unsigned long)(c->n - n0));
        if (c->n != n0 + 4u) continue;
        CHECK(c->rise[n0] - tc_end < RISE_LATENCY, "reverse %u: the due pulse %lu cycles after the command",
              (unsigned)reverse[i], (unsigned long)(c->rise[n0] - tc_end));
        CHECK(c->rise[n0 + 1u] == last + 5000u + 2000u, "reverse %u: the pulse after it %ld cycles after the "
              "due compare, not the new 2000", (unsigned)reverse[i], (long)(c->rise[n0 + 1u] - (last + 5000u)));
        check_intervals(0u, n0 + 1u, 2000u, __LINE__);
        for (n0 = n0 + 1u; n0 < c->n; n0++)
            CHECK(c->dir_high[n0] == (uint8_t)!reverse[i], "reverse %u: pulse %lu with DIR %u", (unsigned)reverse[i],
                  (unsigned long)n0, (unsigned)c->dir_high[n0]);
        CHECK(c->dir_while_high == 0u, "DIR changed while STEP was high");
        check_position_by_dir(__LINE__);
    }
}

/* From a standstill with a long first interval (0.5 s), a short command pulses MIN after it, and a
 * ramp of commands every 5 ms follows each at once (before, the first 0.5 s of commands were lost). */
static void test_stepper_retime_from_standstill(void)
{
    static const uint32_t ramp[] = {40000u, 20000u, 12000u, 8000u, 6000u, 4000u};
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    uint32_t tc, tc_end, t0, i, k;
    boot();
    robot_stepper_init();
    robot_stepper_command(0u, 8000000u, 0u);
    regmodel_run(10u * TICKS_PER_MS);
    tc = regmodel_now();
    robot_stepper_command(0u, 4000u, 0u);
    tc_end = regmodel_now();
    regmodel_run(ROBOT_STEP_MIN_TICKS + RISE_LATENCY + 5u * 4000u);
    CHECK(c->n == 6u, "%lu pulses in MIN + 5 intervals of the command, not 6", (unsigned long)c->n);
    CHECK(c->n > 0u && c->rise[0] - tc >= ROBOT_STEP_MIN_TICKS
              && c->rise[0] - tc_end < ROBOT_STEP_MIN_TICKS + RISE_LATENCY,
          "the first pulse %lu cycles after the command, not MIN", (unsigned long)(c->n ? c->rise[0] - tc : 0u));
    check_intervals(0u, 0u, 4000u, __LINE__);

    boot();
    robot_stepper_init();
    robot_stepper_command(0u, 8000000u, 0u);
    regmodel_run(5u * TICKS_PER_MS);
    t0 = regmodel_now();
    for (i = 0u; i < sizeof ramp / sizeof ramp[0]; i++) {
        uint32_t n0 = c->n;
        tc = regmodel_now();
        robot_stepper_command(0u, ramp[i], 0u);
        regmodel_run(5u * TICKS_PER_MS - (regmodel_now() - tc));
        CHECK(c->n >= n0 + 5u * TICKS_PER_MS / ramp[i] - 1u, "ramp %lu: %lu pulses in 5 ms at %lu", (unsigned long)i,
              (unsigned long)(c->n - n0), (unsigned long)ramp[i]);
        for (k = n0 + 1u; k < c->n; k++)
            CHECK(c->rise[k] - c->rise[k - 1u] >= ramp[i], "ramp %lu: pulses %lu cycles apart, below %lu",
                  (unsigned long)i, (unsigned long)(c->rise[k] - c->rise[k - 1u]), (unsigned long)ramp[i]);
    }
    CHECK(c->n > 0u && c->rise[0] - t0 < ROBOT_STEP_MIN_TICKS + RISE_LATENCY, "the first pulse %lu cycles after "
          "the ramp's first command", (unsigned long)(c->n ? c->rise[0] - t0 : 0u));
}

/* The command at every cycle around the armed compare (and every 37th elsewhere): the next pulse as
 * the contract has it (re-timed), or, the compare due as the command took the channel, at once and
 * the one after it a new interval after the due compare; never both halves (a stale compare flag:
 * the re-timed compare with the old match's interrupt). */
static void test_stepper_retime_sweep(void)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    uint32_t after, fails = 0u, dues = 0u, retimes = 0u;
    for (after = 100u; after < 5300u; after += (after >= 4900u && after < 5100u) ? 1u : 37u) {
        command_at_t k = command_after_pulse(5000u, 3u, after, 3000u, 1u);
        uint32_t r1, r2;
        int retimed, due;
        run_to_pulses(0u, k.n0 + 3u, 20000u);
        if (c->n != k.n0 + 3u) {
            CHECK(0, "%lu after a pulse: %lu pulses after the command", (unsigned long)after,
                  (unsigned long)(c->n - k.n0));
            fails++;
            continue;
        }
        r1 = c->rise[k.n0];
        r2 = c->rise[k.n0 + 1u];
        retimed = next_pulse_ok(&k, r1, 3000u) && r2 - r1 == 3000u && c->dir_high[k.n0] == 0u;
        due = r1 - k.tc_end < RISE_LATENCY && r2 == k.last + 5000u + 3000u;
        if (retimed) retimes++; else if (due) dues++;
        if (!(retimed || due) || c->rise[k.n0 + 2u] - r2 != 3000u || c->dir_high[k.n0 + 1u] != 0u
            || c->dir_while_high != 0u) {
            if (fails++ < 8u)
                CHECK(0, "%lu after a pulse (the command %lu..%lu): pulses %lu, %lu, %lu after the last, DIR %u %u",
                      (unsigned long)after, (unsigned long)(k.tc - k.last), (unsigned long)(k.tc_end - k.last),
                      (unsigned long)(r1 - k.last), (unsigned long)(r2 - k.last),
                      (unsigned long)(c->rise[k.n0 + 2u] - k.last), (unsigned)c->dir_high[k.n0],
                      (unsigned)c->dir_high[k.n0 + 1u]);
        }
        check_position_by_dir(__LINE__);
    }
    CHECK(fails == 0u, "%lu commands off the contract", (unsigned long)fails);
    CHECK(retimes > 0u && dues > 0u, "test premise: %lu commands re-timed, %lu on a due compare",
          (unsigned long)retimes, (unsigned long)dues);
}

static void test_stepper_stop(void)
{
    const regmodel_steps_t *c = &regmodel_pins()->ch[0];
    uint32_t pulses, t1;
    boot();
    robot_stepper_init();
    robot_stepper_command(0u, 4000u, 1u);
    run_to_pulses(0u, 5u, 100000u);
    regmodel_run(1000u);
    robot_stepper_command(0u, 0u, 0u);
    pulses = c->pulses;
    regmodel_run(300000u);
    CHECK(c->pulses == pulses, "%lu pulses after the stop", (unsigned long)(c->pulses - pulses));
    CHECK(robot_stepper_position(0) == -5, "position %ld, not -5", (long)robot_stepper_position(0));
    CHECK(regmodel_peek(TIFR1) & BIT(TOV1), "test premise: no timer overflow pending");
    t1 = regmodel_now();
    robot_stepper_command(0u, 6000u, 0u);
    CHECK(regmodel_peek(TIFR1) & BIT(TOV1), "the restart cleared TOV1 (hal_cycles' overflow flag)");
    regmodel_run(3u * 6000u + 100u);
    CHECK(c->pulses == pulses + 3u, "%lu pulses after the restart, not 3", (unsigned long)(c->pulses - pulses));
    CHECK(c->n > pulses && c->rise[pulses] - t1 >= 6000u && c->rise[pulses] - t1 < 6000u + 64u,
          "restarted: first pulse %lu cycles after the command", (unsigned long)(c->rise[pulses] - t1));
    CHECK(c->dir_while_high == 0u && c->min_dir_setup >= 4000u - 64u, "DIR set up %lu cycles before a pulse",
          (unsigned long)c->min_dir_setup);
    CHECK(c->rise[pulses] - c->last_dir_change >= 6000u - 64u, "restarted forwards: DIR set up %lu cycles before",
          (unsigned long)(c->rise[pulses] - c->last_dir_change));
    CHECK(robot_stepper_position(0) == -2, "position %ld, not -5 + 3", (long)robot_stepper_position(0));
}

static void test_stepper_both_channels(void)
{
    const regmodel_pins_t *p = regmodel_pins();
    uint32_t k, ticks = 50u * TICKS_PER_MS;
    boot();
    robot_stepper_init();
    robot_stepper_enable(1u);
    robot_stepper_command(0u, 1600u, 0u);
    robot_stepper_command(1u, 2300u, 0u);
    regmodel_run(ticks);
    CHECK(p->ch[0].pulses == ticks / 1600u || p->ch[0].pulses + 1u == ticks / 1600u, "left: %lu pulses",
          (unsigned long)p->ch[0].pulses);
    CHECK(p->ch[1].pulses == ticks / 2300u || p->ch[1].pulses + 1u == ticks / 2300u, "right: %lu pulses",
          (unsigned long)p->ch[1].pulses);
    for (k = 1u; k < p->ch[1].n; k++) {          /* the left interrupt may delay the right one */
        uint32_t d = p->ch[1].rise[k] - p->ch[1].rise[k - 1u];
        CHECK(d + 300u >= 2300u && d <= 2300u + 300u, "right: an interval of %lu", (unsigned long)d);
    }
    for (k = 0u; k < p->ch[1].n; k++) CHECK(p->ch[1].dir_high[k] == 0u, "right forwards with DIR high");
    CHECK(robot_stepper_position(0) == (int32_t)p->ch[0].pulses, "left position");
    CHECK(robot_stepper_position(1) == (int32_t)p->ch[1].pulses, "right position (forwards: +)");
    CHECK(p->ch[0].min_width >= 32u && p->ch[1].min_width >= 32u, "a pulse below 2 us");
}

/* Timer1's TEMP byte: the main loop reads TCNT1L, the compare interrupt runs (in the next
 * 256-cycle block), the main loop reads TCNT1H: the high byte latched by its own read. */
static void test_stepper_timer_temp(void)
{
    uint8_t latched, high;
    uint32_t read_at, compa;
    boot();
    robot_stepper_init();
    while ((regmodel_now() & 0xFFu) != 0xFEu) regmodel_run(1u);
    robot_stepper_command(0u, 0x1000u, 0u);         /* compare matches early in a 256-cycle block */
    while ((uint16_t)(regmodel_peek16(OCR1A) - (uint16_t)regmodel_now()) != 12u) regmodel_run(1u);
    compa = regmodel_pins()->compa_isr;
    (void)*regmodel_io8(TCNT1L);                    /* an access of the main loop */
    read_at = regmodel_now();
    latched = regmodel_peek(TCNT1H);
    regmodel_run(60u);
    CHECK(regmodel_pins()->compa_isr == compa + 1u, "the compare interrupt did not run in between");
    CHECK((regmodel_now() >> 8) != (read_at >> 8), "test premise: the interrupt ran in the same 256-cycle block");
    high = *regmodel_io8(TCNT1H);
    CHECK(high == latched, "TCNT1H read %02X after the interrupt, latched %02X: TEMP not restored", high, latched);
}

/* ==== I2C ==== */

static void i2c_boot(void)
{
    regmodel_twi_t *t;
    int k;
    boot();
    robot_i2c_init();
    t = regmodel_twi();
    t->regs[0x75] = 0x68u;
    for (k = 0; k < 14; k++) t->regs[0x3B + k] = (uint8_t)(0xA0 + 7 * k);
}

static void test_i2c_init(void)
{
    uint32_t scl;
    i2c_boot();
    scl = 16000000u / (16u + 2u * regmodel_peek(TWBR) * (1u << (2u * (regmodel_peek(TWSR) & 3u))));
    CHECK(scl == 400000u, "SCL %lu Hz", (unsigned long)scl);
    CHECK(regmodel_peek(TWCR) & BIT(TWEN), "TWI not enabled");
    CHECK((regmodel_peek(PORTC) & 0x30u) == 0x30u, "no pull-ups on SDA/SCL");
}

static void test_i2c_who_am_i(void)
{
    const regmodel_twi_t *t;
    uint8_t id = 0u;
    int8_t r;
    i2c_boot();
    t = regmodel_twi();
    r = robot_i2c_read_reg(0x68u, 0x75u, &id, 1u);
    regmodel_run(200u);
    CHECK(r == ROBOT_I2C_OK, "read_reg returned %d", r);
    CHECK(id == 0x68u, "WHO_AM_I %02X", id);
    CHECK(t->starts == 1u && t->repeated_starts == 1u && t->stops == 1u, "START %lu, repeated %lu, STOP %lu",
          (unsigned long)t->starts, (unsigned long)t->repeated_starts, (unsigned long)t->stops);
    CHECK(t->addr_acks == 2u && t->written == 1u, "address ACKs %lu, bytes written %lu",
          (unsigned long)t->addr_acks, (unsigned long)t->written);
    CHECK(t->read_nacked == 1u && t->read_acked == 0u, "the only byte ACKed");
    CHECK(t->owner == 0u, "the bus not released");
    CHECK(t->isr_calls == 6u, "%lu TWI interrupts, not 6 (START, 2 addresses, register, repeated START, the byte)",
          (unsigned long)t->isr_calls);
}

static void test_i2c_write(void)
{
    static const uint8_t bytes[] = {0x6Bu, 0x01u, 0x02u};
    const regmodel_twi_t *t;
    int8_t r;
    i2c_boot();
    t = regmodel_twi();
    r = robot_i2c_write(0x68u, bytes, 3u);
    regmodel_run(200u);
    CHECK(r == ROBOT_I2C_OK, "write returned %d", r);
    CHECK(t->regs[0x6B] == 0x01u && t->regs[0x6C] == 0x02u, "registers %02X %02X", t->regs[0x6B], t->regs[0x6C]);
    CHECK(t->starts == 1u && t->repeated_starts == 0u && t->stops == 1u && t->written == 3u, "not one write");
}

static void check_burst(const uint8_t *data, int line)
{
    int k;
    for (k = 0; k < 14; k++) {
        c_check(data[k] == regmodel_twi()->regs[0x3B + k], line, "byte %d: %02X, not %02X", k, data[k],
              regmodel_twi()->regs[0x3B + k]);
    }
}

static void test_i2c_burst_blocking(void)
{
    const regmodel_twi_t *t;
    uint8_t data[15];
    int8_t r;
    i2c_boot();
    t = regmodel_twi();
    memset(data, 0x55, sizeof data);
    r = robot_i2c_read_reg(0x68u, 0x3Bu, data, 14u);
    CHECK(r == ROBOT_I2C_OK, "read_reg returned %d", r);
    check_burst(data, __LINE__);
    CHECK(data[14] == 0x55u, "a byte written beyond the 14");
    CHECK(t->read_acked == 13u && t->read_nacked == 1u, "ACKed %lu, NACKed %lu (13 and the last)",
          (unsigned long)t->read_acked, (unsigned long)t->read_nacked);
}

static void test_i2c_burst_async(void)
{
    const regmodel_twi_t *t;
    uint8_t data[15];
    uint32_t t0, polls = 0u;
    int8_t r;
    i2c_boot();
    t = regmodel_twi();
    memset(data, 0x55, sizeof data);
    t0 = regmodel_now();
    r = robot_i2c_start_read(0x68u, 0x3Bu, data, 14u);
    CHECK(r == ROBOT_I2C_OK, "start_read returned %d", r);
    CHECK(regmodel_now() - t0 < 200u, "start_read took %lu cycles", (unsigned long)(regmodel_now() - t0));
    CHECK(robot_i2c_poll() == ROBOT_I2C_BUSY, "not busy right after the start");
    do {
        regmodel_run(500u);
        r = robot_i2c_poll();
        polls++;
    } while (r == ROBOT_I2C_BUSY && polls < 100u);
    CHECK(r == ROBOT_I2C_OK, "poll returned %d", r);
    check_burst(data, __LINE__);
    CHECK(data[14] == 0x55u, "a byte written beyond the 14");
    CHECK(t->isr_calls == 19u, "%lu TWI interrupts, not 19 (START, 2 addresses, register, repeated START, 14 bytes)",
          (unsigned long)t->isr_calls);
    CHECK(t->read_acked == 13u && t->read_nacked == 1u && t->stops == 1u, "not 13 ACKs, a NACK and a STOP");
    CHECK(robot_i2c_poll() == ROBOT_I2C_OK, "a second poll not idle");
    regmodel_run(200u);
    CHECK(t->owner == 0u && t->starts == 1u, "the bus not released, or restarted");
    r = robot_i2c_read_reg(0x68u, 0x75u, data, 1u);
    CHECK(r == ROBOT_I2C_OK && data[0] == 0x68u, "a blocking read afterwards: %d", r);
}

static void test_i2c_nack(void)
{
    static const uint8_t bytes[] = {0x6Bu, 0x00u};
    const regmodel_twi_t *t;
    uint8_t data[2] = {0u, 0u};
    int8_t r;
    int polls = 0;
    i2c_boot();
    t = regmodel_twi();
    r = robot_i2c_read_reg(0x50u, 0x75u, data, 1u);
    regmodel_run(200u);
    CHECK(r == ROBOT_I2C_NACK, "read_reg of an absent device returned %d", r);
    CHECK(t->addr_nacks == 1u && t->stops == 1u && t->owner == 0u, "no STOP after the NACK");
    r = robot_i2c_write(0x50u, bytes, 2u);
    CHECK(r == ROBOT_I2C_NACK, "write to an absent device returned %d", r);
    CHECK(robot_i2c_start_read(0x50u, 0x3Bu, data, 2u) == ROBOT_I2C_OK, "start_read refused");
    do {
        regmodel_run(500u);
        r = robot_i2c_poll();
    } while (r == ROBOT_I2C_BUSY && ++polls < 100);
    CHECK(r == ROBOT_I2C_NACK, "the interrupt-driven read of an absent device ended %d", r);
    regmodel_run(200u);
    CHECK(t->addr_nacks == 3u && t->stops == 3u && t->owner == 0u, "NACKs %lu STOPs %lu",
          (unsigned long)t->addr_nacks, (unsigned long)t->stops);
    r = robot_i2c_read_reg(0x68u, 0x75u, data, 1u);
    CHECK(r == ROBOT_I2C_OK && data[0] == 0x68u, "the device afterwards: %d", r);
}

static void test_i2c_timeout_blocking(void)
{
    regmodel_twi_t *t;
    uint8_t id = 0u;
    uint32_t t0, took;
    int8_t r;
    i2c_boot();
    t = regmodel_twi();
    t->stuck = 1u;
    t0 = regmodel_now();
    r = robot_i2c_read_reg(0x68u, 0x75u, &id, 1u);
    took = regmodel_now() - t0;
    regmodel_sync();
    CHECK(r == ROBOT_I2C_TIMEOUT, "read_reg on a stuck bus returned %d", r);
    CHECK(took > TICKS_PER_MS && took < TICKS_PER_MS + 1000u, "the wait took %lu cycles, not ~1 ms",
          (unsigned long)took);
    CHECK(t->releases == 1u && !(regmodel_peek(TWCR) & BIT(TWEN)), "the TWI not released (TWEN off)");
    r = robot_i2c_write(0x68u, &id, 1u);
    CHECK(r == ROBOT_I2C_TIMEOUT, "write on a stuck bus returned %d", r);
    t->stuck = 0u;
    r = robot_i2c_read_reg(0x68u, 0x75u, &id, 1u);
    CHECK(r == ROBOT_I2C_OK && id == 0x68u, "after the bus came free: %d, %02X", r, id);
}

static void test_i2c_timeout_async(void)
{
    regmodel_twi_t *t;
    uint8_t data[14];
    uint32_t t0, elapsed = 0u;
    int8_t r;
    i2c_boot();
    t = regmodel_twi();
    t->stuck = 1u;
    t0 = regmodel_now();
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, data, 14u) == ROBOT_I2C_OK, "start_read refused");
    do {
        regmodel_run(1000u);
        elapsed = regmodel_now() - t0;
        r = robot_i2c_poll();
    } while (r == ROBOT_I2C_BUSY && elapsed < 10u * TICKS_PER_MS);
    regmodel_sync();
    CHECK(r == ROBOT_I2C_TIMEOUT, "poll returned %d after %lu cycles", r, (unsigned long)elapsed);
    CHECK(elapsed > 2u * TICKS_PER_MS && elapsed <= 2u * TICKS_PER_MS + 2000u, "timed out after %lu cycles, not ~2 ms",
          (unsigned long)elapsed);
    CHECK(t->releases == 1u, "the TWI not released");
    CHECK(robot_i2c_poll() == ROBOT_I2C_OK, "not idle after the timeout");
    t->stuck = 0u;
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, data, 14u) == ROBOT_I2C_OK, "start_read refused afterwards");
    regmodel_run(2u * TICKS_PER_MS);
    r = robot_i2c_poll();
    CHECK(r == ROBOT_I2C_OK, "the read after the bus came free: %d", r);
    check_burst(data, __LINE__);
}

static void test_i2c_busy_refused(void)
{
    uint8_t data[14], other[2];
    int8_t r;
    int polls = 0;
    i2c_boot();
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, data, 14u) == ROBOT_I2C_OK, "start_read refused");
    CHECK(robot_i2c_start_read(0x68u, 0x75u, other, 1u) == ROBOT_I2C_BUS, "a second start_read accepted");
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, other, 1u) == ROBOT_I2C_BUS, "read_reg during a transfer accepted");
    CHECK(robot_i2c_write(0x68u, other, 1u) == ROBOT_I2C_BUS, "write during a transfer accepted");
    do {
        regmodel_run(500u);
        r = robot_i2c_poll();
    } while (r == ROBOT_I2C_BUSY && ++polls < 100);
    CHECK(r == ROBOT_I2C_OK, "the first transfer ended %d", r);
    check_burst(data, __LINE__);
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, other, 0u) == ROBOT_I2C_BUS, "a 0-byte read accepted");
    CHECK(robot_i2c_read_reg(0x68u, 0x75u, data, 33u) == ROBOT_I2C_BUS, "a 33-byte read accepted");
    CHECK(regmodel_twi()->starts == 1u, "a refused transfer sent a START");
}

static void test_i2c_bus_errors(void)
{
    regmodel_twi_t *t;
    uint8_t id = 0u, data[14];
    int8_t r;
    int polls = 0;
    i2c_boot();
    t = regmodel_twi();
    t->lose_arbitration = 1u;
    r = robot_i2c_read_reg(0x68u, 0x75u, &id, 1u);
    CHECK(r == ROBOT_I2C_BUS, "lost arbitration: %d", r);
    t->bus_error = 1u;
    r = robot_i2c_read_reg(0x68u, 0x75u, &id, 1u);
    CHECK(r == ROBOT_I2C_BUS, "bus error: %d", r);
    t->repeats = 1u;                                /* a TWI that never moves on: steps bounded */
    r = robot_i2c_read_reg(0x68u, 0x75u, &id, 1u);
    CHECK(r == ROBOT_I2C_BUS, "a TWI repeating its status: %d", r);
    t->repeats = 0u;
    regmodel_run(200u);
    t->lose_arbitration = 1u;
    CHECK(robot_i2c_start_read(0x68u, 0x3Bu, data, 14u) == ROBOT_I2C_OK, "start_read refused");
    do {
        regmodel_run(500u);
        r = robot_i2c_poll();
    } while (r == ROBOT_I2C_BUSY && ++polls < 100);
    CHECK(r == ROBOT_I2C_BUS, "lost arbitration, interrupt driven: %d", r);
    regmodel_run(200u);
    r = robot_i2c_read_reg(0x68u, 0x75u, &id, 1u);
    CHECK(r == ROBOT_I2C_OK && id == 0x68u, "afterwards: %d", r);
}

/* ==== ADC ==== */

/* Run until the ADC has converted `n` times in all, asking for a sweep all the while as the
 * application does once a period (bounded: each conversion also waits for the interrupt that
 * starts the next). */
static void run_to_conversions(uint32_t n)
{
    uint32_t t0 = regmodel_now();
    while (regmodel_adc()->n < n && regmodel_now() - t0 < (n + 2u) * 2u * 13u * 128u) {
        robot_adc_sweep();
        regmodel_run(1u);
    }
}

static void adc_boot(void)
{
    regmodel_adc_t *a;
    boot();
    a = regmodel_adc();
    a->value[0] = 100u;
    a->value[1] = 150u;
    a->value[2] = 200u;
    a->value[5] = 500u;
}

static void test_adc_round_robin(void)
{
    static const uint8_t order[3] = {0u, 2u, 5u};
    const regmodel_adc_t *a;
    uint32_t k, n[8] = {0};
    uint16_t counts = 0u, last[8] = {0};
    uint8_t fresh;
    boot();
    adc_boot();
    a = regmodel_adc();
    robot_adc_start(0x25u);
    CHECK(regmodel_peek(DIDR0) == 0x05u, "DIDR0 %02X (A0, A2: digital inputs off)", regmodel_peek(DIDR0));
    run_to_conversions(30u);
    CHECK(a->n == 30u, "%lu conversions, not 30", (unsigned long)a->n);
    for (k = 0u; k < a->n && k < REGMODEL_LOG; k++) {
        uint8_t ch = a->channel[k];
        CHECK(ch == order[k % 3u], "conversion %lu of input %u, not %u", (unsigned long)k, ch, order[k % 3u]);
        CHECK((a->admux[k] & 0xF0u) == 0x40u, "conversion %lu: ADMUX %02X (REFS = AVcc, ADLAR 0)",
              (unsigned long)k, a->admux[k]);
        CHECK((a->adcsra[k] & 0x0Fu) == 0x0Fu, "conversion %lu: ADCSRA %02X (ADIE, prescaler 128)",
              (unsigned long)k, a->adcsra[k]);
        CHECK(a->took[k] == (k == 0u ? 25u : 13u) * 128u, "conversion %lu took %lu cycles", (unsigned long)k,
              (unsigned long)a->took[k]);
        if (ch < 8u) {
            n[ch]++;
            last[ch] = a->result[k];
        }
    }
    CHECK(a->isr_calls == a->n, "%lu ADC interrupts, %lu conversions", (unsigned long)a->isr_calls,
          (unsigned long)a->n);
    for (k = 0u; k < 8u; k++) {
        fresh = robot_adc_latest((uint8_t)k, &counts);
        CHECK(fresh == n[k], "input %lu: %u new, not %lu", (unsigned long)k, fresh, (unsigned long)n[k]);
        CHECK(counts == last[k], "input %lu: %u, not the latest %u", (unsigned long)k, counts, last[k]);
    }
    CHECK(robot_adc_latest(0u, &counts) == 0u, "new conversions again without time");
    regmodel_run(4u * 13u * 128u);                  /* the sweep under way ends */
    k = a->n;
    regmodel_run(10u * 13u * 128u);
    CHECK(a->n == k, "%lu conversions without a sweep asked for", (unsigned long)(a->n - k));
    robot_adc_sweep();
    regmodel_run(4u * 13u * 128u);
    CHECK(a->n == k + 3u, "one sweep: %lu conversions, not one of each of the 3 inputs", (unsigned long)(a->n - k));
}

static void test_adc_count_saturates(void)
{
    uint16_t counts = 0u;
    uint8_t fresh;
    boot();
    adc_boot();
    robot_adc_start(0x01u);
    run_to_conversions(300u);
    fresh = robot_adc_latest(0u, &counts);
    CHECK(regmodel_adc()->n == 300u, "%lu conversions", (unsigned long)regmodel_adc()->n);
    CHECK(fresh == 255u, "%u new after 300 conversions, not 255 (saturated)", fresh);
    CHECK(counts == (uint16_t)(100u + 299u), "latest %u", counts);
    CHECK(robot_adc_latest(0u, &counts) == 0u, "the count not cleared by the read");
    run_to_conversions(303u);
    fresh = robot_adc_latest(0u, &counts);
    CHECK(fresh == 3u, "%u new after 3 more", fresh);
    CHECK(robot_adc_latest(8u, &counts) == 0u && counts == 0u, "input 8 (none) answered");
}

static void test_adc_restart(void)
{
    const regmodel_adc_t *a;
    uint16_t counts;
    uint32_t before, k;
    boot();
    adc_boot();
    a = regmodel_adc();
    robot_adc_start(0x01u);
    run_to_conversions(5u);
    regmodel_run(500u);                             /* a conversion under way at the restart */
    before = a->n;
    robot_adc_start(0x02u);
    CHECK(robot_adc_latest(0u, &counts) == 0u, "input 0's count kept across the restart");
    run_to_conversions(before + 5u);
    regmodel_run(100u);
    CHECK(a->n == before + 5u, "%lu conversions after the restart", (unsigned long)(a->n - before));
    for (k = before; k < a->n; k++) CHECK(a->channel[k] == 1u, "input %u converted after the restart", a->channel[k]);
    CHECK(robot_adc_latest(1u, &counts) == 5u, "input 1: not 5 new");
    robot_adc_start(0u);
    before = a->n;
    regmodel_run(10u * 13u * 128u);
    CHECK(a->n == before && !(regmodel_peek(ADCSRA) & BIT(ADEN)), "the ADC not off with no channel");
}

/* ==== UART ==== */

static void test_uart_order(void)
{
    const regmodel_uart_t *u = regmodel_uart();
    uint32_t k;
    boot();
    CHECK(robot_uart_free() == 128u, "free %u when empty", robot_uart_free());
    for (k = 0u; k < 100u; k++) robot_uart_put((uint8_t)(7u * k + 3u));
    CHECK(robot_uart_free() >= 28u && robot_uart_free() < 128u, "free %u after 100 bytes", robot_uart_free());
    regmodel_run(100u * REGMODEL_UART_TICKS + 1000u);
    CHECK(u->n == 100u, "%lu bytes sent, not 100", (unsigned long)u->n);
    for (k = 0u; k < u->n && k < 100u; k++) {
        CHECK(u->sent[k] == (uint8_t)(7u * k + 3u), "byte %lu: %02X", (unsigned long)k, u->sent[k]);
    }
    CHECK(robot_uart_free() == 128u, "free %u after the drain", robot_uart_free());
    CHECK(!(regmodel_peek(UCSR0B) & BIT(UDRIE0)), "UDRIE0 left on with the ring empty");
    CHECK((regmodel_peek(UCSR0B) & (BIT(RXEN0) | BIT(TXEN0) | BIT(RXCIE0))) == (BIT(RXEN0) | BIT(TXEN0) | BIT(RXCIE0)),
          "hal_init's USART bits lost: UCSR0B %02X", regmodel_peek(UCSR0B));
    CHECK(u->isr_calls <= 101u, "%lu UDRE interrupts for 100 bytes", (unsigned long)u->isr_calls);
}

static void test_uart_full_drops(void)
{
    const regmodel_uart_t *u = regmodel_uart();
    uint32_t k;
    boot();
    regmodel_poke(SREG, 0u);                        /* interrupts off: the ring fills */
    for (k = 0u; k < 130u; k++) {
        CHECK(robot_uart_free() == (k < 128u ? 128u - k : 0u), "free %u with %lu queued", robot_uart_free(),
              (unsigned long)k);
        robot_uart_put((uint8_t)k);
    }
    CHECK(robot_uart_free() == 0u, "free %u when full", robot_uart_free());
    regmodel_poke(SREG, 0x80u);
    regmodel_run(130u * REGMODEL_UART_TICKS + 1000u);
    CHECK(u->n == 128u, "%lu bytes sent, not the 128 that fitted", (unsigned long)u->n);
    for (k = 0u; k < u->n && k < 130u; k++) {
        CHECK(u->sent[k] == (uint8_t)k, "byte %lu: %02X", (unsigned long)k, u->sent[k]);
    }
    CHECK(robot_uart_free() == 128u, "free %u after the drain", robot_uart_free());
    robot_uart_put(0xEEu);
    regmodel_run(1000u);
    CHECK(u->n == 129u && u->sent[128] == 0xEEu, "a byte after the drain not sent");
}

/* ==== reset cause and watchdog ==== */

static void test_reset_cause(void)
{
    static const struct { uint8_t mcusr, cause; } cases[] = {
        {BIT(PORF), ROBOT_RESET_POWER},
        {BIT(EXTRF), ROBOT_RESET_EXTERNAL},
        {BIT(BORF), ROBOT_RESET_BROWNOUT},
        {BIT(WDRF), ROBOT_RESET_WATCHDOG},
        {(uint8_t)(BIT(WDRF) | BIT(EXTRF)), ROBOT_RESET_WATCHDOG | ROBOT_RESET_EXTERNAL},
        {(uint8_t)(BIT(PORF) | BIT(BORF)), ROBOT_RESET_POWER | ROBOT_RESET_BROWNOUT},
        {0u, 0u},
    };
    size_t i;
    uint8_t first;
    for (i = 0u; i < sizeof cases / sizeof cases[0]; i++) {
        boot();
        regmodel_poke(MCUSR, cases[i].mcusr);
        if (cases[i].mcusr & BIT(WDRF)) {           /* a watchdog reset leaves the watchdog on */
            regmodel_poke(WDTCSR, BIT(WDE));
            regmodel_wdt()->on = 1u;
        }
        robot_board_save_reset_flags();
        first = robot_reset_cause();
        CHECK(first == cases[i].cause, "MCUSR %02X: cause %02X, not %02X", cases[i].mcusr, first, cases[i].cause);
        CHECK(robot_reset_cause() == first, "MCUSR %02X: a second call differs", cases[i].mcusr);
        CHECK(regmodel_peek(MCUSR) == 0u, "MCUSR %02X not cleared", regmodel_peek(MCUSR));
        CHECK(!regmodel_wdt()->on && regmodel_peek(WDTCSR) == 0u, "MCUSR %02X: the watchdog left on",
              cases[i].mcusr);
        CHECK(regmodel_error() == 0, "MCUSR %02X: %s", cases[i].mcusr, regmodel_error());
    }
}

static void test_watchdog(void)
{
    const regmodel_wdt_t *w = regmodel_wdt();
    boot();
    robot_watchdog_start();
    CHECK(w->on && w->enables == 1u, "the watchdog not started");
    CHECK(regmodel_peek(WDTCSR) == (uint8_t)(BIT(WDE) | BIT(WDP0)),
          "WDTCSR %02X: not system reset mode (WDE, no WDIE) at 30 ms (WDP 0001)", regmodel_peek(WDTCSR));
    robot_watchdog_kick();
    robot_watchdog_kick();
    robot_watchdog_kick();
    regmodel_sync();
    CHECK(w->kicks == 3u, "%lu kicks, not 3", (unsigned long)w->kicks);
    CHECK(ROBOT_WATCHDOG_MS == 30u, "ROBOT_WATCHDOG_MS %u", ROBOT_WATCHDOG_MS);
}

/* ==== the runner ==== */

/* ---- SPI master and the radio's pins ---- */

static void test_spi_init(void)
{
    regmodel_spi_t *spi;
    boot();
    spi = regmodel_spi();
    robot_spi_init();
    regmodel_sync();
    CHECK(regmodel_peek(SPCR) == (BIT(SPE) | BIT(MSTR)) && !(regmodel_peek(SPSR) & BIT(SPI2X)),
          "SPCR %02X SPSR %02X: not mode 0, MSB first, master, clk/4", regmodel_peek(SPCR), regmodel_peek(SPSR));
    CHECK((regmodel_peek(DDRB) & 0x3Eu) == (BIT(PB5) | BIT(PB3) | BIT(PB2) | BIT(PB1)),
          "DDRB %02X: SCK, MOSI, CSN (SS), CE outputs, MISO an input", regmodel_peek(DDRB));
    CHECK(spi->csn_high && spi->csn_falls == 0u, "CSN not high throughout (falls %lu)", (unsigned long)spi->csn_falls);
    CHECK(!spi->ce_high && spi->ce_rises == 0u, "CE not low");
    CHECK(!(regmodel_peek(DDRD) & BIT(PD4)) && (regmodel_peek(PORTD) & BIT(PD4)), "IRQ (PD4) not an input with pull-up");
    CHECK(regmodel_pins()->en_low == 0u, "the stepper drivers enabled by the SPI set-up");
}

static void test_spi_transfer(void)
{
    static const uint8_t tx[6] = {0x20u, 0x0Eu, 0x00u, 0xFFu, 0x81u, 0x3Cu};
    regmodel_spi_t *spi;
    uint8_t rx[6], i;
    uint32_t t0, took;
    int8_t r;
    boot();
    spi = regmodel_spi();
    robot_spi_init();
    t0 = regmodel_now();
    r = robot_spi_transfer(tx, rx, 6u);
    took = regmodel_now() - t0;
    regmodel_sync();
    CHECK(r == ROBOT_SPI_OK, "transfer returned %d", r);
    CHECK(spi->bytes == 6u && memcmp(spi->sent, tx, 6u) == 0, "%lu bytes sent, or not these", (unsigned long)spi->bytes);
    for (i = 0u; i < 6u; i++)
        CHECK(rx[i] == (uint8_t)(tx[i] ^ REGMODEL_SPI_ANSWER), "byte %u answered %02X, read %02X", i,
              (unsigned)(tx[i] ^ REGMODEL_SPI_ANSWER), rx[i]);
    CHECK(spi->csn_falls == 1u && spi->csn_rises == 1u && spi->csn_high, "CSN framing: %lu falls, %lu rises",
          (unsigned long)spi->csn_falls, (unsigned long)spi->csn_rises);
    CHECK(spi->bytes_csn_high == 0u, "%lu bytes with CSN high", (unsigned long)spi->bytes_csn_high);
    CHECK(spi->byte_ticks == 32u, "a byte took %lu cycles, not 32 (4 MHz)", (unsigned long)spi->byte_ticks);
    CHECK(took < 6u * 32u + 200u, "the transfer took %lu cycles", (unsigned long)took);
    r = robot_spi_transfer(0, 0, 2u);               /* NOPs out, the answer dropped */
    regmodel_sync();
    CHECK(r == ROBOT_SPI_OK && spi->bytes == 8u && spi->sent[6] == 0xFFu && spi->sent[7] == 0xFFu,
          "NULL tx: %d, bytes %02X %02X", r, spi->sent[6], spi->sent[7]);
    CHECK(spi->csn_falls == 2u && spi->csn_rises == 2u, "a second frame: %lu falls", (unsigned long)spi->csn_falls);
    memcpy(rx, tx, 6u);                             /* one buffer out and in */
    r = robot_spi_transfer(rx, rx, 6u);
    for (i = 0u; i < 6u; i++)
        CHECK(r == ROBOT_SPI_OK && rx[i] == (uint8_t)(tx[i] ^ REGMODEL_SPI_ANSWER) && spi->sent[8u + i] == tx[i],
              "tx = rx: byte %u sent %02X, read %02X", i, spi->sent[8u + i], rx[i]);
}

static void test_spi_stuck(void)
{
    static const uint8_t tx[3] = {0x07u, 0x12u, 0x34u};
    regmodel_spi_t *spi;
    uint8_t rx[3] = {0u, 0u, 0u};
    uint32_t t0, took;
    int8_t r;
    boot();
    spi = regmodel_spi();
    robot_spi_init();
    spi->stuck = 1u;
    t0 = regmodel_now();
    r = robot_spi_transfer(tx, rx, 3u);
    took = regmodel_now() - t0;
    regmodel_sync();
    CHECK(r == ROBOT_SPI_TIMEOUT, "a stuck SPI returned %d", r);
    CHECK(took >= 64u && took < 2000u, "the bounded wait took %lu cycles", (unsigned long)took);
    CHECK(spi->csn_high && spi->csn_rises == 1u, "CSN not released after the timeout");
    CHECK(spi->bytes == 1u, "%lu bytes started after the stuck one", (unsigned long)spi->bytes);
    spi->stuck = 0u;
    regmodel_run(100u);                             /* the stuck byte ends */
    r = robot_spi_transfer(tx, rx, 3u);
    CHECK(r == ROBOT_SPI_OK && rx[2] == (uint8_t)(0x34u ^ REGMODEL_SPI_ANSWER), "after the SPI came free: %d", r);
}

static void test_radio_ce(void)
{
    regmodel_spi_t *spi;
    boot();
    spi = regmodel_spi();
    robot_spi_init();
    robot_radio_ce(1u);
    regmodel_sync();
    CHECK(spi->ce_high && spi->ce_rises == 1u, "CE not high");
    robot_radio_ce(0u);
    regmodel_sync();
    CHECK(!spi->ce_high, "CE not low");
    CHECK(spi->csn_falls == 0u, "CE moved CSN");
}

static void test_radio_irq(void)
{
    regmodel_spi_t *spi;
    uint8_t v;
    boot();
    spi = regmodel_spi();
    robot_spi_init();
    v = robot_radio_irq();
    CHECK(v == 0u, "IRQ released (pulled up): %u", v);
    spi->irq_low = 1u;
    v = robot_radio_irq();
    CHECK(v == 1u, "IRQ low: %u", v);
    spi->irq_low = 0u;
    v = robot_radio_irq();
    CHECK(v == 0u, "IRQ released again: %u", v);
}

static const c_test_t s_tests[] = {
    {"stepper_init", test_stepper_init},
    {"stepper_enable", test_stepper_enable},
    {"stepper_forward_left", test_stepper_forward_left},
    {"stepper_reverse_right", test_stepper_reverse_right},
    {"stepper_intervals", test_stepper_intervals},
    {"stepper_retime_shorter", test_stepper_retime_shorter},
    {"stepper_retime_longer", test_stepper_retime_longer},
    {"stepper_retime_reverse", test_stepper_retime_reverse},
    {"stepper_retime_due", test_stepper_retime_due},
    {"stepper_retime_from_standstill", test_stepper_retime_from_standstill},
    {"stepper_retime_sweep", test_stepper_retime_sweep},
    {"stepper_stop", test_stepper_stop},
    {"stepper_both_channels", test_stepper_both_channels},
    {"stepper_timer_temp", test_stepper_timer_temp},
    {"i2c_init", test_i2c_init},
    {"i2c_who_am_i", test_i2c_who_am_i},
    {"i2c_write", test_i2c_write},
    {"i2c_burst_blocking", test_i2c_burst_blocking},
    {"i2c_burst_async", test_i2c_burst_async},
    {"i2c_nack", test_i2c_nack},
    {"i2c_timeout_blocking", test_i2c_timeout_blocking},
    {"i2c_timeout_async", test_i2c_timeout_async},
    {"i2c_busy_refused", test_i2c_busy_refused},
    {"i2c_bus_errors", test_i2c_bus_errors},
    {"adc_round_robin", test_adc_round_robin},
    {"adc_count_saturates", test_adc_count_saturates},
    {"adc_restart", test_adc_restart},
    {"uart_order", test_uart_order},
    {"uart_full_drops", test_uart_full_drops},
    {"reset_cause", test_reset_cause},
    {"watchdog", test_watchdog},
    {"spi_init", test_spi_init},
    {"spi_transfer", test_spi_transfer},
    {"spi_stuck", test_spi_stuck},
    {"radio_ce", test_radio_ce},
    {"radio_irq", test_radio_irq},
};

/* After each test: what the register model saw (an access it does not allow). */
static void model_errors(void)
{
    CHECK(regmodel_error() == 0, "the model saw: %s", regmodel_error());
}

int main(int argc, char **argv)
{
    return c_test_main(s_tests, sizeof s_tests / sizeof s_tests[0], model_errors, argc, argv);
}
