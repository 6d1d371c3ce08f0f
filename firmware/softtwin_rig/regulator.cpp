// Predictive on-off pressure regulator (regulator.h; derivation in firmware/README.md).
#include "regulator.h"

namespace rig {
namespace {

const uint8_t kInflateV = 1, kHoldV = 2, kExhaustV = 3;  // as rig::Valve (rig_core.h)
const int32_t kDiffMax = 30000;  // [10 Pa]: keeps diff * dt (dt < 65536 us) inside int32

uint32_t since(uint32_t now, uint32_t then) { return now - then; }


bool pending(const RegulatorConfig& c, const ValveHistory& h, uint32_t now) {
  return since(now, h.t_switch) < c.dead_time_us;
}

}  // namespace

int32_t valve_delta_dapa(const RegulatorConfig& c, uint8_t state, int32_t p, uint32_t dt_us) {
  if (dt_us == 0 || state == kHoldV) return 0;
  const int32_t dt = static_cast<int32_t>(dt_us > 65535u ? 65535u : dt_us);
  int32_t diff = state == kInflateV ? c.supply_dapa - p : p;  // the gap the flow closes
  if (diff <= 0) return 0;
  if (diff > kDiffMax) diff = kDiffMax;
  const int32_t tau = static_cast<int32_t>(state == kInflateV ? c.fill_time_us : c.vent_time_us);
  // exponential approach over dt: diff (1 - exp(-x)) ~ diff x / (1 + x / 2), x = dt / tau
  const int32_t step = diff * dt / (tau + dt / 2);
  return state == kInflateV ? step : -step;
}

int32_t predict_dapa(const RegulatorConfig& c, const ValveHistory& h, uint8_t command, int32_t p,
                     uint32_t now) {
  const uint32_t e = since(now, h.t_switch);
  const uint32_t left = e < c.dead_time_us ? c.dead_time_us - e : 0;  // until the switch lands
  const int32_t p1 = p + valve_delta_dapa(c, h.before, p, left);
  return p1 + valve_delta_dapa(c, command, p1, c.dead_time_us - left);
}

bool improves(const RegulatorConfig& c, uint8_t state, int32_t p, int32_t sp) {
  const int32_t err = sp > p ? sp - p : p - sp;
  int32_t step = valve_delta_dapa(c, state, p, c.tick_us);
  if (step < 0) step = -step;
  return step < 2 * err;  // the pulse lands closer than it started: trimming cannot cycle
}

void note_switch(const RegulatorConfig& c, ValveHistory* h, uint8_t state, uint32_t now) {
  // the state in force now: the previous one while the last switch is still in flight
  h->before = pending(c, *h, now) ? h->before : h->seen;
  h->seen = state;
  h->t_switch = now;
}

uint8_t regulate_chamber(const RegulatorConfig& c, ValveHistory* h, uint8_t command, int32_t sp,
                         int32_t p, int32_t band, uint32_t now) {
  if (command != h->seen) note_switch(c, h, command, now);  // switched elsewhere (SET_VALVES)
  const bool landed = !pending(c, *h, now);
  uint8_t want = command;
  if (command == kInflateV) {
    // close when the flow reaches the setpoint by the time a close sent now lands; reverse
    // at once when the (landed) flow has already left the band on the other side
    if (predict_dapa(c, *h, command, p, now) >= sp) {
      want = landed && p > sp + band ? kExhaustV : kHoldV;
    }
  } else if (command == kExhaustV) {
    if (predict_dapa(c, *h, command, p, now) <= sp) {
      want = landed && p < sp - band ? kInflateV : kHoldV;
    }
  } else if (landed) {  // sealed: reopen once the close has landed (a switch in flight is
    // never chained) when the shortest pulse helps: at once outside the band, and within it
    // beyond the trim once the chamber has been quiet for another dead time (a close that
    // lands later than configured must show before a top-up is decided on it)
    const bool quiet = since(now, h->t_switch) >= 2u * c.dead_time_us;
    const int32_t reach = quiet ? c.trim_dapa : band;
    if (p < sp - reach && improves(c, kInflateV, p, sp)) {
      want = kInflateV;
    } else if (p > sp + reach && improves(c, kExhaustV, p, sp)) {
      want = kExhaustV;
    }
  }
  if (want != command) note_switch(c, h, want, now);
  return want;
}

}  // namespace rig
