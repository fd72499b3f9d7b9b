/*
 * A stand-in for avr-libc's <avr/interrupt.h> on the host: ISR(v) defines an ordinary
 * function v() that the register model (regmodel.c) calls when the interrupt is pending,
 * enabled and SREG's I bit set; sei() and cli() set and clear that bit in the model.
 */
#ifndef REGMODEL_AVR_INTERRUPT_H
#define REGMODEL_AVR_INTERRUPT_H

#include <avr/io.h>

#define ISR(vector) void vector(void); void vector(void)

void regmodel_sei(void);
void regmodel_cli(void);
#define sei() regmodel_sei()
#define cli() regmodel_cli()

#endif /* REGMODEL_AVR_INTERRUPT_H */
