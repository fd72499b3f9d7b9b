/* The learned-parameter image over the radio (param_image.h). */
#include "param_image.h"

#include "it3_protocol.h"
#include "it3_radio.h"

#define IMAGE_CRC_AT (IT3_EXPORT_BYTES - 2u)      /* the image's checksum: its last two bytes, LE */
#define EXPORT_PER_SLOT 11u                       /* image bytes a radio slot exports: ~5,000 cycles */

static IT3_STATE_T s_snapshot;        /* the controller's state at the last read of offset 0 */
static uint8_t s_image[IT3_EXPORT_BYTES];   /* the snapshot's image, or (s_staged) PARAM_WRITE's bytes */
static uint8_t s_staged;
static uint16_t s_ready;              /* bytes of the snapshot's image exported (the checksum last) */
static uint16_t s_crc;                /* the checksum of s_image[0 .. s_ready) */
static uint16_t s_export_left;        /* bytes this radio slot may still export */

static void restart(void)
{
    s_ready = 0u;
    s_crc = 0xFFFFu;
    s_staged = 0u;
}

static void take(const IT3_STATE_T *ctl)
{
    s_snapshot = *ctl;
    restart();
}

/* Up to n more bytes of the snapshot's image, within the slot's budget. */
static void export_bytes(uint16_t n)
{
    if (s_staged) return;
    if (n > s_export_left) n = s_export_left;
    s_export_left = (uint16_t)(s_export_left - n);
    for (; n != 0u && s_ready < IMAGE_CRC_AT; n--, s_ready++) {
        s_image[s_ready] = IT3_EXPORT_BYTE(&s_snapshot, s_ready);
        s_crc = it3p_crc16_update(s_crc, &s_image[s_ready], 1u);
    }
    if (s_ready == IMAGE_CRC_AT) {
        s_image[IMAGE_CRC_AT] = (uint8_t)(s_crc & 0xFFu);
        s_image[IMAGE_CRC_AT + 1u] = (uint8_t)(s_crc >> 8);
        s_ready = IT3_EXPORT_BYTES;
    }
}

void param_image_init(const IT3_STATE_T *ctl)
{
    take(ctl);
}

void param_image_slot_begin(void)
{
    s_export_left = EXPORT_PER_SLOT;
}

void param_image_slot_end(void)
{
    export_bytes(s_export_left);
}

uint8_t param_image_read(const IT3_STATE_T *ctl, uint16_t offset, uint8_t len, uint8_t *data)
{
    const uint16_t end = (uint16_t)(offset + len);
    uint8_t i;
    if ((uint32_t)offset + len > (uint32_t)IT3_EXPORT_BYTES) return IT3P_ACK_BAD_OFFSET;
    if (offset == 0u) {
        take(ctl);                                /* a new snapshot (a staged write is dropped) */
        s_export_left = IT3RP_PARAM_CHUNK_MAX;    /* its first chunk at once: else its repeat would */
    }                                             /* take the snapshot again, and again */
    if (s_staged) return IT3P_ACK_BAD_STATE;
    if (end > s_ready + s_export_left) return PARAM_IMAGE_NOT_YET;
    if (end > s_ready) export_bytes((uint16_t)(end - s_ready));
    for (i = 0u; i < len; i++) data[i] = s_image[offset + i];
    return IT3P_ACK_OK;
}

uint8_t param_image_write(uint16_t offset, uint8_t len, const uint8_t *data)
{
    uint8_t i;
    if ((uint32_t)offset + len > (uint32_t)IT3_EXPORT_BYTES) return IT3P_ACK_BAD_OFFSET;
    s_staged = 1u;                                /* the snapshot's image is overwritten */
    for (i = 0u; i < len; i++) s_image[offset + i] = data[i];
    return IT3P_ACK_OK;
}

uint8_t param_image_commit(IT3_STATE_T *ctl)
{
    uint8_t status;
    if (!s_staged) return IT3P_ACK_BAD_STATE;
    status = it3p_import_status(IT3_IMPORT(ctl, s_image, (uint16_t)IT3_EXPORT_BYTES));
    restart();                                    /* the buffer: the last snapshot's image again */
    return status;
}
