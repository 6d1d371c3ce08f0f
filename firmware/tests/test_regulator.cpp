// Host unit test of the predictive pressure regulator (regulator.cpp) on a simulated chamber:
// a valve with a dead time, an ISO-6358-like fill (choked, then subsonic) and a linear vent that
// differ from the board's linearised model, a volume that breathes, a 10 Pa sensor sampled at
// the loop's rate, a true dead time 1 ms off the configured one. A 20 kPa step must settle
// within the band (+ the breathing's drift) by 0.2 s and stay there without a limit cycle (the
// band regulator it replaced switches ~180 times in 0.8 s); a still chamber must be held
// within the pulse grain (no bias beyond one tick of flow), with at most one top-up.
#include <cmath>
#include <cstdio>

#include "regulator.h"

namespace {

int reg_failures = 0;

void check(bool ok, const char* what) {
  if (!ok) {
    ++reg_failures;
    std::fprintf(stderr, "FAIL regulator: %s\n", what);
  }
}

struct Result {
  double late_min, late_max;  // pressure after 0.2 s [Pa]
  int late_switches;          // valve switches after 0.2 s (0.8 s)
};

// The chamber: gauge pressure p [Pa]; inflation from a 40 kPa supply with a flow that is
// constant (choked) below 15 kPa and falls as sqrt of the remaining gap above it, exhaust
// dp/dt = -p / 7 ms; the volume breathes by +-1 % at 3 Hz (the body bending).
double chamber_rate(int state, double p, double t, double breathing) {
  const double supply = 40e3;
  double r = 0.0;
  if (state == 1) {
    const double gap = supply - p;
    r = gap <= 0 ? 0.0 : (p < 15e3 ? 4.5e6 : 4.5e6 * std::sqrt(gap / 25e3));
  } else if (state == 3) {
    r = -p / 7e-3;
  }
  const double w = 2 * M_PI * 3.0;
  const double dv_rel = breathing * w * std::cos(w * t);  // (dV/dt) / V
  return r - 1.2 * (p + 101325.0) * dv_rel;          // polytropic n = 1.2
}

// predictive: the regulator under test; else the band regulator it replaced
Result run(bool predictive, double sample_s, double true_dead_s, double breathing = 0.01) {
  rig::RegulatorConfig cfg;  // defaults: 5 ms dead time, fill 5 ms, vent 6 ms, 40 kPa
  cfg.tick_us = static_cast<uint16_t>(std::lround(sample_s * 1e6));  // its shortest pulse
  rig::ValveHistory h{3, 3, 0u - cfg.dead_time_us};
  const int32_t sp = 2000, band = 200;  // 20 kPa, +-2 kPa [10 Pa]
  const double dt = 1e-5;
  double p = 0.0, next_sample = 0.0;
  uint8_t command = 3;
  // commands travel through the true dead time: a queue of (landing time, state)
  double land_t[64];
  uint8_t land_s[64];
  int n_land = 0;
  int valve = 3;
  Result res{1e9, -1e9, 0};
  uint8_t last = command;
  for (double t = 0.0; t < 1.0; t += dt) {
    if (t >= next_sample) {
      next_sample += sample_s;
      const uint32_t now = static_cast<uint32_t>(std::lround(t * 1e6));
      const int32_t meas = static_cast<int32_t>(std::lround(p / 10.0));
      uint8_t want;
      if (predictive) {
        want = rig::regulate_chamber(cfg, &h, command, sp, meas, band, now);
      } else {
        want = meas < sp - band ? 1 : meas > sp + band ? 3 : 2;
      }
      if (want != command && n_land < 64) {
        land_t[n_land] = t + true_dead_s;
        land_s[n_land++] = want;
      }
      command = want;
      if (t >= 0.2 && command != last) ++res.late_switches;
      last = command;
    }
    while (n_land > 0 && land_t[0] <= t) {
      valve = land_s[0];
      for (int i = 1; i < n_land; ++i) {
        land_t[i - 1] = land_t[i];
        land_s[i - 1] = land_s[i];
      }
      --n_land;
    }
    p += dt * chamber_rate(valve, p, t, breathing);
    if (t >= 0.2) {
      res.late_min = p < res.late_min ? p : res.late_min;
      res.late_max = p > res.late_max ? p : res.late_max;
    }
  }
  return res;
}

}  // namespace

int test_regulator() {
  rig::RegulatorConfig c;
  // closed form of the model: (4000 - 1000) * 5000 / (5000 + 2500) = 2000; vent -1200*3000/7500
  check(rig::valve_delta_dapa(c, 1, 1000, 5000) == 2000, "inflate delta");
  check(rig::valve_delta_dapa(c, 3, 1200, 3000) == -480, "exhaust delta");
  check(rig::valve_delta_dapa(c, 2, 1200, 3000) == 0, "hold delta");
  check(rig::valve_delta_dapa(c, 1, 4100, 3000) == 0, "no inflow above the supply");
  // a close sent 2 ms after an open (prev hold) lands after 2 ms of flow: 4000*2000/6000
  rig::ValveHistory h{1, 2, 1000000u};
  check(rig::predict_dapa(c, h, 1, 0, 1002000u) == 1333, "prediction through the dead time");
  const double samples[] = {1e-3, 2e-4};
  const double deads[] = {5e-3, 4e-3, 6e-3};  // the configured dead time, 1 ms less, 1 ms more
  for (double s : samples) {
    for (double d : deads) {
      const Result r = run(true, s, d);
      const Result still = run(true, s, d, 0.0);
      std::printf("regulator sample %.1f ms dead %.0f ms: after 0.2 s %.2f..%.2f kPa, %d"
                  " switches; still chamber %.2f..%.2f kPa, %d switches\n", s * 1e3, d * 1e3,
                  r.late_min / 1e3, r.late_max / 1e3, r.late_switches, still.late_min / 1e3,
                  still.late_max / 1e3, still.late_switches);
      // the band (2 kPa) plus what the breathing volume moves a sealed chamber during one dead
      // time and sample: 1.2 x 141 kPa x 0.01 x 2 pi 3 Hz = 32 kPa/s over 7 ms = 0.22 kPa;
      // a dead time 1 ms off the configured one lets a close decided while the flow is seen
      // land up to 1 ms of flow late or early: 1 kPa more is allowed then
      const double tol = d == 5e-3 ? 2.25e3 : 3.25e3;
      check(r.late_min >= 20e3 - tol && r.late_max <= 20e3 + tol, "settles within the band");
      // trimming follows the breathing (3 Hz, +-1.5 kPa sealed): at most ~8 pulses per breath
      // (the 0.2 ms tick: 40 switches); whether it cycles is the still chamber's check below
      check(r.late_switches <= 48, "breathing chamber: at most 48 switches in 0.8 s");
      // a still chamber: held once, no switch after 0.2 s, within half the flow of one tick
      // (the shortest pulse that still improves) plus the model's error on it (~50 %)
      const double grain = 4.5e6 * s;  // the fill's rate at 20 kPa x one tick [Pa]
      check(still.late_switches <= 2, "still chamber: at most one top-up after 0.2 s");
      check(still.late_min >= 20e3 - 0.75 * grain - 300 && still.late_max <= 20e3 + 0.75 * grain + 300,
            "still chamber: held within the pulse grain");
    }
  }
  const Result band = run(false, 1e-3, 5e-3);
  std::printf("band regulator: after 0.2 s %.2f..%.2f kPa, %d switches\n", band.late_min / 1e3,
              band.late_max / 1e3, band.late_switches);
  check(band.late_switches > 40 && band.late_max - band.late_min > 8e3, "band limit-cycles");
  return reg_failures;
}
