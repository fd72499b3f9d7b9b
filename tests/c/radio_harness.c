/*
 * Host test driver for firmware/core/it3_radio.c (used by tests/test_radio.py).
 *
 * Reads commands from stdin, one per line, writes one line per command:
 *   E <type> <seq> <fields...>  -> "<payloadhex>" (it3rp_encode) or "ERR <code>"
 *   D <hex|->                   -> "M <type> <seq> <fields...> <re-encoded payloadhex>" (it3rp_decode, then
 *                                  it3rp_encode of the result) or "ERR <code> <it3rp_ack_status>"
 *   I                           -> "I" after it3rp_seen_init of the harness's one it3rp_seen_t
 *   R <type> <seq> <status>     -> "1 <recorded status>" if it3rp_seen says repeat, else "0" and
 *                                  it3rp_seen_done(type, seq, status): the robot's handling of a command
 *   S                           -> "S <sizeof it3rp_msg_t>"
 *   F <q> <frac>                -> "F <it3rp_f16_of_fixed(q, frac)>"
 * fields by type: TELEM period r_um y_um u_mN e1hat_um theta_a_max_f16 ja_hat_f16 delta_hat_f16 rate faults
 * misses; ACK acked_type acked_seq status; PARAM_READ offset len; PARAM_WRITE / PARAM_DATA offset
 * <datahex|->; SET_AMPLITUDE scale_q16; START, STOP, PARAM_COMMIT none.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "it3_radio.h"

#include "c_hex.h"

#define LINE_CHARS 4096u

static char line[LINE_CHARS];

static long long next_int(void)
{
    char *tok = strtok(NULL, " \t\r\n"), *end;
    long long v;
    if (tok == NULL) {
        fprintf(stderr, "radio_harness: missing integer\n");
        exit(2);
    }
    v = strtoll(tok, &end, 10);
    if (*end != '\0') {
        fprintf(stderr, "radio_harness: bad integer %s\n", tok);
        exit(2);
    }
    return v;
}

/* The next token as hex into out (at most cap bytes); the count. */
static size_t next_hex(uint8_t *out, size_t cap)
{
    return c_hex_parse(strtok(NULL, " \t\r\n"), out, cap, "radio_harness");
}

static void read_fields(it3rp_msg_t *m)
{
    it3rp_telem_t *t = &m->body.telem;
    switch (m->type) {
    case IT3RP_TELEM:
        t->period = (uint32_t)next_int();
        t->r_um = (int32_t)next_int();
        t->y_um = (int32_t)next_int();
        t->u_mN = (int32_t)next_int();
        t->e1hat_um = (int32_t)next_int();
        t->theta_a_max_f16 = (uint16_t)next_int();
        t->ja_hat_f16 = (uint16_t)next_int();
        t->delta_hat_f16 = (uint16_t)next_int();
        t->rate = (int32_t)next_int();
        t->faults = (uint16_t)next_int();
        t->misses = (uint16_t)next_int();
        break;
    case IT3RP_ACK:
        m->body.ack.acked_type = (uint8_t)next_int();
        m->body.ack.acked_seq = (uint16_t)next_int();
        m->body.ack.status = (uint8_t)next_int();
        break;
    case IT3RP_PARAM_READ:
        m->body.param.offset = (uint16_t)next_int();
        m->body.param.len = (uint8_t)next_int();
        break;
    case IT3RP_PARAM_WRITE: case IT3RP_PARAM_DATA: {
        static uint8_t buf[LINE_CHARS / 2u];
        size_t n, i;
        m->body.param.offset = (uint16_t)next_int();
        n = next_hex(buf, sizeof buf);
        m->body.param.len = (uint8_t)(n > 255u ? 255u : n);   /* > 22: the encoder must refuse it */
        for (i = 0; i < n && i < IT3RP_PARAM_CHUNK_MAX; i++) m->body.param.data[i] = buf[i];
        break;
    }
    case IT3RP_SET_AMPLITUDE:
        m->body.amplitude_q16 = (uint32_t)next_int();
        break;
    default:
        break;
    }
}

static void print_fields(const it3rp_msg_t *m)
{
    const it3rp_telem_t *t = &m->body.telem;
    switch (m->type) {
    case IT3RP_TELEM:
        printf(" %lu %ld %ld %ld %ld %u %u %u %ld %u %u", (unsigned long)t->period, (long)t->r_um,
               (long)t->y_um, (long)t->u_mN, (long)t->e1hat_um, (unsigned)t->theta_a_max_f16,
               (unsigned)t->ja_hat_f16, (unsigned)t->delta_hat_f16, (long)t->rate,
               (unsigned)t->faults, (unsigned)t->misses);
        break;
    case IT3RP_ACK:
        printf(" %u %u %u", (unsigned)m->body.ack.acked_type, (unsigned)m->body.ack.acked_seq,
               (unsigned)m->body.ack.status);
        break;
    case IT3RP_PARAM_READ:
        printf(" %u %u", (unsigned)m->body.param.offset, (unsigned)m->body.param.len);
        break;
    case IT3RP_PARAM_WRITE: case IT3RP_PARAM_DATA:
        printf(" %u ", (unsigned)m->body.param.offset);
        c_hex_print(m->body.param.data, m->body.param.len);
        break;
    case IT3RP_SET_AMPLITUDE:
        printf(" %lu", (unsigned long)m->body.amplitude_q16);
        break;
    default:
        break;
    }
}

int main(void)
{
    static it3rp_seen_t seen;
    it3rp_seen_init(&seen);
    while (fgets(line, sizeof line, stdin) != NULL) {
        char *cmd = strtok(line, " \t\r\n");
        it3rp_msg_t m;
        uint8_t payload[IT3RP_PAYLOAD_BYTES], in[LINE_CHARS / 2u];
        int rc;
        if (cmd == NULL) continue;
        memset(&m, 0, sizeof m);
        if (strcmp(cmd, "E") == 0) {
            m.type = (uint8_t)next_int();
            m.seq = (uint16_t)next_int();
            read_fields(&m);
            rc = it3rp_encode(&m, payload);
            if (rc != IT3RP_OK) printf("ERR %d", rc);
            else c_hex_print(payload, sizeof payload);
        } else if (strcmp(cmd, "D") == 0) {
            size_t n = next_hex(in, sizeof in);
            rc = it3rp_decode(in, n, &m);
            if (rc != IT3RP_OK) {
                printf("ERR %d %d", rc, it3rp_ack_status(rc));
            } else {
                printf("M %u %u", (unsigned)m.type, (unsigned)m.seq);
                print_fields(&m);
                rc = it3rp_encode(&m, payload);
                if (rc != IT3RP_OK) printf(" ERR %d", rc);
                else {
                    fputs(" ", stdout);
                    c_hex_print(payload, sizeof payload);
                }
            }
        } else if (strcmp(cmd, "I") == 0) {
            it3rp_seen_init(&seen);
            fputs("I", stdout);
        } else if (strcmp(cmd, "R") == 0) {
            uint8_t type = (uint8_t)next_int();
            uint16_t seq = (uint16_t)next_int();
            uint8_t status = (uint8_t)next_int();
            if (it3rp_seen(&seen, type, seq)) {
                printf("1 %u", (unsigned)seen.status);
            } else {
                it3rp_seen_done(&seen, type, seq, status);
                fputs("0", stdout);
            }
        } else if (strcmp(cmd, "F") == 0) {
            int32_t q = (int32_t)next_int();
            int8_t frac = (int8_t)next_int();
            printf("F %u", (unsigned)it3rp_f16_of_fixed(q, frac));
        } else if (strcmp(cmd, "S") == 0) {
            printf("S %u", (unsigned)sizeof(it3rp_msg_t));
        } else {
            fprintf(stderr, "radio_harness: unknown command %s\n", cmd);
            return 2;
        }
        fputs("\n", stdout);
    }
    return 0;
}
