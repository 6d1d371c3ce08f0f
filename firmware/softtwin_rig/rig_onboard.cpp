// Protocol v2: the controller on the board (docs/rig-protocol.md sec. 8). The host uploads a
// parameter image (CTRL_PARAMS), starts the controller (CTRL_START) and keeps sending the
// reference (CTRL_REF), which feeds the watchdog; every telemetry period the board computes the
// command from the newest orientation sample, turns it into chamber pressure setpoints for the
// regulator and reports it in CTRL_STATUS. Watchdog, limits and sensor-link loss stay in force.
#include <math.h>
#include <string.h>

#include "crc16.h"
#include "rig_core.h"
#include "critical.h"

namespace rig {
namespace {

const float kCdegToRad = 3.14159265358979f / 18000.0f;
const float kChamberSpacingRad = 3.14159265358979f / 3.0f;
const float kPi = 3.14159265358979f;

uint16_t get16(const uint8_t* p) {
  return static_cast<uint16_t>(p[0] | (static_cast<uint16_t>(p[1]) << 8));
}
uint32_t get32(const uint8_t* p) {
  return get16(p) | (static_cast<uint32_t>(get16(p + 2)) << 16);
}
float getf(const uint8_t* p) {
  float v;
  memcpy(&v, p, 4);  // little-endian IEEE-754 on the AVR and on x86 alike
  return v;
}
void putf(uint8_t* p, float v) { memcpy(p, &v, 4); }
void put16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
void put32(uint8_t* p, uint32_t v) {
  put16(p, static_cast<uint16_t>(v));
  put16(p + 2, static_cast<uint16_t>(v >> 16));
}
bool is_finite(float x) { return x == x && x - x == 0.0f; }

}  // namespace

float Core::signed_angle_rad() const {
  // Measurement.signed_angle_rad: angle * cos(direction - away), away = 60 deg * chamber + 180
  const float away = static_cast<float>(ctrl_chamber_) * kChamberSpacingRad + kPi;
  return static_cast<float>(angle_cdeg_) * kCdegToRad *
         cosf(static_cast<float>(direction_cdeg_) * kCdegToRad - away);
}

float Core::signed_pressure_pa() const {
  Critical guard;
  float p = static_cast<float>(pressures_[ctrl_chamber_]) * 10.0f;
  if (ctrl_flags_ & kCtrlOpposite) {
    p -= static_cast<float>(pressures_[(ctrl_chamber_ + kChambers / 2) % kChambers]) * 10.0f;
  }
  return p;
}

bool Core::handle_ctrl(uint8_t type, uint16_t seq, const uint8_t* body, size_t len,
                       uint32_t now) {
  if (type == kCtrlParams) {
    if (len < 2) {
      error(kErrBadLength, type, seq);
      return false;
    }
    const size_t off = body[0];
    if (off + (len - 1) > kCtrlImageMax) {
      error(kErrBadValue, type, seq);
      return false;
    }
    if (mode_ == 2) {
      error(kErrCtrlActive, type, seq);
      return false;
    }
    memcpy(image_ + off, body + 1, len - 1);
    ack(type, seq);
    return true;
  }
  if (type == kCtrlStart) {
    if (len != 16) {
      error(kErrBadLength, type, seq);
      return false;
    }
    return start_ctrl(seq, body, now);
  }
  // kCtrlRef: the reference a step uses; the tracking SMC adds its u_ff and target. With the
  // CTRL_START flag kCtrlRefStep a u32 step index comes first, else it is for the next step.
  if (len != 4 && len != 8 && len != 12 && len != 16) {
    error(kErrBadLength, type, seq);
    return false;
  }
  if (state_ != kArmed) {
    error(not_armed_code(), type, seq);
    return false;
  }
  if (mode_ != 2) {
    error(kErrCtrlNotRunning, type, seq);
    return false;
  }
  const bool track = ctrl_kind_ == ST_KIND_TRACK;
  const bool indexed = (ctrl_flags_ & kCtrlRefStep) != 0;
  if (len != (track ? 12u : 4u) + (indexed ? 4u : 0u)) {
    error(kErrBadLength, type, seq);
    return false;
  }
  const uint32_t step = indexed ? get32(body) : ctrl_steps_ + 1;
  const uint8_t* v = indexed ? body + 4 : body;
  const float ref = getf(v);
  const float limit = ctrl_kind_ == ST_KIND_PID     ? ctrl_.pid.p.theta_limit
                      : track ? ctrl_.track.p.theta_limit
                              : ctrl_.smc.p.theta_limit;
  const float u_ff = track ? getf(v + 4) : 0.0f, target = track ? getf(v + 8) : 0.0f;
  if (!(ref >= -limit && ref <= limit) ||
      (track && !(is_finite(u_ff) && target >= -limit && target <= limit)) || step == 0 ||
      step > ctrl_steps_ + kRefSlots) {  // nothing taken; a step beyond the ring neither
    error(kErrBadValue, type, seq);
    return false;
  }
  if (step <= ctrl_steps_) return true;  // its step has run: too late, but the watchdog is fed
  RefSlot& r = refs_[step % kRefSlots];  // applied in the loop, at its step: no half-taken set
  r.step = step;
  r.ref = ref;
  r.u_ff = u_ff;
  r.target = target;
  return true;
}

void Core::smc_params_from_image(st_smc_params* p, uint16_t image_len) const {
  memset(p, 0, sizeof(*p));
  memcpy(p, image_, image_len);
}

bool Core::start_ctrl(uint16_t seq, const uint8_t* b, uint32_t now) {
  const uint8_t kind = b[0], chamber = b[1], flags = b[2];
  const uint16_t image_len = get16(b + 4), image_crc = get16(b + 6);
  const float u0 = getf(b + 8), ref0 = getf(b + 12);
  const uint8_t type = kCtrlStart;
  if ((kind != ST_KIND_SMC && kind != ST_KIND_PID && kind != ST_KIND_TRACK) ||
      chamber >= kChambers ||
      (flags & ~(kCtrlOpposite | kCtrlFeedPressure | kCtrlRefStep)) || b[3] != 0 || !is_finite(u0) ||
      !is_finite(ref0)) {
    error(kErrBadValue, type, seq);
    return false;
  }
  // SMC: the full image or the 132-byte one of firmware 0.1 (the options then read as 0)
  const bool len_ok = kind == ST_KIND_SMC
                          ? (image_len == st_smc_params_size() || image_len == ST_SMC_IMAGE_LEGACY)
                      : kind == ST_KIND_TRACK ? image_len == st_track_params_size()
                                              : image_len == st_pid_params_size();
  if (!len_ok || crc16_ccitt_false(image_, image_len) != image_crc) {
    error(kErrCtrlParams, type, seq);
    return false;
  }
  // validate into a scratch copy: a refused start leaves a running controller untouched
  float lo, hi, limit;
  int bad;
  if (kind == ST_KIND_SMC) {
    st_smc_params p;
    smc_params_from_image(&p, image_len);
    st_smc trial;
    bad = st_smc_init(&trial, &p);
    lo = p.u_lo, hi = p.u_hi, limit = p.theta_limit;
    if (!bad && (p.dt * 1e6f < cfg_.telemetry_period_us - 0.5f ||
                 p.dt * 1e6f > cfg_.telemetry_period_us + 0.5f)) {
      bad = 8;
    }
  } else if (kind == ST_KIND_TRACK) {
    st_track_params p;
    memcpy(&p, image_, sizeof(p));
    st_track trial;
    bad = st_track_init(&trial, &p);
    lo = p.u_lo, hi = p.u_hi, limit = p.theta_limit;
    if (!bad && (p.dt * 1e6f < cfg_.telemetry_period_us - 0.5f ||
                 p.dt * 1e6f > cfg_.telemetry_period_us + 0.5f)) {
      bad = 8;
    }
  } else {
    st_pid_params p;
    memcpy(&p, image_, sizeof(p));
    st_pid trial;
    bad = st_pid_init(&trial, &p);
    lo = p.u_lo, hi = p.u_hi, limit = p.theta_limit;
    if (!bad && (p.dt * 1e6f < cfg_.telemetry_period_us - 0.5f ||
                 p.dt * 1e6f > cfg_.telemetry_period_us + 0.5f)) {
      bad = 8;
    }
  }
  if (bad || !(ref0 >= -limit && ref0 <= limit)) {
    error(kErrCtrlParams, type, seq);
    return false;
  }
  const float pmax = static_cast<float>(cfg_.max_pressure_dapa) * 10.0f;
  if (hi > pmax || lo < -pmax || (lo < 0.0f && !(flags & kCtrlOpposite))) {
    error(kErrSetpointRange, type, seq);
    return false;
  }
  const uint8_t opp = static_cast<uint8_t>((chamber + kChambers / 2) % kChambers);
  if (!(fitted(chamber) && has_sensor(chamber)) ||
      ((flags & kCtrlOpposite) && !(fitted(opp) && has_sensor(opp)))) {
    error(kErrNoPressureSensor, type, seq);
    return false;
  }
  if (state_ != kArmed) {
    error(not_armed_code(), type, seq);
    return false;
  }
  if (!link_ok(now)) {
    error(kErrSensorLinkDown, type, seq);
    return false;
  }
  ctrl_kind_ = kind;
  ctrl_chamber_ = chamber;
  ctrl_flags_ = flags;
  const float theta0 = signed_angle_rad();
  if (kind == ST_KIND_SMC) {
    st_smc_params p;
    smc_params_from_image(&p, image_len);
    st_smc_init(&ctrl_.smc, &p);
    st_smc_reset(&ctrl_.smc, theta0, u0, 1, ref0);
  } else if (kind == ST_KIND_TRACK) {
    st_track_params p;
    memcpy(&p, image_, sizeof(p));
    st_track_init(&ctrl_.track, &p);
    st_track_reset(&ctrl_.track, theta0, u0);
  } else {
    st_pid_params p;
    memcpy(&p, image_, sizeof(p));
    st_pid_init(&ctrl_.pid, &p);
    st_pid_reset(&ctrl_.pid, theta0, 1, ref0);
  }
  ref_next_ = ref0;
  memset(refs_, 0, sizeof(refs_));
  ref_step_ = 0;
  theta_ = theta0;
  have_p_prev_ = false;
  ctrl_steps_ = 0;
  step_us_ = 0;
  mode_ = 2;  // the setpoints of the last SET_PRESSURES hold until the first step
  ack(type, seq);
  return true;
}

void Core::control_step(uint32_t now) {
  const uint32_t t0 = clock_ ? clock_() : 0;
  const float theta = signed_angle_rad();
  const bool feed = (ctrl_flags_ & kCtrlFeedPressure) != 0;
  const float p_now = feed ? signed_pressure_pa() : 0.0f;
  const uint32_t k = ctrl_steps_ + 1;
  const RefSlot& r = refs_[k % kRefSlots];
  if (r.step == k) {  // else the values in force stay (a CTRL_REF that came late or not at all)
    ref_next_ = r.ref;
    if (ctrl_kind_ == ST_KIND_TRACK) st_track_set_next(&ctrl_.track, r.u_ff, r.target);
    ref_step_ = k;
  }
  float u = 0.0f;
  int status;
  if (ctrl_kind_ == ST_KIND_SMC) {
    // as twin.experiment.controller_step: with an input delay the pressure measured now is the
    // newest realised input, else the one measured at the previous step
    const bool delayed = ctrl_.smc.p.input_delay != 0;
    const bool has = feed && (delayed || have_p_prev_);
    status = st_smc_step(&ctrl_.smc, theta, ref_next_, has, delayed ? p_now : p_prev_, &u);
  } else if (ctrl_kind_ == ST_KIND_TRACK) {
    status = st_track_step(&ctrl_.track, theta, &u);
  } else {
    status = st_pid_step(&ctrl_.pid, theta, ref_next_, &u);
  }
  p_prev_ = p_now;
  have_p_prev_ = feed;
  theta_ = theta;
  ++ctrl_steps_;
  if (status != ST_OK) {
    trip(kFaultAngleLimit, now);  // a measurement the controller refuses: exhaust and latch
    return;
  }
  const uint8_t opp = static_cast<uint8_t>((ctrl_chamber_ + kChambers / 2) % kChambers);
  {
    Critical guard;
    for (uint8_t i = 0; i < kChambers; ++i) setpoints_[i] = 0;
    if (u >= 0.0f) {
      setpoints_[ctrl_chamber_] = static_cast<int16_t>(u * 0.1f + 0.5f);
    } else if (ctrl_flags_ & kCtrlOpposite) {
      setpoints_[opp] = static_cast<int16_t>(-u * 0.1f + 0.5f);
    }
  }
  if (cfg_.regulate_in_poll) regulate(now);
  if (clock_) {
    const uint32_t dt = clock_() - t0;
    step_us_ = dt > 0xFFFF ? 0xFFFF : static_cast<uint16_t>(dt);
  }
}

void Core::send_ctrl_status() {
  uint8_t b[34];
  float s, aux, u_cmd, u;
  if (ctrl_kind_ == ST_KIND_SMC) {
    const st_smc& c = ctrl_.smc;
    float sig[6];
    st_smc_signals(&c, sig);
    s = sig[0] / c.p.y_scale;       // rad-based, as SmcController.signals()["s"]
    aux = sig[1] / c.p.y_scale;     // d_hat [rad]
    u_cmd = sig[4];
    u = sig[5];
  } else if (ctrl_kind_ == ST_KIND_TRACK) {
    const st_track& c = ctrl_.track;
    s = c.s;                        // [rad/s], as TrackingSmc.signals()["s"]
    aux = c.e;                      // tracking error [rad]
    u_cmd = c.u_cmd;
    u = c.u;
  } else {
    const st_pid& c = ctrl_.pid;
    s = c.sigma;                    // [rad/s]
    aux = c.integral;               // [rad s]
    u_cmd = c.u_raw;
    u = c.u;
  }
  put32(b, ctrl_steps_);
  putf(b + 4, theta_);
  putf(b + 8, ref_next_);
  putf(b + 12, u_cmd);
  putf(b + 16, u);
  putf(b + 20, s);
  putf(b + 24, aux);
  put16(b + 28, step_us_);
  put32(b + 30, ref_step_);
  send(kCtrlStatus, b, (ctrl_flags_ & kCtrlRefStep) ? 34 : 30);
}

}  // namespace rig
