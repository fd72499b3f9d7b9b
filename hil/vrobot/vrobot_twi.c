/* The TWI master status correction (vrobot_twi.h). */
#include "vrobot_twi.h"

#include <string.h>

#include <avr_twi.h>

#define VROBOT_TWSR 0xB9u                 /* ATmega328P data-space addresses */
#define VROBOT_TWCR 0xBCu
#define TWINT_BIT 7u
#define TWSR_STATUS_MASK 0xF8u
#define MTX_ADR_ACK 0x18u
#define MTX_ADR_NACK 0x20u
#define MTX_DATA_ACK 0x28u
#define MTX_DATA_NACK 0x30u

static void bus_message(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_twi_t *t = (vrobot_twi_t *)param;
    avr_twi_msg_irq_t msg;
    (void)irq;
    msg.u.v = value;
    if (msg.u.twi.msg & TWI_COND_START)
        t->after_sla_w = (uint8_t)!(msg.u.twi.addr & 1u);
    else if (msg.u.twi.msg & (TWI_COND_WRITE | TWI_COND_READ | TWI_COND_STOP))
        t->after_sla_w = 0;
}

static void status_set(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_twi_t *t = (vrobot_twi_t *)param;
    (void)irq;
    if (!t->after_sla_w)
        return;
    t->after_sla_w = 0;
    uint8_t *twsr = &t->avr->data[VROBOT_TWSR];
    const uint8_t status = (uint8_t)(value & TWSR_STATUS_MASK);
    if (status == MTX_DATA_ACK || status == MTX_DATA_NACK) {
        *twsr = (uint8_t)((*twsr & ~TWSR_STATUS_MASK) | (status == MTX_DATA_ACK ? MTX_ADR_ACK : MTX_ADR_NACK));
        t->corrected++;
    }
}

/* After simavr's own write handler of TWCR: a one written to TWINT clears it. */
static void twcr_written(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)param;
    if (v & (1u << TWINT_BIT))
        avr->data[addr] = (uint8_t)(avr->data[addr] & ~(1u << TWINT_BIT));
}

void vrobot_twi_attach(vrobot_twi_t *t, avr_t *avr)
{
    static const char *names[2] = {"32<twi_fix.bus", "8<twi_fix.status"};
    memset(t, 0, sizeof *t);
    t->avr = avr;
    t->irq = avr_alloc_irq(&avr->irq_pool, 0, 2, names);
    avr_irq_register_notify(t->irq + 0, bus_message, t);
    avr_irq_register_notify(t->irq + 1, status_set, t);
    avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), t->irq + 0);
    avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_STATUS), t->irq + 1);
    avr_register_io_write(avr, VROBOT_TWCR, twcr_written, t);   /* simavr muxes it after its own */
}
