// Minimal stand-in for the Arduino core so the sketch compiles on the host (syntax check only).
#pragma once
#include <stddef.h>
#include <stdint.h>

#define OUTPUT 1
#define INPUT 0
#define HIGH 1
#define LOW 0
#define A0 54

inline void pinMode(uint8_t, uint8_t) {}
inline void digitalWrite(uint8_t, uint8_t) {}
inline int analogRead(uint8_t) { return 102; }
inline unsigned long micros() { return 0; }

struct HardwareSerial {
  void begin(unsigned long) {}
  int available() { return 0; }
  int read() { return -1; }
  size_t write(const uint8_t*, size_t n) { return n; }
  size_t write(uint8_t) { return 1; }
  int availableForWrite() { return 63; }
};
inline HardwareSerial Serial, Serial1;
