/*
 * Stub controller for the it3gen firmware (stands in for a generated
 * <prefix>_controller.{h,c} with exactly the same API).
 *
 *   1 channel, order 2: inputs y[1], ref[3] (r, r', r''), output u[1], Q16.16.
 *   u = sat(-(K * (y - ref[0])) >> 16), K = 2.0, |u| <= 100.0 (saturation and
 *   an out-of-range error count as overflows).
 *   A learned "theta" of 16 int32 changes every step:
 *     theta[n mod 16] = clamp(theta[n mod 16] + (e >> 4) + 1, +-THETA_MAX), n = step index.
 *   Export image (STUB_EXPORT_BYTES = 70, little-endian):
 *     magic u16 (0x3349) | version u8 (1) | count u8 (16) | theta 16 x i32 | crc u16
 *     crc = it3p_crc16 (CRC-16/CCITT-FALSE) over bytes 0..67.
 *   Import (of a whole image, as the generated <prefix>_import): checks length
 *   (-1), magic, version and count (-2), CRC (-3) and |theta| <= THETA_MAX (-4)
 *   before it writes anything; refused, the state is left as it was.
 *
 * C99, <stdint.h> only, no heap.
 */
#ifndef STUB_CONTROLLER_H
#define STUB_CONTROLLER_H

#include <stdint.h>

#define STUB_N_CHANNELS 1
#define STUB_N_REF 3
#define STUB_N_THETA 16
#define STUB_TS_US 1000u
#define STUB_INPUT_BYTES (4u * (STUB_N_CHANNELS + STUB_N_REF))
#define STUB_OUTPUT_BYTES (4u * STUB_N_CHANNELS)
#define STUB_EXPORT_HEADER 4u
#define STUB_EXPORT_BYTES (STUB_EXPORT_HEADER + 4u * STUB_N_THETA + 2u)

#define STUB_MAGIC 0x3349u
#define STUB_IMAGE_VERSION 1u
#define STUB_K_Q16 131072L          /* 2.0 */
#define STUB_U_MAX_Q16 6553600L     /* 100.0 */
#define STUB_THETA_MAX_Q16 65536000L /* 1000.0 */

typedef struct { int32_t y[STUB_N_CHANNELS]; int32_t ref[STUB_N_REF]; } stub_inputs_t;
typedef struct { int32_t u[STUB_N_CHANNELS]; } stub_outputs_t;

typedef struct {
    int32_t theta[STUB_N_THETA];
    uint32_t steps;
    uint32_t overflows;
} stub_state_t;

void stub_init(stub_state_t *s);
void stub_step(stub_state_t *s, const stub_inputs_t *in, stub_outputs_t *out);
void stub_safe_output(stub_outputs_t *out);
uint32_t stub_overflow_count(const stub_state_t *s);
uint8_t stub_export_byte(const stub_state_t *s, uint16_t k);
int stub_import(stub_state_t *s, const uint8_t *buf, uint16_t len);

#endif /* STUB_CONTROLLER_H */
