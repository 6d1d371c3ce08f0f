// softtwin rig firmware for the Arduino Mega 2560 (protocol v2, docs/rig-protocol.md).
//
// Host: USB Serial at 115200 baud, COBS frames. Orientation sensor: HC-05 on Serial1 at 38400
// baud, ASCII lines "$ORI,<angle_deg>,<direction_deg>*HH\r\n" (HH = XOR of the characters between
// '$' and '*', two hex digits; angle 0..180, direction -180..180, at most two decimals).
// Six 3/3 valves, each driven through two MOSFETs: pin A energises the inflate solenoid, pin B
// the exhaust-closed solenoid; A=0,B=0 exhaust (the unpowered, safe position), A=1,B=1 inflate,
// A=0,B=1 hold. Optional pressure sensors (0.5-4.5 V ratiometric, 0..100 kPa) on A0..A5.
// All protocol and safety logic is in rig_core.cpp (plain C++, unit-tested on the host).
//
// Timing (firmware/README.md, "Timing"): the pressure regulator runs at a fixed rate from
// Timer3 (SOFTTWIN_REGULATOR_HZ): each tick starts an interrupt-driven ADC scan of the fitted
// sensors and, when the scan completes, regulates with those samples and drives the valves, so
// nothing the loop does (frames, the on-board controller, telemetry) delays a valve. Frames to
// the host go through a ring buffer that the loop drains into the UART without waiting; a frame
// that does not fit is dropped whole (counted; the host sees the gap in the board's sequence
// numbers). Marker pins for the cycle-exact timing in simavr (firmware/simavr/fw_bridge.c): PL0
// (pin 49) toggles at each loop() pass, PL1 (pin 48) is high while a tick regulates, PL2 (pin 47)
// toggles at each dropped frame.

#include <avr/interrupt.h>
#include <avr/io.h>

#include "critical.h"
#include "rig_core.h"

#ifndef SOFTTWIN_REGULATOR_HZ
#define SOFTTWIN_REGULATOR_HZ 2000
#endif

namespace {

const uint8_t kPinA[rig::kChambers] = {22, 24, 26, 28, 30, 32};  // inflate solenoid
const uint8_t kPinB[rig::kChambers] = {23, 25, 27, 29, 31, 33};  // exhaust-closed solenoid
const uint8_t kPinPump = 8;
const uint8_t kMarkLoop = _BV(0), kMarkTick = _BV(1), kMarkDrop = _BV(2);  // port L

// The bits of chambers with a sensor on A0..A5. build.sh also builds softtwin_rig_sensors.elf
// with -DSOFTTWIN_PRESSURE_FITTED=0x3F for the virtual rig (twin emulate --firmware).
#ifndef SOFTTWIN_PRESSURE_FITTED
#define SOFTTWIN_PRESSURE_FITTED 0x00
#endif

// Timer3 counts at 16 MHz / 8; one tick per this many counts.
const uint16_t kTickCounts = static_cast<uint16_t>(2000000UL / SOFTTWIN_REGULATOR_HZ);
static_assert(2000000UL % SOFTTWIN_REGULATOR_HZ == 0, "a whole number of 0.5 us counts");
static_assert(2000000UL / SOFTTWIN_REGULATOR_HZ >= 400, "at most 5 kHz: the ADC scan fits");

rig::Config make_config() {
  rig::Config c;
  c.chambers_fitted = 0x3F;
  c.pressure_fitted = SOFTTWIN_PRESSURE_FITTED;
  c.angle_limit_cdeg = 7000;
  c.max_pressure_dapa = 6000;
  c.regulate_in_poll = false;  // the Timer3 interrupt regulates
  c.sync_to_sample = true;     // frames and the on-board step on each fresh orientation sample
  c.regulator.tick_us = static_cast<uint16_t>(1000000UL / SOFTTWIN_REGULATOR_HZ);
  return c;
}

// ---- TX: a ring buffer the loop drains without waiting ----------------------------------------
const uint16_t kTxRing = 256;  // three control periods of TELEMETRY + CTRL_STATUS (85 B each)
uint8_t tx_ring[kTxRing];
uint16_t tx_head = 0, tx_len = 0;
uint16_t tx_dropped_frames = 0;  // frames that did not fit (wraps)

void host_write(const uint8_t* data, size_t len, void*) {
  if (len > static_cast<size_t>(kTxRing - tx_len)) {
    ++tx_dropped_frames;  // whole frames only: the host resyncs on the next 0x00
    PINL = kMarkDrop;     // writing 1 to PINx toggles the pin
    return;
  }
  for (size_t i = 0; i < len; ++i) tx_ring[(tx_head + tx_len + i) % kTxRing] = data[i];
  tx_len = static_cast<uint16_t>(tx_len + len);
}

void tx_pump() {
  int room = Serial.availableForWrite();
  while (room-- > 0 && tx_len > 0) {
    Serial.write(tx_ring[tx_head]);  // there is room: it does not wait
    tx_head = static_cast<uint16_t>((tx_head + 1) % kTxRing);
    --tx_len;
  }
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

void apply_valves() {
  rig::Critical guard;
  for (uint8_t i = 0; i < rig::kChambers; ++i) {
    const uint8_t v = core->valve(i);
    if (v != applied[i]) {
      drive_valve(i, v);
      applied[i] = v;
    }
  }
}

// ---- the regulator's tick: an ADC scan, each chamber regulated on its fresh sample ------------
uint8_t fitted_ch[rig::kChambers];  // the fitted sensor channels
uint8_t fitted_n = 0;
uint8_t other_at = 0;               // round robin over them for the chambers at rest
uint8_t scan[rig::kChambers];       // this tick's channels: those the regulator works on + one
uint8_t scan_n = 0;
volatile uint8_t scan_at = 0;
volatile bool scanning = false;
volatile bool in_step = false, result_ready = false;
volatile uint16_t tick_overruns = 0;  // ticks that found the last scan still running (wraps)
const uint8_t kAdcOn = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1);  // clk/64: 52 us each

void start_conversion(uint8_t channel) {
  ADMUX = static_cast<uint8_t>(_BV(REFS0) | (channel & 7));  // AVCC reference, A0..A7
  ADCSRB &= static_cast<uint8_t>(~_BV(MUX5));
  ADCSRA = kAdcOn | _BV(ADSC);  // ADIF not written: the interrupt clears it
}

int32_t counts_to_dapa(uint16_t counts) {
  // 0.5 V -> 0 kPa, 4.5 V -> 100 kPa; 1 count = 4.88 mV = 122 Pa. The ADC truncates, so a
  // reading of n counts means a voltage in [n, n + 1) counts: its middle is n + 0.5, and 0.5 V
  // is 102.4 counts; rounded to the nearest 10 Pa: (n + 0.5 - 102.4) * 10000 / 819.2
  // = (10 n - 1019) * 10000 / 8192: a shift, not a 32-bit division
  const int32_t num = (static_cast<int32_t>(counts) * 10 - 1019) * 10000L;
  return num >= 0 ? (num + 4096) >> 13 : -((-num + 4096) >> 13);
}

}  // namespace

ISR(TIMER3_COMPA_vect) {
  if (core == nullptr) return;
  if (scanning) {
    ++tick_overruns;
    return;
  }
  // the chambers the regulator works on, each tick; of the others one per tick (for the
  // pressure limit and telemetry): a tick with two active chambers then fits 500 us
  scan_n = 0;
  for (uint8_t k = 0; k < fitted_n; ++k) {
    if (core->regulating(fitted_ch[k])) scan[scan_n++] = fitted_ch[k];
  }
  for (uint8_t j = 0; j < fitted_n; ++j) {
    const uint8_t ch = fitted_ch[(other_at + j) % fitted_n];
    if (!core->regulating(ch)) {
      scan[scan_n++] = ch;
      other_at = static_cast<uint8_t>((other_at + j + 1) % fitted_n);
      break;
    }
  }
  scanning = true;
  if (scan_n == 0) {  // no sensors: nothing to regulate, but SET_VALVES and trips apply
    sei();
    PORTL |= kMarkTick;
    core->tick(micros());
    apply_valves();
    PORTL &= static_cast<uint8_t>(~kMarkTick);
    cli();
    scanning = false;
    return;
  }
  scan_at = 0;
  start_conversion(scan[0]);
}

// Each chamber is regulated on its own sample while the next channel converts, with interrupts
// on (the UARTs' receive interrupts must not wait for the regulator's divisions: a byte every
// 87 us at 115200 baud, two in the receiver). A conversion that ends meanwhile re-enters here
// only to say so; the running step then takes it. The loop cannot run in between, so Core is
// not shared with it.
ISR(ADC_vect) {
  if (in_step) {
    result_ready = true;
    return;
  }
  in_step = true;
  do {
    result_ready = false;
    const uint8_t k = scan_at;
    const uint8_t ch = scan[k];
    const uint16_t counts = ADC;
    const bool more = k + 1 < scan_n;
    if (more) {
      scan_at = static_cast<uint8_t>(k + 1);
      start_conversion(scan[k + 1]);
    }
    sei();
    PORTL |= kMarkTick;
    core->set_pressure_dapa(ch, counts_to_dapa(counts));
    core->tick_chamber(ch, micros());
    apply_valves();
    if (!more) PORTL &= static_cast<uint8_t>(~kMarkTick);
    cli();
    if (!more) {
      scanning = false;
      break;
    }
  } while (result_ready);
  in_step = false;
}

void setup() {
  for (uint8_t i = 0; i < rig::kChambers; ++i) {
    pinMode(kPinA[i], OUTPUT);
    pinMode(kPinB[i], OUTPUT);
    drive_valve(i, rig::kExhaust);  // safe state before anything else
    applied[i] = rig::kExhaust;
  }
  pinMode(kPinPump, OUTPUT);
  digitalWrite(kPinPump, HIGH);
  DDRL |= kMarkLoop | kMarkTick | kMarkDrop;
  Serial.begin(115200);
  Serial1.begin(38400);
  const rig::Config cfg = make_config();
  for (uint8_t i = 0; i < rig::kChambers; ++i) {
    if ((cfg.pressure_fitted >> i) & 1) fitted_ch[fitted_n++] = i;
  }
  static rig::Core instance(cfg, micros(), host_write, nullptr);
  instance.set_clock(clock_us);
  core = &instance;
  // Timer3: CTC on OCR3A, clk/8, one interrupt per regulator tick
  TCCR3A = 0;
  TCCR3B = _BV(WGM32) | _BV(CS31);
  OCR3A = kTickCounts - 1;
  TCNT3 = 0;
  TIMSK3 = _BV(OCIE3A);
}

void loop() {
  PINL = kMarkLoop;
  while (Serial.available() > 0) core->on_host_byte(static_cast<uint8_t>(Serial.read()), micros());
  while (Serial1.available() > 0) {
    core->on_sensor_byte(static_cast<uint8_t>(Serial1.read()), micros());
  }
  core->poll(micros());
  apply_valves();  // a trip or SET_VALVES at once, not at the next tick
  tx_pump();
}
