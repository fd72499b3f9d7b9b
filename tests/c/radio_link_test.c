/*
 * Host harness of firmware/apps/patrol_robot/radio_link.c (tests/test_radio_link.py): the
 * NRF24L01 driver and the application's robot_command are fakes driven by a script on stdin.
 *
 *   rx HEX         a 32-byte payload waiting in the RX FIFO (an ACK payload from the bridge)
 *   busy | free    what nrf24l01_poll_tx answers from now on (BUSY, or SENT)
 *   slot | telem   radio_link_slot without / with a TELEM (period = the line number)
 *   counters       prints "counters telemetry answers busy commands bad"
 * Prints "tx HEX" for each payload sent and "exec TYPE SEQ" for each robot_command call.
 */
#include <stdio.h>
#include <string.h>

#include "it3_protocol.h"
#include "nrf24l01.h"
#include "radio_link.h"

#include "c_hex.h"

#define FIFO 3

static uint8_t g_rx[FIFO][NRF24L01_PAYLOAD];
static int g_rx_n;
static int g_busy;

int8_t nrf24l01_init(const nrf24l01_config_t *config) { (void)config; return NRF24L01_OK; }

int8_t nrf24l01_send(const uint8_t payload[NRF24L01_PAYLOAD])
{
    if (g_busy) return NRF24L01_ERR_STATE;
    printf("tx ");
    c_hex_print(payload, NRF24L01_PAYLOAD);
    printf("\n");
    return NRF24L01_OK;
}

int8_t nrf24l01_poll_tx(void) { return g_busy ? NRF24L01_BUSY : NRF24L01_SENT; }

int8_t nrf24l01_receive(uint8_t buf[NRF24L01_PAYLOAD])
{
    if (g_rx_n == 0) return 0;
    memcpy(buf, g_rx[0], NRF24L01_PAYLOAD);
    memmove(g_rx[0], g_rx[1], (size_t)(FIFO - 1) * NRF24L01_PAYLOAD);
    g_rx_n--;
    return 1;
}

/* The application's side: ACK OK for every command, PARAM_DATA (offset, len, bytes offset + i) for a read,
 * no answer yet for a read at an offset >= NOT_YET_OFFSET. */
#define NOT_YET_OFFSET 100u
uint8_t robot_command(const it3rp_msg_t *command, it3rp_msg_t *answer)
{
    printf("exec %u %u\n", (unsigned)command->type, (unsigned)command->seq);
    if (command->type == IT3RP_PARAM_READ && command->body.param.offset >= NOT_YET_OFFSET) return 0u;
    if (command->type == IT3RP_PARAM_READ) {
        uint8_t i;
        answer->type = IT3RP_PARAM_DATA;
        answer->body.param.offset = command->body.param.offset;
        answer->body.param.len = command->body.param.len;
        for (i = 0; i < command->body.param.len; i++)
            answer->body.param.data[i] = (uint8_t)(command->body.param.offset + i);
        return 1u;
    }
    answer->type = IT3RP_ACK;
    answer->body.ack.acked_type = command->type;
    answer->body.ack.acked_seq = command->seq;
    answer->body.ack.status = IT3P_ACK_OK;
    return 1u;
}

int main(void)
{
    char line[256], arg[128];
    uint32_t n = 0;
    if (radio_link_init() != NRF24L01_OK) return 3;
    while (fgets(line, sizeof line, stdin)) {
        n++;
        if (sscanf(line, "rx %127s", arg) == 1) {
            if (g_rx_n == FIFO || c_hex_parse(arg, g_rx[g_rx_n], NRF24L01_PAYLOAD, "radio_link_test") != NRF24L01_PAYLOAD)
                return 2;
            g_rx_n++;
        } else if (strncmp(line, "busy", 4) == 0) {
            g_busy = 1;
        } else if (strncmp(line, "free", 4) == 0) {
            g_busy = 0;
        } else if (strncmp(line, "slot", 4) == 0) {
            radio_link_slot(0);
        } else if (strncmp(line, "telem", 5) == 0) {
            it3rp_telem_t t;
            memset(&t, 0, sizeof t);
            t.period = n;
            t.r_um = 1000;
            radio_link_slot(&t);
        } else if (strncmp(line, "counters", 8) == 0) {
            const radio_link_counters_t *c = radio_link_counters();
            printf("counters %u %u %u %u %u\n", c->telemetry, c->answers, c->busy, c->commands, c->bad);
        } else {
            return 2;
        }
    }
    return 0;
}
