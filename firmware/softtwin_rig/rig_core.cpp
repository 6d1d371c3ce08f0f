#include "rig_core.h"

#include <string.h>

#include "cobs.h"
#include "critical.h"
#include "crc16.h"

namespace rig {
namespace {

uint32_t elapsed(uint32_t now, uint32_t then) { return now - then; }
bool due(uint32_t now, uint32_t at) { return static_cast<uint32_t>(now - at) < 0x80000000UL; }

void put16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
void put32(uint8_t* p, uint32_t v) {
  put16(p, static_cast<uint16_t>(v));
  put16(p + 2, static_cast<uint16_t>(v >> 16));
}
// int is 16 bits on AVR: shift as unsigned.
uint16_t get16(const uint8_t* p) {
  return static_cast<uint16_t>(p[0] | (static_cast<uint16_t>(p[1]) << 8));
}

bool is_digit(char c) { return c >= '0' && c <= '9'; }
int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

// "-12.3" -> -1230: at most 3 integer and 2 fraction digits.
bool parse_fixed2(const char* s, size_t len, int32_t* out) {
  size_t i = 0;
  bool neg = false;
  if (i < len && s[i] == '-') {
    neg = true;
    ++i;
  }
  int32_t whole = 0;
  size_t nw = 0;
  while (i < len && is_digit(s[i])) {
    whole = whole * 10 + (s[i] - '0');
    ++i;
    ++nw;
  }
  if (nw < 1 || nw > 3) return false;
  int32_t frac = 0;
  if (i < len) {
    if (s[i] != '.') return false;
    ++i;
    size_t nf = 0;
    while (i < len && is_digit(s[i])) {
      frac = frac * 10 + (s[i] - '0');
      ++i;
      ++nf;
    }
    if (nf < 1 || nf > 2 || i != len) return false;
    if (nf == 1) frac *= 10;
  }
  int32_t v = whole * 100 + frac;
  *out = neg ? -v : v;
  return true;
}

}  // namespace

bool parse_sensor_line(const char* line, size_t len, int16_t* angle_cdeg, int16_t* dir_cdeg) {
  if (len < 4 || line[len - 3] != '*') return false;
  size_t body_len = len - 3;
  int hi = hex_value(line[len - 2]);
  int lo = hex_value(line[len - 1]);
  if (hi < 0 || lo < 0) return false;
  uint8_t x = 0;
  for (size_t i = 0; i < body_len; ++i) x ^= static_cast<uint8_t>(line[i]);
  if (x != ((hi << 4) | lo)) return false;
  if (body_len < 4 || memcmp(line, "ORI,", 4) != 0) return false;
  const char* a = line + 4;
  const char* end = line + body_len;
  const char* comma = a;
  while (comma < end && *comma != ',') ++comma;
  if (comma == end) return false;
  const char* d = comma + 1;
  for (const char* p = d; p < end; ++p) {
    if (*p == ',') return false;
  }
  int32_t angle = 0;
  int32_t dir = 0;
  if (!parse_fixed2(a, static_cast<size_t>(comma - a), &angle)) return false;
  if (!parse_fixed2(d, static_cast<size_t>(end - d), &dir)) return false;
  if (angle < 0 || angle > 18000 || dir < -18000 || dir > 18000) return false;
  if (dir == 18000) dir = -18000;
  *angle_cdeg = static_cast<int16_t>(angle);
  *dir_cdeg = static_cast<int16_t>(dir);
  return true;
}

Core::Core(const Config& cfg, uint32_t now_us, WriteFn write, void* ctx)
    : cfg_(cfg),
      write_(write),
      ctx_(ctx),
      valves_since_us_(now_us),
      last_sample_us_(now_us),
      last_cmd_us_(now_us),
      next_tx_us_(now_us + cfg.telemetry_period_us) {
  for (uint8_t i = 0; i < kChambers; ++i) {
    valves_[i] = kExhaust;
    noted_[i] = kExhaust;
    setpoints_[i] = 0;
    pressures_[i] = 0;
    history_[i].seen = history_[i].before = kExhaust;
    history_[i].t_switch = now_us - cfg.regulator.dead_time_us;  // landed: nothing in flight
  }
  memset(image_, 0, sizeof(image_));
  memset(&ctrl_, 0, sizeof(ctrl_));
}

// ---- inputs ------------------------------------------------------------------------------------
void Core::on_host_byte(uint8_t b, uint32_t now_us) {
  if (b == 0) {
    end_frame(now_us);
    return;
  }
  if (rx_overflow_) return;
  if (rx_len_ + 1 > kMaxEncoded) {
    rx_overflow_ = true;
    rx_len_ = 0;
    return;
  }
  rx_buf_[rx_len_++] = b;
}

void Core::end_frame(uint32_t now) {
  if (rx_overflow_) {
    rx_overflow_ = false;
    bump_bad();
    return;
  }
  if (rx_len_ == 0) return;
  uint8_t payload[kMaxEncoded];
  int n = cobs_decode(rx_buf_, rx_len_, payload, sizeof(payload));
  rx_len_ = 0;
  if (n < 0) {
    bump_bad();
    return;
  }
  if (n < 5) {
    bump_bad();
    return;
  }
  size_t head = static_cast<size_t>(n) - 2;
  if (crc16_ccitt_false(payload, head) != get16(payload + head)) {
    bump_bad();
    return;
  }
  handle(payload[0], get16(payload + 1), payload + 3, head - 3, now);
  note_valves(now);
}

void Core::on_sensor_byte(uint8_t b, uint32_t now_us) {
  char ch = static_cast<char>(b);
  if (ch == '$') {
    if (in_line_) bad_line();
    in_line_ = true;
    line_len_ = 0;
  } else if (ch == '\n') {
    if (in_line_) {
      int16_t angle = 0;
      int16_t dir = 0;
      in_line_ = false;
      if (!parse_sensor_line(line_, line_len_, &angle, &dir)) {
        bad_line();
      } else {
        angle_cdeg_ = angle;
        direction_cdeg_ = dir;
        have_sample_ = true;
        last_sample_us_ = now_us;
        ++sample_count_;
      }
    }
  } else if (ch == '\r') {
    // ignored
  } else if (in_line_) {
    line_[line_len_++] = ch;
    if (line_len_ > kSensorLineMax) {
      in_line_ = false;
      bad_line();
    }
  }
}

void Core::set_pressure_dapa(uint8_t chamber, int32_t value) {
  if (value > 32767) value = 32767;
  if (value < -32767) value = -32767;
  pressures_[chamber] = static_cast<int16_t>(value);
}

void Core::poll(uint32_t now) {
  if (state_ == kArmed) {
    if (!link_ok(now)) {
      trip(kFaultSensorLink, now);
    } else if (elapsed(now, last_cmd_us_) > static_cast<uint32_t>(cfg_.watchdog_ms) * 1000UL) {
      trip(kFaultWatchdog, now);
    } else if (angle_cdeg_ > cfg_.angle_limit_cdeg) {
      trip(kFaultAngleLimit, now);
    } else if (pressure_over()) {
      trip(kFaultPressureLimit, now);
    } else if (mode_ != 0 && cfg_.regulate_in_poll) {
      regulate(now);
    }
  }
  note_valves(now);
  const bool sample = cfg_.sync_to_sample && have_sample_ && sample_count_ != synced_count_;
  if (sample || due(now, next_tx_us_)) {
    synced_count_ = sample_count_;
    if (mode_ == 2 && state_ == kArmed) control_step(now);
    send_telemetry(now);
    if (mode_ == 2) send_ctrl_status();
    if (sample) {  // the periodic frame waits for samples to stop
      next_tx_us_ = now + cfg_.telemetry_period_us + cfg_.telemetry_period_us / 2;
    } else {
      next_tx_us_ += cfg_.telemetry_period_us;
      if (due(now, next_tx_us_)) next_tx_us_ = now + cfg_.telemetry_period_us;
    }
  }
}

void Core::tick(uint32_t now) {
  for (uint8_t i = 0; i < kChambers; ++i) tick_chamber(i, now);
}

void Core::tick_chamber(uint8_t i, uint32_t now) {
  // called from the tick's interrupt, which the loop's Core calls cannot cut into
  if (state_ != kArmed || mode_ == 0) return;
  if (pressure_over()) {  // exhaust at once; the latch and its telemetry: the next poll()
    for (uint8_t k = 0; k < kChambers; ++k) valves_[k] = kExhaust;
    return;
  }
  regulate_one(i, now);
}

// ---- internals ---------------------------------------------------------------------------------
bool Core::link_ok(uint32_t now) const {
  return have_sample_ &&
         elapsed(now, last_sample_us_) <= static_cast<uint32_t>(cfg_.link_timeout_ms) * 1000UL;
}

bool Core::pressure_over() const {
  Critical guard;  // int16 samples the timer interrupt writes
  for (uint8_t i = 0; i < kChambers; ++i) {
    if (has_sensor(i) && pressures_[i] > cfg_.max_pressure_dapa) return true;
  }
  return false;
}

void Core::exhaust_all() {
  Critical guard;  // valves and mode together: the interrupt must not regulate in between
  for (uint8_t i = 0; i < kChambers; ++i) valves_[i] = kExhaust;
  mode_ = 0;
}

void Core::trip(uint16_t fault, uint32_t now) {
  exhaust_all();
  state_ = kFaulted;
  faults_ |= fault;
  send_telemetry(now);
}

void Core::regulate(uint32_t now) {
  for (uint8_t i = 0; i < kChambers; ++i) regulate_one(i, now);
}

void Core::regulate_one(uint8_t i, uint32_t now) {
  const int32_t sp = setpoints_[i];
  const int32_t p = pressures_[i];
  if (!(fitted(i) && has_sensor(i)) || sp <= 0) {
    ValveHistory* h = &history_[i];
    if (valves_[i] != h->seen) note_switch(cfg_.regulator, h, valves_[i], now);
    if (h->seen != kExhaust) note_switch(cfg_.regulator, h, kExhaust, now);
    valves_[i] = kExhaust;
  } else {
    valves_[i] = regulate_chamber(cfg_.regulator, &history_[i], valves_[i], sp, p,
                                  cfg_.pressure_band_dapa, now);
  }
}

void Core::send(uint8_t type, const uint8_t* body, size_t len) {
  uint8_t payload[kMaxPayload];
  uint8_t out[kMaxEncoded + 2];
  payload[0] = type;
  put16(payload + 1, tx_seq_);
  memcpy(payload + 3, body, len);
  const size_t head = 3 + len;
  put16(payload + head, crc16_ccitt_false(payload, head));
  out[0] = 0;
  size_t n = cobs_encode(payload, head + 2, out + 1, kMaxEncoded);
  out[n + 1] = 0;
  write_(out, n + 2, ctx_);
  ++tx_seq_;
}

void Core::error(uint8_t code, uint8_t type, uint16_t seq) {
  uint8_t body[4] = {code, type, 0, 0};
  put16(body + 2, seq);
  send(kError, body, sizeof(body));
}

void Core::ack(uint8_t type, uint16_t seq) {
  uint8_t body[3] = {type, 0, 0};
  put16(body + 1, seq);
  send(kAck, body, sizeof(body));
}

void Core::send_caps() {
  uint8_t b[23] = {cfg_.protocol_version, cfg_.fw_major,      cfg_.fw_minor,     cfg_.fw_patch,
                   kChambers,             cfg_.chambers_fitted, cfg_.pressure_fitted};
  put16(b + 7, cfg_.telemetry_period_us);
  put16(b + 9, cfg_.watchdog_ms);
  put16(b + 11, cfg_.link_timeout_ms);
  put16(b + 13, static_cast<uint16_t>(cfg_.angle_limit_cdeg));
  put16(b + 15, static_cast<uint16_t>(cfg_.max_pressure_dapa));
  put16(b + 17, static_cast<uint16_t>(cfg_.pressure_band_dapa));
  b[19] = kCapSmc | kCapPid | kCapSmcOptions | kCapTrack | kCapRefStep;
  b[20] = kCtrlImageMax;
  b[21] = ST_MAX_ORDER;
  b[22] = ST_MAX_DELAY;
  send(kCaps, b, cfg_.protocol_version >= 2 ? 23 : 19);
}

void Core::note_valves(uint32_t now) {
  // v3: stamp a change of the applied valve states with this clock (the tick's interrupt may
  // change them too: compared and copied together)
  Critical guard;
  bool changed = false;
  for (uint8_t i = 0; i < kChambers; ++i) {
    if (valves_[i] != noted_[i]) changed = true;
    noted_[i] = valves_[i];
  }
  if (changed) {
    valves_since_us_ = now;
    ++valve_changes_;
  }
}

void Core::send_telemetry(uint32_t now) {
  note_valves(now);  // a trip's exhaust, the on-board controller's step
  uint8_t b[44];
  uint16_t age = kAgeNone;
  if (have_sample_) {
    uint32_t ms = elapsed(now, last_sample_us_) / 1000UL;
    age = ms > 0xFFFE ? 0xFFFE : static_cast<uint16_t>(ms);
  }
  put32(b, now);
  b[4] = state_;
  put16(b + 5, static_cast<uint16_t>(faults_ | (link_ok(now) ? 0u : static_cast<unsigned>(kFaultSensorLink))));
  put16(b + 7, static_cast<uint16_t>(angle_cdeg_));
  put16(b + 9, static_cast<uint16_t>(direction_cdeg_));
  put16(b + 11, age);
  put16(b + 13, sample_count_);
  {
    Critical guard;
    for (uint8_t i = 0; i < kChambers; ++i) {
      b[15 + i] = valves_[i];
      put16(b + 21 + 2 * i,
            static_cast<uint16_t>(has_sensor(i) ? pressures_[i] : kPressureAbsent));
    }
  }
  put16(b + 33, last_host_seq_);
  put16(b + 35, rx_bad_frames_);
  put16(b + 37, sensor_bad_lines_);
  put32(b + 39, valves_since_us_);  // v3: when the valve states above last changed
  b[43] = valve_changes_;
  send(kTelemetry, b, cfg_.protocol_version >= 3 ? 44 : 39);
}

void Core::handle(uint8_t type, uint16_t seq, const uint8_t* body, size_t len, uint32_t now) {
  last_host_seq_ = seq;
  if (cfg_.protocol_version >= 2 && type >= kCtrlParams && type <= kCtrlRef) {
    if (handle_ctrl(type, seq, body, len, now)) last_cmd_us_ = now;
    return;
  }
  size_t want;
  switch (type) {
    case kHello: want = 1; break;
    case kPing: want = 4; break;
    case kArm: case kDisarm: case kExhaustAll: want = 0; break;
    case kSetValves: want = kChambers; break;
    case kSetPressures: want = 2 * kChambers; break;
    default: error(kErrUnknownType, type, seq); return;
  }
  if (len != want) {
    error(kErrBadLength, type, seq);
    return;
  }
  switch (type) {
    case kHello:
      send_caps();
      break;
    case kPing:
      send(kPong, body, 4);
      break;
    case kArm:
      if (!link_ok(now)) {
        error(kErrSensorLinkDown, type, seq);
        return;
      }
      if (angle_cdeg_ > cfg_.angle_limit_cdeg || pressure_over()) {
        error(kErrLimitActive, type, seq);
        return;
      }
      exhaust_all();
      state_ = kArmed;
      faults_ = 0;
      ack(type, seq);
      break;
    case kDisarm:
      exhaust_all();
      state_ = kDisarmed;
      ack(type, seq);
      break;
    case kExhaustAll:
      exhaust_all();
      ack(type, seq);
      break;
    case kSetValves:
      for (uint8_t i = 0; i < kChambers; ++i) {
        if (body[i] < kInflate || body[i] > kExhaust) {
          error(kErrBadValue, type, seq);
          return;
        }
      }
      if (state_ != kArmed) {
        error(not_armed_code(), type, seq);
        return;
      }
      {
        Critical guard;
        mode_ = 0;
        for (uint8_t i = 0; i < kChambers; ++i) valves_[i] = fitted(i) ? body[i] : static_cast<uint8_t>(kExhaust);
      }
      break;
    case kSetPressures: {
      int16_t sp[kChambers];
      bool missing = cfg_.pressure_fitted == 0;
      for (uint8_t i = 0; i < kChambers; ++i) {
        sp[i] = static_cast<int16_t>(get16(body + 2 * i));
        if (sp[i] < 0 || sp[i] > cfg_.max_pressure_dapa) {
          error(kErrSetpointRange, type, seq);
          return;
        }
        if (sp[i] != 0 && !has_sensor(i)) missing = true;
      }
      if (missing) {
        error(kErrNoPressureSensor, type, seq);
        return;
      }
      if (state_ != kArmed) {
        error(not_armed_code(), type, seq);
        return;
      }
      {
        Critical guard;
        mode_ = 1;
        for (uint8_t i = 0; i < kChambers; ++i) setpoints_[i] = sp[i];
      }
      if (cfg_.regulate_in_poll) regulate(now);
      break;
    }
    default:
      break;
  }
  last_cmd_us_ = now;
}

}  // namespace rig
