/*
 * A stand-in for avr-libc's <avr/io.h> (ATmega328P) on the host: the registers the robot
 * board layer uses, at their data-space addresses, with avr-libc's names and bit numbers
 * (tests/test_robot_avr_board.py checks them against avr-gcc's headers).
 *
 * Every register access goes through the register model (regmodel.c): the access first
 * lets the model take in the one before (a write to TWCR starts a TWI operation, a byte
 * written to UDR0 is sent, ...), lets a CPU cycle pass, takes pending interrupts, then
 * refreshes what the access will see (TCNT1 from the model's clock).
 *
 * With REGMODEL_ADDRESSES defined (regmodel.c, the test driver) a register's name is its
 * bare address instead: the model and the tests look at the registers without an access.
 * _SFR_MEM8/_SFR_MEM16 are avr-libc's own names for the two kinds of register.
 */
#ifndef REGMODEL_AVR_IO_H
#define REGMODEL_AVR_IO_H

#include <stdint.h>

volatile uint8_t *regmodel_io8(uint8_t addr);
volatile uint16_t *regmodel_io16(uint8_t addr);

#if defined(REGMODEL_ADDRESSES)
#define _SFR_MEM8(addr) (addr)
#define _SFR_MEM16(addr) (addr)
#else
#define _SFR_MEM8(addr) (*regmodel_io8(addr))
#define _SFR_MEM16(addr) (*regmodel_io16(addr))
#endif

/* ports */
#define DDRB   _SFR_MEM8(0x24)
#define PORTB  _SFR_MEM8(0x25)
#define DDRC   _SFR_MEM8(0x27)
#define PORTC  _SFR_MEM8(0x28)
#define DDRD   _SFR_MEM8(0x2A)
#define PORTD  _SFR_MEM8(0x2B)
#define PIND   _SFR_MEM8(0x29)
#define PB0 0
#define PB1 1
#define PB2 2
#define PB3 3
#define PB4 4
#define PB5 5
#define PC4 4
#define PC5 5
#define PD2 2
#define PD3 3
#define PD4 4
#define PD5 5
#define PD6 6

/* SPI */
#define SPCR   _SFR_MEM8(0x4C)
#define SPR0 0
#define SPR1 1
#define CPHA 2
#define CPOL 3
#define MSTR 4
#define DORD 5
#define SPE  6
#define SPIE 7
#define SPSR   _SFR_MEM8(0x4D)
#define SPI2X 0
#define WCOL  6
#define SPIF  7
#define SPDR   _SFR_MEM8(0x4E)

/* status, reset flags, watchdog */
#define SREG   _SFR_MEM8(0x5F)
#define MCUSR  _SFR_MEM8(0x54)
#define PORF  0
#define EXTRF 1
#define BORF  2
#define WDRF  3
#define WDTCSR _SFR_MEM8(0x60)
#define WDP0 0
#define WDP1 1
#define WDP2 2
#define WDE  3
#define WDCE 4
#define WDP3 5
#define WDIE 6
#define WDIF 7

/* Timer1 */
#define TIFR1  _SFR_MEM8(0x36)
#define TOV1  0
#define OCF1A 1
#define OCF1B 2
#define ICF1  5
#define TIMSK1 _SFR_MEM8(0x6F)
#define TOIE1  0
#define OCIE1A 1
#define OCIE1B 2
#define ICIE1  5
#define TCCR1A _SFR_MEM8(0x80)
#define TCCR1B _SFR_MEM8(0x81)
#define CS10 0
#define TCNT1  _SFR_MEM16(0x84)
#define TCNT1L _SFR_MEM8(0x84)
#define TCNT1H _SFR_MEM8(0x85)
#define OCR1A  _SFR_MEM16(0x88)
#define OCR1B  _SFR_MEM16(0x8A)

/* ADC */
#define ADC    _SFR_MEM16(0x78)
#define ADCL   _SFR_MEM8(0x78)
#define ADCH   _SFR_MEM8(0x79)
#define ADCSRA _SFR_MEM8(0x7A)
#define ADPS0 0
#define ADPS1 1
#define ADPS2 2
#define ADIE  3
#define ADIF  4
#define ADATE 5
#define ADSC  6
#define ADEN  7
#define ADMUX  _SFR_MEM8(0x7C)
#define MUX0  0
#define ADLAR 5
#define REFS0 6
#define REFS1 7
#define DIDR0  _SFR_MEM8(0x7E)

/* TWI */
#define TWBR   _SFR_MEM8(0xB8)
#define TWSR   _SFR_MEM8(0xB9)
#define TWPS0 0
#define TWPS1 1
#define TWS3  3
#define TWS4  4
#define TWS5  5
#define TWS6  6
#define TWS7  7
#define TWDR   _SFR_MEM8(0xBB)
#define TWCR   _SFR_MEM8(0xBC)
#define TWIE  0
#define TWEN  2
#define TWWC  3
#define TWSTO 4
#define TWSTA 5
#define TWEA  6
#define TWINT 7

/* USART0 */
#define UCSR0A _SFR_MEM8(0xC0)
#define U2X0  1
#define UDRE0 5
#define TXC0  6
#define UCSR0B _SFR_MEM8(0xC1)
#define TXEN0  3
#define RXEN0  4
#define UDRIE0 5
#define RXCIE0 7
#define UDR0   _SFR_MEM8(0xC6)

#endif /* REGMODEL_AVR_IO_H */
