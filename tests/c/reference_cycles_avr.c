/*
 * AVR cycles of reference_eval (tests/test_robot_reference.py, in simavr): every period of the
 * reference and the first one after it, each timed on Timer1 (clk/1: hal_cycles), the clock's own
 * cost taken off; prints "cycles max MAX mean MEAN calls N" and stops (hal_halt).
 */
#include <stdint.h>

#include "it3_hal.h"
#include "reference.h"

static void put_text(const char *s)
{
    while (*s != '\0') hal_uart_putc((uint8_t)*s++);
}

static void put_u32(uint32_t v)
{
    char digits[10];
    uint8_t n = 0;
    do {
        digits[n++] = (char)('0' + (char)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    while (n != 0u) hal_uart_putc((uint8_t)digits[--n]);
}

int main(void)
{
    int32_t r[ROBOT_REF_N];
    uint32_t k, total = 0, worst = 0, clock, start, spent;
    hal_init();
    start = hal_cycles();
    clock = hal_cycles() - start;
    for (k = 0; k <= ROBOT_REF_END_PERIODS + 1u; k++) {
        start = hal_cycles();
        reference_eval(k, r);
        spent = hal_cycles() - start - clock;
        total += spent;
        if (spent > worst) worst = spent;
    }
    put_text("cycles max ");
    put_u32(worst);
    put_text(" mean ");
    put_u32(total / k);
    put_text(" calls ");
    put_u32(k);
    put_text("\n");
    hal_halt();
    return 0;
}
