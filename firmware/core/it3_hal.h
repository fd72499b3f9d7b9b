/*
 * it3gen firmware hardware abstraction layer.
 *
 * The portable core (it3_firmware.c) talks to a board only through these
 * functions.  Each board directory (firmware/boards/<name>/) implements them;
 * docs/firmware.md explains how to add one.  C99, no heap.
 *
 * Contract:
 *   hal_init            clocks, UART, cycle counter; called once before anything else.
 *   hal_uart_getc       non-blocking: 1 and *c when a received byte is available, else 0.
 *                       Boards buffer received bytes (RX interrupt + ring buffer) so that
 *                       bytes arriving during a long controller step or a reply are kept.
 *   hal_uart_putc       blocking on the transmitter only (polling, bounded by the baud rate).
 *   hal_cycles          free-running 32-bit counter at hal_cpu_hz(); differences modulo 2^32
 *                       are the elapsed time.  Unit per target: see docs/firmware.md
 *                       (CPU cycles on hardware and simavr, ns = instructions in QEMU
 *                       stm32 with -icount shift=0, ns on the host build).  Called from
 *                       the main loop only (the AVR version keeps interrupts enabled and
 *                       a monotonic clamp).
 *   hal_cpu_hz          frequency of hal_cycles in Hz (an integer number of MHz on every
 *                       board so far).
 *   hal_read_inputs     standalone mode: fill the controller's inputs struct from the robot's
 *   hal_write_outputs   sensors / drive its actuators.  Weak no-op defaults (inputs left as
 *                       they are, outputs ignored) in it3_firmware.c: a robot integrator
 *                       links strong definitions (make EXTRA_SRCS=robot_io.c).
 *   hal_halt            [addition] flush the UART and stop for good (BENCH image end):
 *                       AVR `cli; sleep` (simavr exits), Cortex-M `cpsid i; wfi` loop,
 *                       host exit(0).
 */
#ifndef IT3_HAL_H
#define IT3_HAL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

void hal_init(void);
int hal_uart_getc(uint8_t *c);
void hal_uart_putc(uint8_t c);
uint32_t hal_cycles(void);
uint32_t hal_cpu_hz(void);
void hal_read_inputs(void *inputs);
void hal_write_outputs(const void *outputs);
void hal_halt(void);

/* Weak default for the board I/O layer (GCC/Clang; every toolchain used here). */
#if defined(__GNUC__)
#define IT3_HAL_WEAK __attribute__((weak))
#else
#define IT3_HAL_WEAK
#endif

/*
 * The control period: a deadline on the hal_cycles grid, kept by the core.
 *   hal_sched_start(&s, hal_cycles(), period_cycles);
 *   if (hal_sched_poll(&s, hal_cycles())) ...once per period...
 * Late periods are skipped (not bunched) and set s.missed; s.periods counts them all
 * (the period clock that judges the realtime MEAS's freshness).  Correct across the
 * 2^32 wrap as long as period_cycles < 2^31.
 */
typedef struct {
    uint32_t next; uint32_t period; uint8_t missed;
    uint16_t periods;             /* the period clock: grid periods since hal_sched_start, skipped ones too (mod 2^16) */
} hal_sched_t;

static inline void hal_sched_start(hal_sched_t *s, uint32_t now, uint32_t period)
{
    s->period = period != 0u ? period : 1u;
    s->next = now + s->period;
    s->missed = 0u;
    s->periods = 0u;
}

/* Provided by the core: the period while a periodic mode runs, else a null pointer (a board
   that sleeps while waiting for input must wake by its deadline: the host build). */
const hal_sched_t *it3_period(void);

static inline int hal_sched_poll(hal_sched_t *s, uint32_t now)
{
    uint32_t late = now - s->next;
    if (late >= 0x80000000u) return 0;              /* deadline not reached yet */
    if (late >= s->period) {                        /* more than one period elapsed unserviced */
        s->missed = 1u;
        s->periods = (uint16_t)(s->periods + (uint16_t)(late / s->period));
        s->next += (late / s->period) * s->period;
    }
    s->next += s->period;
    s->periods++;
    return 1;
}

/*
 * Read-only tables that must stay out of RAM (the BENCH input table).
 * On AVR a plain `const` array is copied to RAM at start-up, so the table is
 * placed in flash with PROGMEM and read back with memcpy_P; elsewhere const
 * data already lives in flash and is read with memcpy.
 *   static const IT3_INPUTS_T it3_bench_inputs[] IT3_BENCH_CONST = { ... };
 *   IT3_BENCH_COPY(&dst, &it3_bench_inputs[i], sizeof dst);
 */
#if defined(__AVR__)
#include <avr/pgmspace.h>
#define IT3_BENCH_CONST PROGMEM
#define IT3_BENCH_COPY(dst, src, n) memcpy_P((dst), (src), (n))
#else
#include <string.h>
#define IT3_BENCH_CONST
#define IT3_BENCH_COPY(dst, src, n) memcpy((dst), (src), (n))
#endif

#ifdef __cplusplus
}
#endif

#endif /* IT3_HAL_H */
