// softtwin rig firmware for the Arduino Mega 2560 (protocol v2, docs/rig-protocol.md).
//
// Host: USB Serial at 115200 baud, COBS frames. Orientation sensor: HC-05 on Serial1 at 38400
// baud, ASCII lines "$ORI,<angle_deg>,<direction_deg>*HH\r\n" (HH = XOR of the characters between
// '$' and '*', two hex digits; angle 0..180, direction -180..180, at most two decimals).
// Six 3/3 valves, each driven through two MOSFETs: pin A energises the inflate solenoid, pin B
// the exhaust-closed solenoid; A=0,B=0 exhaust (the unpowered, safe position), A=1,B=1 inflate,
// A=0,B=1 hold. Optional pressure sensors (0.5-4.5 V ratiometric, 0..100 kPa) on A0..A5.
// All protocol and safety logic is in rig_core.cpp (plain C++, unit-tested on the host).

#include "rig_core.h"

namespace {

const uint8_t kPinA[rig::kChambers] = {22, 24, 26, 28, 30, 32};  // inflate solenoid
const uint8_t kPinB[rig::kChambers] = {23, 25, 27, 29, 31, 33};  // exhaust-closed solenoid
const uint8_t kPinPump = 8;
const uint8_t kPressurePins[rig::kChambers] = {A0, A0 + 1, A0 + 2, A0 + 3, A0 + 4, A0 + 5};

// The bits of chambers with a sensor on A0..A5. build.sh also builds softtwin_rig_sensors.elf
// with -DSOFTTWIN_PRESSURE_FITTED=0x3F for the virtual rig (twin emulate --firmware).
#ifndef SOFTTWIN_PRESSURE_FITTED
#define SOFTTWIN_PRESSURE_FITTED 0x00
#endif

rig::Config make_config() {
  rig::Config c;
  c.chambers_fitted = 0x3F;
  c.pressure_fitted = SOFTTWIN_PRESSURE_FITTED;
  c.angle_limit_cdeg = 7000;
  c.max_pressure_dapa = 6000;
  return c;
}

void host_write(const uint8_t* data, size_t len, void*) {
  // The UART always drains at 115200 baud (the 16U2 USB bridge drops bytes when no host reads),
  // so a full 64-byte TX buffer blocks the loop for at most ~5.6 ms; frames are never cut.
  Serial.write(data, len);
}

rig::Core* core = nullptr;
uint32_t clock_us() { return static_cast<uint32_t>(micros()); }
uint8_t applied[rig::kChambers];

void drive_valve(uint8_t i, uint8_t state) {
  const uint8_t a = state == rig::kInflate ? HIGH : LOW;
  const uint8_t b = state == rig::kExhaust ? LOW : HIGH;
  digitalWrite(kPinA[i], a);
  digitalWrite(kPinB[i], b);
}

int32_t read_pressure_dapa(uint8_t i) {
  // 0.5 V -> 0 kPa, 4.5 V -> 100 kPa; 1 count = 4.88 mV.
  const int32_t counts = analogRead(kPressurePins[i]);
  return (counts - 102) * 10000L / 819L;
}

}  // namespace

void setup() {
  for (uint8_t i = 0; i < rig::kChambers; ++i) {
    pinMode(kPinA[i], OUTPUT);
    pinMode(kPinB[i], OUTPUT);
    drive_valve(i, rig::kExhaust);  // safe state before anything else
    applied[i] = rig::kExhaust;
  }
  pinMode(kPinPump, OUTPUT);
  digitalWrite(kPinPump, HIGH);
  Serial.begin(115200);
  Serial1.begin(38400);
  static rig::Core instance(make_config(), micros(), host_write, nullptr);
  instance.set_clock(clock_us);
  core = &instance;
}

void loop() {
  const rig::Config cfg = make_config();
  while (Serial.available() > 0) core->on_host_byte(static_cast<uint8_t>(Serial.read()), micros());
  while (Serial1.available() > 0) {
    core->on_sensor_byte(static_cast<uint8_t>(Serial1.read()), micros());
  }
  for (uint8_t i = 0; i < rig::kChambers; ++i) {
    if ((cfg.pressure_fitted >> i) & 1) core->set_pressure_dapa(i, read_pressure_dapa(i));
  }
  core->poll(micros());
  for (uint8_t i = 0; i < rig::kChambers; ++i) {
    const uint8_t v = core->valve(i);
    if (v != applied[i]) {
      drive_valve(i, v);
      applied[i] = v;
    }
  }
}
