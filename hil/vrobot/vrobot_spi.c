/* The SPI master byte-time correction (vrobot_spi.h). */
#include "vrobot_spi.h"

#include <stdio.h>
#include <string.h>

#include <sim_io.h>
#include <sim_time.h>

#define VROBOT_SPCR 0x4Cu                 /* ATmega328P data-space addresses */
#define VROBOT_SPSR 0x4Du
#define VROBOT_SPDR 0x4Eu
#define SPI2X_BIT 0u
#define SPR_MASK 0x03u

/* SCK periods in CPU cycles: SPR1:0 = 0..3 -> fosc/4, /16, /64, /128; SPI2X halves them. */
static avr_cycle_count_t byte_cycles(const avr_t *avr)
{
    static const unsigned dividers[4] = {4u, 16u, 64u, 128u};
    unsigned divider = dividers[avr->data[VROBOT_SPCR] & SPR_MASK];
    if (avr->data[VROBOT_SPSR] & (1u << SPI2X_BIT))
        divider /= 2u;
    return 8u * divider;
}

/* The byte is out (simavr's avr_spi_raise, at the right time). */
static avr_cycle_count_t byte_done(avr_t *avr, avr_cycle_count_t when, void *param)
{
    vrobot_spi_t *s = (vrobot_spi_t *)param;
    (void)when;
    if (avr_regbit_get(avr, s->spi->spe) && avr_regbit_get(avr, s->spi->mstr)) {
        avr_raise_interrupt(avr, &s->spi->spi);
        avr_raise_irq(s->spi->io.irq + SPI_IRQ_OUTPUT, avr->data[VROBOT_SPDR]);
    }
    return 0;
}

/* simavr's avr_spi_write, with the byte finishing after its SCK periods instead of 100 us. */
static void spdr_written(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    vrobot_spi_t *s = (vrobot_spi_t *)param;
    avr_regbit_clear(avr, s->spi->spi.raised);
    avr_core_watch_write(avr, addr, v);
    avr_cycle_timer_register(avr, byte_cycles(avr), byte_done, s);
}

int vrobot_spi_attach(vrobot_spi_t *s, avr_t *avr, char *err, size_t err_len)
{
    const avr_io_addr_t io = AVR_DATA_TO_IO(VROBOT_SPDR);
    avr_spi_t *spi = (avr_spi_t *)avr->io[io].w.param;
    memset(s, 0, sizeof *s);
    if (!avr->io[io].w.c || !spi || spi->r_spdr != VROBOT_SPDR) {
        snprintf(err, err_len, "simavr's SPDR handler is not its SPI's (another simavr version?)");
        return -1;
    }
    s->avr = avr;
    s->spi = spi;
    avr->io[io].w.c = spdr_written;
    avr->io[io].w.param = s;
    return 0;
}
