/*
 * A correction of simavr 1.6's SPI master (the Debian libsimavr2 the virtual robot links): it
 * finishes every byte a fixed 100 us after SPDR was written, whatever the SPI clock, so a driver
 * that polls SPIF with a bound made for the real byte time (8 SCK periods: 2 us at clk/4) times
 * out, and a 33-byte radio frame takes 3.3 ms instead of 66 us.  vrobot_spi_attach puts its own
 * SPDR write handler in place of simavr's: it does what simavr's does (SPIF cleared, the byte
 * stored) and finishes the byte after 8 SCK periods of the clock SPCR's SPR1:0 and SPSR's SPI2X
 * select (fosc/2 .. fosc/128), raising SPIF and the SPI's output IRQ as simavr would.  A slave
 * (vrobot_nrf24l01.c) answers on the SPI's input IRQ from that output IRQ's notify.
 * Nothing else is changed (simavr's SPDR read handler stays).
 */
#ifndef VROBOT_SPI_H
#define VROBOT_SPI_H

#include <stddef.h>

#include <avr_spi.h>
#include <sim_avr.h>

typedef struct {
    avr_t *avr;
    avr_spi_t *spi;               /* simavr's SPI (the parameter of its SPDR write handler) */
} vrobot_spi_t;

/* Before anything else hooks SPDR.  0, or -1 with a message in err (not simavr's SPI handler). */
int vrobot_spi_attach(vrobot_spi_t *s, avr_t *avr, char *err, size_t err_len);

#endif /* VROBOT_SPI_H */
