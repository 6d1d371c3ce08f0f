// Host stand-in for <avr/interrupt.h> (syntax check only).
#pragma once
#define ISR(vector) extern "C" void vector()
inline void cli() {}
inline void sei() {}
