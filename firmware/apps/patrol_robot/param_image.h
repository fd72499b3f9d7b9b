/*
 * The learned-parameter image over the radio (docs/radio.md): what PARAM_READ reads, PARAM_WRITE
 * stages and PARAM_COMMIT imports.  The image is the controller's own (IT3_EXPORT_BYTES, with its
 * header and checksum; codegen/image.py).
 *
 * A run's image is read a chunk at a time while its parameters move every period, so a read of
 * offset 0 takes a snapshot (a copy of the controller's state) and every chunk comes from it: the
 * laptop gets one image that matches its checksum.  The snapshot's image is exported a few bytes per
 * radio slot (a byte costs ~450 cycles on the AVR: the whole at once would not fit beside the
 * step); a read of bytes the slot cannot export is not answered yet (the laptop's repeat is).  One
 * buffer holds either that image or the bytes PARAM_WRITE staged (the AVR's RAM): a write
 * overwrites the snapshot's image, a read of offset 0 drops a staged write.
 */
#ifndef PARAM_IMAGE_H
#define PARAM_IMAGE_H

#include <stdint.h>

#include "it3_controller_api.h"

#define PARAM_IMAGE_NOT_YET 0xFFu     /* param_image_read: not exported yet, no answer */

/* The first snapshot (at boot: a read that does not start at 0 reads it). */
void param_image_init(const IT3_STATE_T *ctl);
/* A radio slot's export: begin gives it its budget, end exports what the reads left of it. */
void param_image_slot_begin(void);
void param_image_slot_end(void);
/* PARAM_READ of len bytes at offset into data: IT3P_ACK_OK, PARAM_IMAGE_NOT_YET, or the refusal
 * (IT3P_ACK_BAD_OFFSET; IT3P_ACK_BAD_STATE while a write is staged and offset is not 0). */
uint8_t param_image_read(const IT3_STATE_T *ctl, uint16_t offset, uint8_t len, uint8_t *data);
/* PARAM_WRITE: IT3P_ACK_OK (staged) or IT3P_ACK_BAD_OFFSET.  The caller checks the robot's state. */
uint8_t param_image_write(uint16_t offset, uint8_t len, const uint8_t *data);
/* PARAM_COMMIT of the staged image: the import's status (header, checksum and every parameter's box
 * checked before a byte is written), IT3P_ACK_BAD_STATE with nothing staged. */
uint8_t param_image_commit(IT3_STATE_T *ctl);

#endif /* PARAM_IMAGE_H */
