/* The air channel (vrobot_air.h). */
#include "vrobot_air.h"

#include <string.h>

#include "vrobot_nrf24l01.h"

#define CYCLES_PER_US 16u
#define PCF_BITS 9u

void vrobot_air_init(vrobot_air_t *air, double loss, uint64_t delay_cycles, uint64_t seed)
{
    memset(air, 0, sizeof *air);
    air->loss = loss;
    air->delay_cycles = delay_cycles;
    vrobot_noise_init(&air->rng, seed, VROBOT_STREAM_RADIO);
}

void vrobot_air_join(vrobot_air_t *air, int side, struct vrobot_nrf24l01 *radio)
{
    air->radio[side] = radio;
}

void vrobot_air_send(vrobot_air_t *air, int from, const vrobot_air_frame_t *frame, uint64_t start)
{
    air->sent[from][frame->kind]++;
    if (air->loss > 0 && vrobot_noise_uniform(&air->rng) <= air->loss) {
        air->lost[from][frame->kind]++;
        return;
    }
    if (air->radio[1 - from])
        vrobot_nrf24l01_hear(air->radio[1 - from], frame, start + air->delay_cycles);
}

uint64_t vrobot_air_cycles(uint8_t rate, uint8_t address_bytes, uint8_t length, uint8_t crc_bytes)
{
    static const uint64_t cycles_per_bit[3] = {4u * CYCLES_PER_US, CYCLES_PER_US, CYCLES_PER_US / 2u};
    const uint64_t bits = 8u * (1u + (uint64_t)address_bytes + length + crc_bytes) + PCF_BITS;
    return bits * cycles_per_bit[rate % 3u];
}

uint16_t vrobot_air_crc(const vrobot_air_frame_t *frame)
{
    uint16_t crc = 0xFFFFu;
    const uint8_t n = (uint8_t)(frame->address_bytes + frame->length);
    for (uint8_t i = 0; i < n; i++) {
        const uint8_t byte = i < frame->address_bytes ? frame->address[i] : frame->payload[i - frame->address_bytes];
        crc = (uint16_t)(crc ^ (uint16_t)(byte << 8));
        for (int bit = 0; bit < 8; bit++)
            crc = (uint16_t)(crc & 0x8000u ? (unsigned)(crc << 1) ^ 0x1021u : (unsigned)(crc << 1));
    }
    return crc;
}
