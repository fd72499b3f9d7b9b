/*
 * it3gen controller API map for the stub controller (firmware/stub/).
 * A real generated controller directory provides the same file, mapping the
 * generic IT3_* names onto <prefix>_* symbols; the firmware uses only these.
 */
#ifndef IT3_CONTROLLER_API_H
#define IT3_CONTROLLER_API_H

#include "stub_controller.h"        /* generated: <prefix>_controller.h */

#define IT3_STATE_T        stub_state_t
#define IT3_INPUTS_T       stub_inputs_t      /* struct { int32_t y[N_CH]; int32_t ref[N_REF]; } */
#define IT3_OUTPUTS_T      stub_outputs_t     /* struct { int32_t u[N_CH]; } */
#define IT3_INIT(s)        stub_init(s)
#define IT3_STEP(s, i, o)  stub_step(s, i, o)
#define IT3_SAFE_OUTPUT(o) stub_safe_output(o)
#define IT3_OVERFLOWS(s)   stub_overflow_count(s)
#define IT3_EXPORT_BYTES   STUB_EXPORT_BYTES
#define IT3_EXPORT_BYTE(s, k)      stub_export_byte(s, k)
#define IT3_IMPORT(s, buf, len)    stub_import(s, buf, len)   /* whole image; < 0 refused, state kept */
#define IT3_INPUT_BYTES    STUB_INPUT_BYTES
#define IT3_OUTPUT_BYTES   STUB_OUTPUT_BYTES
#define IT3_N_CHANNELS     STUB_N_CHANNELS
#define IT3_TS_US          STUB_TS_US
#define IT3_NUMERIC_FLOAT  0
#define IT3_PREFIX_STR     "stub"

#endif /* IT3_CONTROLLER_API_H */
