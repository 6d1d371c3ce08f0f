// Predictive on-off pressure regulator of one chamber (firmware/README.md, "Pressure
// regulator"): integer arithmetic only, mirrored line for line by twin/rig/board/regulator.py.
//
// A valve command takes effect dead_time_us later. While a valve is commanded open the board
// predicts the pressure at the instant a close sent now would land, from the measured pressure
// and a linearised valve model (inflation: dp/dt = (supply - p) / fill_time, exhaust: dp/dt =
// -p / vent_time, integrated over the horizon with x / (1 + x / 2), x = dt / tau), through the
// switch still in flight; it closes when the prediction reaches the setpoint. A closed valve
// reopens once its close has landed and the pressure is more than trim_dapa off the setpoint,
// in a direction whose shortest pulse (one tick of flow) brings it closer (no cycle).
#pragma once
#include <stdint.h>

namespace rig {

// Board configuration of the regulator (make_config in the sketch; not sent in CAPS).
struct RegulatorConfig {
  uint16_t dead_time_us = 5000;  // valve dead time, command to flow [us]
  uint32_t fill_time_us = 5000;  // linearised inflation time constant [us], 1..1e7
  uint32_t vent_time_us = 6000;  // linearised exhaust time constant [us], 1..1e7
  int16_t supply_dapa = 4000;    // supply gauge pressure [10 Pa]
  uint16_t tick_us = 1000;       // the regulator's period: its shortest pulse [us], 1..65535
  int16_t trim_dapa = 25;        // a held chamber is topped up beyond this error [10 Pa]
};

// What one chamber's valve did: the state in force before the last switch and its time.
struct ValveHistory {
  uint8_t seen;       // the command the regulator last saw (a change elsewhere is noted)
  uint8_t before;     // the state in force until the last switch lands
  uint32_t t_switch;  // micros() of the last switch
};

// Pressure change [10 Pa] over dt_us with the valve in ``state`` from pressure p [10 Pa].
int32_t valve_delta_dapa(const RegulatorConfig& c, uint8_t state, int32_t p, uint32_t dt_us);

// The predicted pressure [10 Pa] when a command sent at now would land (now + dead time).
int32_t predict_dapa(const RegulatorConfig& c, const ValveHistory& h, uint8_t command, int32_t p,
                     uint32_t now);

// The valve state for setpoint sp > 0 [10 Pa], measured pressure p [10 Pa], band [10 Pa];
// updates h when the state changes.
uint8_t regulate_chamber(const RegulatorConfig& c, ValveHistory* h, uint8_t command, int32_t sp,
                         int32_t p, int32_t band, uint32_t now);

// Whether the shortest pulse (one tick of flow) in ``state`` brings p closer to sp [10 Pa].
bool improves(const RegulatorConfig& c, uint8_t state, int32_t p, int32_t sp);

// Record a switch to ``state`` at now (also for switches made outside the regulator).
void note_switch(const RegulatorConfig& c, ValveHistory* h, uint8_t state, uint32_t now);

}  // namespace rig
