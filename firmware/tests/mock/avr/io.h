// Host stand-in for <avr/io.h>: the registers the sketch touches, as plain variables (syntax
// check only; nothing here behaves like the chip).
#pragma once
#include <stdint.h>

#define _BV(bit) (1u << (bit))
inline volatile uint8_t PINL, PORTL, DDRL, ADMUX, ADCSRA, ADCSRB, TCCR3A, TCCR3B, TIMSK3, SREG;
inline volatile uint16_t ADC, OCR3A, TCNT3;
enum { REFS0 = 6, MUX5 = 3, ADEN = 7, ADSC = 6, ADIE = 3, ADIF = 4, ADPS2 = 2, ADPS1 = 1, WGM32 = 3,
       CS31 = 1, OCIE3A = 1 };
