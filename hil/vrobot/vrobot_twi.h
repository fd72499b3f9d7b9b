/*
 * Corrections of simavr 1.6's TWI master (the Debian libsimavr2 the virtual robot links), two
 * departures from the datasheet that break a register-level driver (simavr fixed both after 1.6):
 * - writing a one to TWINT does not clear it (simavr keeps the flag "sticky"), so a driver that
 *   polls TWINT sees the last status again at once: a write hook on TWCR, run after simavr's own,
 *   clears TWINT when the firmware wrote a one to it (the next status sets it again);
 * - after SLA+W it reports a data byte's status (0x28 ACK / 0x30 NACK) instead of the address's
 *   (0x18 / 0x20): when the status that follows an SLA+W on the bus is a data byte's, TWSR is
 *   rewritten to the address's before the firmware can read it (simavr's status IRQ comes before
 *   it raises TWINT).
 * Nothing else is changed.
 */
#ifndef VROBOT_TWI_H
#define VROBOT_TWI_H

#include <stdint.h>

#include <sim_avr.h>
#include <sim_irq.h>

typedef struct {
    avr_t *avr;
    avr_irq_t *irq;               /* [0] from the TWI's output, [1] from its status */
    uint8_t after_sla_w;          /* the last bus event was an SLA+W */
    uint32_t corrected;           /* SLA+W statuses rewritten */
} vrobot_twi_t;

void vrobot_twi_attach(vrobot_twi_t *t, avr_t *avr);

#endif /* VROBOT_TWI_H */
