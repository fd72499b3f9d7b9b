/*
 * Host unit test of the robot application's safety latch (safety.c) and TELEM frame (telemetry.c),
 * run by tests/test_robot_app.py.  robot_uart_* are the test's: the frame's bytes are printed as hex
 * for Python to compare with hil.protocol's encoding of the same values; safety prints FAIL lines.
 */
#include <stdio.h>
#include <stdint.h>

#include "robot_hal.h"
#include "safety.h"
#include "telemetry.h"

static uint8_t s_out[256];
static uint16_t s_n, s_free = 256u;

uint16_t robot_uart_free(void) { return (uint16_t)(s_free - s_n); }
void robot_uart_put(uint8_t byte) { if (s_n < s_free) s_out[s_n++] = byte; }

static int s_failed;
#define CHECK(cond, what) do { if (!(cond)) { printf("FAIL safety: %s\n", what); s_failed = 1; } } while (0)

static void test_safety(void)
{
    safety_t s;
    uint8_t i;
    safety_init(&s, 3u);
    safety_check(&s, SAFETY_RANGE, 1u);
    safety_check(&s, SAFETY_RANGE, 1u);
    CHECK(!safety_must_stop(&s), "two bad periods of three do not latch");
    safety_check(&s, SAFETY_RANGE, 0u);
    safety_check(&s, SAFETY_RANGE, 1u);
    safety_check(&s, SAFETY_RANGE, 1u);
    CHECK(!safety_must_stop(&s), "a good period resets the count");
    safety_check(&s, SAFETY_RANGE, 1u);
    CHECK(s.faults == ROBOT_FAULT_RANGE && safety_must_stop(&s), "three consecutive latch RANGE only");
    safety_check(&s, SAFETY_RANGE, 0u);
    CHECK(s.faults == ROBOT_FAULT_RANGE, "a latched fault stays");
    safety_init(&s, 1u);
    safety_raise(&s, (uint16_t)(ROBOT_FAULT_OVERFLOW | ROBOT_FAULT_DEADLINE));
    CHECK(!safety_must_stop(&s), "overflow and deadline are reported, not stopping");
    for (i = 0; i < 255u; i++) safety_check(&s, SAFETY_IMU, 1u);
    safety_check(&s, SAFETY_IMU, 1u);
    CHECK(s.bad[SAFETY_IMU] == 255u && (s.faults & ROBOT_FAULT_IMU), "the counter saturates, IMU latched");
    safety_check(&s, SAFETY_CHECKS, 1u);
    CHECK((s.faults & ~(ROBOT_FAULT_IMU | ROBOT_FAULT_OVERFLOW | ROBOT_FAULT_DEADLINE)) == 0u,
          "an unknown check changes nothing");
}

int main(void)
{
    robot_status_t st = { 1u, 2, 3, -4, 5, 6u, 0x0011u, 7u, 2u, 0u, 0u };
    robot_extra_t ex = { 8, 9, -10, 11u };
    uint16_t i;
    test_safety();
    s_free = 10u;
    if (telemetry_send(0x1234u, &st, &ex) != 0u || s_n != 0u) {
        printf("FAIL telemetry: queued a frame without room\n");
        s_failed = 1;
    }
    s_free = 256u;
    if (telemetry_send(0x1234u, &st, &ex) != 1u) {
        printf("FAIL telemetry: not queued\n");
        s_failed = 1;
    }
    printf("FRAME ");
    for (i = 0; i < s_n; i++) printf("%02x", s_out[i]);
    printf("\n");
    return s_failed;
}
