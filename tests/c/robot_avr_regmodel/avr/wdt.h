/*
 * A stand-in for avr-libc's <avr/wdt.h> on the host: the timed sequences (inline asm in
 * avr-libc) become calls into the register model, which records them and sets WDTCSR as
 * the sequence would (avr-libc's formula: WDE | WDP3 if bit 3 of the timeout | its bits 2..0).
 */
#ifndef REGMODEL_AVR_WDT_H
#define REGMODEL_AVR_WDT_H

#include <stdint.h>
#include <avr/io.h>

#define WDTO_15MS 0
#define WDTO_30MS 1
#define WDTO_60MS 2

void wdt_enable(uint8_t timeout);
void wdt_disable(void);
void regmodel_wdr(void);
#define wdt_reset() regmodel_wdr()

#endif /* REGMODEL_AVR_WDT_H */
