/*
 * it3gen firmware: the portable core.
 *
 * Serves the it3gen serial protocol (it3_protocol.h, docs/protocol.md) on the
 * board's UART and runs the generated controller (it3_controller_api.h) in
 * one of three modes:
 *   lockstep   (START mode 0)  one IT3_STEP per MEAS, answered by CTRL;
 *   realtime   (START mode 1)  one IT3_STEP per board period (IT3_TS_US) on the
 *                              latest fresh MEAS (its seq within timeout_periods
 *                              of the period clock; stale ones are dropped), CTRL
 *                              every period; after timeout_periods
 *                              ticks without a fresh MEAS, and before the first,
 *                              the safe output with WATCHDOG_SAFE_OUTPUT; the
 *                              CTRL of period p carries seq START.seq + p;
 *   standalone (START mode 2)  one IT3_STEP per period on hal_read_inputs(),
 *                              result to hal_write_outputs(); no CTRL.
 * A BENCH=1 build (IT3_BENCH) instead times IT3_STEP on the table of
 * bench_inputs.h and prints "C <cycles>" per step, then "DONE", then halts.
 *
 * Static allocation only: one receiver, one frame reused for every frame
 * received and sent, replies encoded straight to the UART (it3p_encode_sink),
 * no TX buffer, and the staging buffer of PARAM_WRITE (none in an
 * IT3_NO_PARAM_WRITE build).  Every length is checked before a payload byte is
 * used.
 * docs/firmware.md describes the behaviour in full.
 */
#include <stdint.h>
#include <stddef.h>
#include <string.h>

#include "it3_protocol.h"
#include "it3_hal.h"
#include "it3_controller_api.h"

#ifdef IT3_BENCH
#include "bench_inputs.h"
#endif

#define IT3_MODE_STOPPED 0xFFu

/* Where the parameter update stands: START runs only on APPLIED. */
#define IT3_PARAMS_APPLIED 0u     /* nothing staged since the last good commit or RESET */
#define IT3_PARAMS_PENDING 1u     /* PARAM_WRITE bytes staged, not committed */
#define IT3_PARAMS_REFUSED 2u     /* the last PARAM_COMMIT was refused */

/* ---- compile-time checks of the generated controller against the protocol ---- */

#define IT3_STATIC_ASSERT(name, cond) typedef char it3_assert_##name[(cond) ? 1 : -1]

#if defined(__BYTE_ORDER__) && (__BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__)
#error "it3 firmware: the wire format copies the inputs/outputs structs as they are: little-endian targets only"
#endif

IT3_STATIC_ASSERT(input_struct_is_wire_format, sizeof(IT3_INPUTS_T) == IT3_INPUT_BYTES);
IT3_STATIC_ASSERT(output_struct_is_wire_format, sizeof(IT3_OUTPUTS_T) == IT3_OUTPUT_BYTES);
IT3_STATIC_ASSERT(meas_fits_a_frame, IT3_INPUT_BYTES <= IT3P_MAX_PAYLOAD);
IT3_STATIC_ASSERT(ctrl_fits_a_frame, IT3_OUTPUT_BYTES + IT3P_DIAG_BYTES <= IT3P_MAX_PAYLOAD);
IT3_STATIC_ASSERT(export_offsets_are_u16, IT3_EXPORT_BYTES <= 0xFFFFu);
IT3_STATIC_ASSERT(prefix_fits_info, sizeof(IT3_PREFIX_STR) - 1u <= IT3P_INFO_PREFIX_MAX);

/* ---- state ------------------------------------------------------------------- */

#ifndef IT3_BENCH                 /* a BENCH image serves no protocol: no receiver, no frame */
static it3p_rx_t g_rx;            /* the one receiver */
static it3p_frame_t g_frame;      /* the frame just received, then the reply built in place */
static hal_sched_t g_period;      /* the control period of the realtime and standalone modes */
#ifndef IT3_NO_PARAM_WRITE
static uint8_t g_staged[IT3_EXPORT_BYTES];   /* PARAM_WRITE bytes; applied only by a good PARAM_COMMIT */
#endif
#endif
static IT3_STATE_T g_state;       /* controller state */
static IT3_INPUTS_T g_in;         /* latest inputs (MEAS, hal_read_inputs or bench table) */
static IT3_OUTPUTS_T g_out;       /* latest outputs */

static struct {
    uint32_t step_cycles;         /* cost of the last IT3_STEP, hal_cycles units, overhead removed */
    uint32_t period_cycles;       /* IT3_TS_US in hal_cycles units */
    uint32_t overhead;            /* cost of a back-to-back hal_cycles() pair */
    uint16_t timeout;             /* realtime watchdog, periods; 0 = off */
    uint16_t quiet;               /* realtime: consecutive ticks without a new MEAS (saturating) */
    uint16_t last_seq;            /* lockstep: seq of the MEAS stepped on last */
    uint16_t last_faults;         /* lockstep: faults of that CTRL (for a retransmission) */
    uint16_t pending;             /* DEADLINE_MISS / BAD_INPUT_LENGTH / STALE_MEAS until sent in one CTRL */
    uint16_t start_seq;           /* realtime: seq of the START; MEAS seq - start_seq = its period */
    uint8_t params;               /* IT3_PARAMS_*: the parameter update */
    uint8_t mode;                 /* IT3_MODE_STOPPED or the START mode */
    uint8_t have_meas;            /* realtime: a MEAS arrived since START */
    uint8_t fresh;                /* realtime: a MEAS arrived since the last tick */
    uint8_t last_valid;           /* lockstep: last_seq is meaningful */
} g;

#ifndef IT3_BENCH
static const char k_prefix[] IT3_BENCH_CONST = IT3_PREFIX_STR;
#endif

/* ---- board I/O layer defaults (standalone mode) ------------------------------ */

IT3_HAL_WEAK void hal_read_inputs(void *inputs)
{
    (void)inputs;                 /* default: keep the last inputs */
}

IT3_HAL_WEAK void hal_write_outputs(const void *outputs)
{
    (void)outputs;                /* default: no actuators */
}

/* ---- controller ---------------------------------------------------------------- */

/* One IT3_STEP on g_in -> g_out, timed; returns DEADLINE_MISS if it overran ts. */
static uint16_t timed_step(void)
{
    uint32_t t0, dt;
    t0 = hal_cycles();
    IT3_STEP(&g_state, &g_in, &g_out);
    dt = hal_cycles() - t0;
    g.step_cycles = dt > g.overhead ? dt - g.overhead : 0u;
    return g.step_cycles > g.period_cycles ? (uint16_t)IT3P_FAULT_DEADLINE_MISS : (uint16_t)0u;
}

#ifndef IT3_BENCH
/* ---- sending ------------------------------------------------------------------ */

static void uart_sink(void *ctx, uint8_t byte)
{
    (void)ctx;
    hal_uart_putc(byte);
}

static void send_frame(uint8_t type, uint16_t seq, uint16_t len)
{
    g_frame.type = type;
    g_frame.seq = seq;
    g_frame.len = len;
    (void)it3p_encode_sink(&g_frame, uart_sink, NULL);
}

static void send_ack(uint8_t acked_type, uint16_t seq, uint8_t status)
{
    g_frame.payload[0] = acked_type;
    g_frame.payload[1] = status;
    send_frame(IT3P_ACK, seq, IT3P_ACK_BYTES);
}

/* CTRL with out and faults | pending; the pending faults are then cleared. */
static uint16_t send_ctrl(uint16_t seq, const IT3_OUTPUTS_T *out, uint16_t faults)
{
    uint8_t *p = &g_frame.payload[IT3_OUTPUT_BYTES];
    faults = (uint16_t)(faults | g.pending);
    g.pending = 0;
    memcpy(g_frame.payload, out, IT3_OUTPUT_BYTES);
    it3p_put_u32(&p[0], IT3_OVERFLOWS(&g_state));
    it3p_put_u32(&p[4], g.step_cycles);
    it3p_put_u16(&p[8], faults);
    it3p_put_u16(&p[10], it3p_rx_errors(&g_rx));
    send_frame(IT3P_CTRL, seq, (uint16_t)(IT3_OUTPUT_BYTES + IT3P_DIAG_BYTES));
    return faults;
}

/* The safe output, also to the actuators in standalone mode. */
static void apply_safe_output(void)
{
    IT3_SAFE_OUTPUT(&g_out);
    g.step_cycles = 0;
    if (g.mode == IT3P_MODE_STANDALONE) hal_write_outputs(&g_out);
}

/* Leave the running modes. */
static void stop_running(void)
{
    apply_safe_output();
    g.mode = IT3_MODE_STOPPED;
}

/* ---- commands ------------------------------------------------------------------ */

/* Realtime: is the MEAS with this seq fresh?  It is the host's measurement for period
   seq - start_seq of the period clock and is used at the next tick (periods + 1); fresh when
   that is less than timeout periods either way (the u16 difference read as signed, so the
   wrap-around of both counters is harmless).  No watchdog (timeout 0): every MEAS is fresh. */
static int meas_is_fresh(uint16_t seq)
{
    const uint16_t diff = (uint16_t)(g_period.periods + 1u - (uint16_t)(seq - g.start_seq));
    const int32_t lateness = diff < 0x8000u ? (int32_t)diff : (int32_t)diff - 0x10000L;
    return g.timeout == 0u || (lateness < (int32_t)g.timeout && lateness > -(int32_t)g.timeout);
}

static void handle_meas(uint16_t seq, uint16_t len)
{
    if (g.mode != IT3P_MODE_LOCKSTEP && g.mode != IT3P_MODE_REALTIME) {
        send_ack(IT3P_MEAS, seq, IT3P_ACK_BAD_STATE);        /* stopped, or standalone */
        return;
    }
    if (len != IT3_INPUT_BYTES) {
        if (g.mode == IT3P_MODE_LOCKSTEP) {                   /* not stepped: CTRL with the safe output */
            IT3_OUTPUTS_T safe;                               /* (g_out keeps the last step's outputs) */
            IT3_SAFE_OUTPUT(&safe);
            send_ctrl(seq, &safe, (uint16_t)IT3P_FAULT_BAD_INPUT_LENGTH);
        } else {                                              /* realtime: dropped, flagged in the next CTRL */
            g.pending = (uint16_t)(g.pending | IT3P_FAULT_BAD_INPUT_LENGTH);
        }
        return;
    }
    if (g.mode == IT3P_MODE_LOCKSTEP) {
        if (g.last_valid && seq == g.last_seq) {              /* retransmission: the same CTRL again */
            send_ctrl(seq, &g_out, g.last_faults);
            return;
        }
        memcpy(&g_in, g_frame.payload, IT3_INPUT_BYTES);
        g.last_faults = send_ctrl(seq, &g_out, timed_step());
        g.last_seq = seq;
        g.last_valid = 1u;
    } else if (!meas_is_fresh(seq)) {                         /* realtime, stale: dropped, flagged */
        g.pending = (uint16_t)(g.pending | IT3P_FAULT_STALE_MEAS);
    } else {                                                  /* realtime: used at the next tick */
        memcpy(&g_in, g_frame.payload, IT3_INPUT_BYTES);
        g.have_meas = 1u;
        g.fresh = 1u;
    }
}

static void handle_start(uint16_t seq, uint16_t len)
{
    uint8_t mode;
    if (len != IT3P_START_BYTES) {
        send_ack(IT3P_START, seq, IT3P_ACK_BAD_LENGTH);
        return;
    }
    mode = g_frame.payload[0];
    if (mode != IT3P_MODE_LOCKSTEP && mode != IT3P_MODE_REALTIME && mode != IT3P_MODE_STANDALONE) {
        send_ack(IT3P_START, seq, IT3P_ACK_BAD_LENGTH);     /* malformed payload */
        return;
    }
    if (g.mode != IT3_MODE_STOPPED) {
        send_ack(IT3P_START, seq, IT3P_ACK_BAD_STATE);      /* STOP first */
        return;
    }
    if (g.params != IT3_PARAMS_APPLIED) {                   /* a good PARAM_COMMIT or RESET first */
        send_ack(IT3P_START, seq, IT3P_ACK_PARAMS_PENDING);
        return;
    }
    g.timeout = it3p_get_u16(&g_frame.payload[1]);
    g.start_seq = seq;
    g.quiet = 0;
    g.have_meas = 0;
    g.fresh = 0;
    g.last_valid = 0;
    g.pending = 0;
    apply_safe_output();
    g.mode = mode;
    hal_sched_start(&g_period, hal_cycles(), g.period_cycles);
    send_ack(IT3P_START, seq, IT3P_ACK_OK);
}

static void handle_param_read(uint16_t seq, uint16_t len)
{
    uint16_t offset, i;
    uint8_t n;
    if (len != IT3P_PARAM_READ_BYTES) {
        send_ack(IT3P_PARAM_READ, seq, IT3P_ACK_BAD_LENGTH);
        return;
    }
    offset = it3p_get_u16(&g_frame.payload[0]);
    n = g_frame.payload[2];
    if (n == 0u || n > IT3P_PARAM_DATA_MAX) {
        send_ack(IT3P_PARAM_READ, seq, IT3P_ACK_BAD_LENGTH);
        return;
    }
    if ((uint32_t)offset + n > (uint32_t)IT3_EXPORT_BYTES) {
        send_ack(IT3P_PARAM_READ, seq, IT3P_ACK_BAD_OFFSET);
        return;
    }
    /* payload[0..1] already hold the offset */
    for (i = 0; i < n; i++) g_frame.payload[2u + i] = IT3_EXPORT_BYTE(&g_state, (uint16_t)(offset + i));
    send_frame(IT3P_PARAM_DATA, seq, (uint16_t)(2u + n));
}

#ifndef IT3_NO_PARAM_WRITE
static void handle_param_write(uint16_t seq, uint16_t len)
{
    uint16_t offset, n;
    if (len < 2u) {
        send_ack(IT3P_PARAM_WRITE, seq, IT3P_ACK_BAD_LENGTH);
        return;
    }
    if (g.mode != IT3_MODE_STOPPED) {
        send_ack(IT3P_PARAM_WRITE, seq, IT3P_ACK_BAD_STATE);
        return;
    }
    offset = it3p_get_u16(&g_frame.payload[0]);
    n = (uint16_t)(len - 2u);
    if ((uint32_t)offset + n > (uint32_t)IT3_EXPORT_BYTES) {
        send_ack(IT3P_PARAM_WRITE, seq, IT3P_ACK_BAD_OFFSET);
        return;
    }
    memcpy(&g_staged[offset], &g_frame.payload[2], n);
    g.params = IT3_PARAMS_PENDING;
    send_ack(IT3P_PARAM_WRITE, seq, IT3P_ACK_OK);
}

static void handle_param_commit(uint16_t seq)
{
    uint8_t status;
    if (g.mode != IT3_MODE_STOPPED) {
        send_ack(IT3P_PARAM_COMMIT, seq, IT3P_ACK_BAD_STATE);
        return;
    }
    /* the import checks the whole image before it writes a byte: refused, the parameters stay */
    status = it3p_import_status(IT3_IMPORT(&g_state, g_staged, (uint16_t)IT3_EXPORT_BYTES));
    g.params = status == IT3P_ACK_OK ? IT3_PARAMS_APPLIED : IT3_PARAMS_REFUSED;
    send_ack(IT3P_PARAM_COMMIT, seq, status);
}
#endif

static void handle_reset(uint16_t seq)
{
    IT3_INIT(&g_state);                         /* running modes go on, from the initial state */
    apply_safe_output();
    it3p_rx_clear_counters(&g_rx);              /* rx_errors counts the session's dropped frames */
    g.params = IT3_PARAMS_APPLIED;              /* a staged or refused update is discarded */
    g.last_valid = 0;
    send_ack(IT3P_RESET, seq, IT3P_ACK_OK);
}

static void handle_info(uint16_t seq)
{
    uint8_t *p = g_frame.payload;
    const uint16_t plen = (uint16_t)(sizeof k_prefix - 1u);
    p[0] = (uint8_t)IT3P_REVISION;
    p[1] = IT3_NUMERIC_FLOAT ? (uint8_t)IT3P_NUMERIC_FLOAT : (uint8_t)IT3P_NUMERIC_FIXED;
    p[2] = (uint8_t)IT3_N_CHANNELS;
    p[3] = 0u;
    it3p_put_u16(&p[4], (uint16_t)IT3_INPUT_BYTES);
    it3p_put_u16(&p[6], (uint16_t)IT3_OUTPUT_BYTES);
    it3p_put_u16(&p[8], (uint16_t)IT3_EXPORT_BYTES);
    it3p_put_u32(&p[10], (uint32_t)IT3_TS_US);
    IT3_BENCH_COPY(&p[IT3P_INFO_FIXED_BYTES], k_prefix, plen);
    send_frame(IT3P_INFO_REPLY, seq, (uint16_t)(IT3P_INFO_FIXED_BYTES + plen));
}

static void handle_frame(void)
{
    const uint8_t type = g_frame.type;
    const uint16_t seq = g_frame.seq;
    const uint16_t len = g_frame.len;
    if (len != 0u && (type == IT3P_RESET || type == IT3P_PARAM_COMMIT || type == IT3P_INFO)) {
        send_ack(type, seq, IT3P_ACK_BAD_LENGTH);   /* commands without a payload */
        return;
    }
    switch (type) {
    case IT3P_MEAS:
        handle_meas(seq, len);
        break;
    case IT3P_START:
        handle_start(seq, len);
        break;
    case IT3P_STOP:                              /* stops whatever the payload (safety) */
        stop_running();
        send_ack(IT3P_STOP, seq, (uint8_t)(len == 0u ? IT3P_ACK_OK : IT3P_ACK_BAD_LENGTH));
        break;
    case IT3P_RESET:
        handle_reset(seq);
        break;
    case IT3P_PARAM_READ:
        handle_param_read(seq, len);
        break;
#ifndef IT3_NO_PARAM_WRITE                       /* else: not handled, ACK 4 below */
    case IT3P_PARAM_WRITE:
        handle_param_write(seq, len);
        break;
    case IT3P_PARAM_COMMIT:
        handle_param_commit(seq);
        break;
#endif
    case IT3P_INFO:
        handle_info(seq);
        break;
    default:
        send_ack(type, seq, IT3P_ACK_UNKNOWN_TYPE);
        break;
    }
}

/* ---- periodic modes ------------------------------------------------------------ */

static void period_tick(void)
{
    uint16_t faults = 0;
    if (g.mode == IT3P_MODE_STANDALONE) {        /* nobody to tell of faults */
        hal_read_inputs(&g_in);
        (void)timed_step();
        hal_write_outputs(&g_out);
        return;
    }
    if (g_period.missed) {
        g_period.missed = 0u;
        g.pending = (uint16_t)(g.pending | IT3P_FAULT_DEADLINE_MISS);
    }
    /* realtime: count the ticks without a new MEAS since the previous tick */
    if (g.fresh) g.quiet = 0;
    else if (g.quiet != 0xFFFFu) g.quiet++;
    g.fresh = 0;
    if (!g.have_meas || (g.timeout != 0u && g.quiet >= g.timeout)) {
        apply_safe_output();
        faults = (uint16_t)IT3P_FAULT_WATCHDOG_SAFE_OUTPUT;
    } else {
        faults = timed_step();
    }
    send_ctrl((uint16_t)(g.start_seq + g_period.periods), &g_out, faults);   /* seq: its period */
}

const hal_sched_t *it3_period(void)
{
    return g.mode == IT3P_MODE_REALTIME || g.mode == IT3P_MODE_STANDALONE ? &g_period : NULL;
}

#endif /* !IT3_BENCH */

/* ---- set-up ---------------------------------------------------------------------- */

static void init_timing(void)
{
    uint8_t i;
    g.period_cycles = (uint32_t)IT3_TS_US * (hal_cpu_hz() / 1000000u);
    g.overhead = 0xFFFFFFFFu;
    for (i = 0; i < 4u; i++) {                   /* the cheapest back-to-back pair */
        uint32_t t0 = hal_cycles();
        uint32_t dt = hal_cycles() - t0;
        if (dt < g.overhead) g.overhead = dt;
    }
}

#ifdef IT3_BENCH
static void put_dec(uint32_t v)
{
    char buf[10];
    uint8_t n = 0;
    do {
        buf[n++] = (char)('0' + (char)(v % 10u));
        v /= 10u;
    } while (v != 0u && n < sizeof buf);
    while (n != 0u) hal_uart_putc((uint8_t)buf[--n]);
}

static void bench(void)
{
    uint16_t i;
    for (i = 0; i < (uint16_t)IT3_BENCH_STEPS; i++) {
        IT3_BENCH_COPY(&g_in, &it3_bench_inputs[i], sizeof g_in);
        (void)timed_step();
        hal_uart_putc('C');
        hal_uart_putc(' ');
        put_dec(g.step_cycles);
        hal_uart_putc('\n');
    }
    hal_uart_putc('D');
    hal_uart_putc('O');
    hal_uart_putc('N');
    hal_uart_putc('E');
    hal_uart_putc('\n');
    hal_halt();
}
#endif

int main(void)
{
    hal_init();
    IT3_INIT(&g_state);
    IT3_SAFE_OUTPUT(&g_out);
    g.mode = IT3_MODE_STOPPED;
    g.params = IT3_PARAMS_APPLIED;
    init_timing();
#ifdef IT3_BENCH
    bench();
    return 0;
#else
    it3p_rx_init(&g_rx);
    for (;;) {
        uint8_t c;
        if (hal_uart_getc(&c) && it3p_rx_byte(&g_rx, c, &g_frame)) handle_frame();
        if (it3_period() != NULL && hal_sched_poll(&g_period, hal_cycles())) period_tick();
    }
#endif
}
