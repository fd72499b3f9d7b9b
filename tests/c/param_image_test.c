/*
 * Host harness of firmware/apps/patrol_robot/param_image.c (tests/test_param_image.py), against a stub
 * controller (tests' it3_controller_api.h: a state of 48 bytes that is its own image's data).
 *
 *   set V            the controller's bytes become V, V + 1, ... (its parameters moved)
 *   slot             one radio slot with no read: begin, end
 *   read OFF LEN     a read inside a slot: "read STATUS HEX" (HEX only with status 0)
 *   write OFF HEX    "write STATUS"
 *   commit           "commit STATUS", and "import HEX" when the import was called
 */
#include <stdio.h>
#include <string.h>

#include "param_image.h"

#include "c_hex.h"

static it3_stub_state_t g_ctl;

int stub_import(it3_stub_state_t *s, const uint8_t *buf, uint16_t len)
{
    printf("import ");
    c_hex_print(buf, len);
    printf("\n");
    memcpy(s->b, buf, sizeof s->b);
    return 0;
}

static void set_state(unsigned v)
{
    unsigned i;
    for (i = 0; i < sizeof g_ctl.b; i++) g_ctl.b[i] = (uint8_t)(v + i);
}

int main(void)
{
    char line[512], hex[256];
    unsigned a, b;
    set_state(0);
    param_image_init(&g_ctl);
    while (fgets(line, sizeof line, stdin)) {
        if (sscanf(line, "set %u", &a) == 1) {
            set_state(a);
        } else if (strncmp(line, "slot", 4) == 0) {
            param_image_slot_begin();
            param_image_slot_end();
        } else if (sscanf(line, "read %u %u", &a, &b) == 2) {
            uint8_t data[64], status;
            param_image_slot_begin();
            status = param_image_read(&g_ctl, (uint16_t)a, (uint8_t)b, data);
            param_image_slot_end();
            printf("read %u ", (unsigned)status);
            c_hex_print(data, status == 0u ? b : 0u);
            printf("\n");
        } else if (sscanf(line, "write %u %255s", &a, hex) == 2) {
            uint8_t data[128];
            const size_t n = c_hex_parse(hex, data, sizeof data, "param_image_test");
            printf("write %u\n", (unsigned)param_image_write((uint16_t)a, (uint8_t)n, data));
        } else if (strncmp(line, "commit", 6) == 0) {
            printf("commit %u\n", (unsigned)param_image_commit(&g_ctl));
        } else {
            return 2;
        }
    }
    return 0;
}
