// softtwin rig firmware core: protocol v1 and safety state machine (docs/rig-protocol.md).
// Plain C++ (no Arduino headers, no heap, no STL) so that it builds for the Mega and on the host.
// Mirrored line for line by twin/rig/board/core.py (protocol v1 part); integer arithmetic only there.
// Protocol v2 adds the on-board controller (rig_onboard.cpp, controller.c; docs sec. 8).
#pragma once
#include <stddef.h>
#include <stdint.h>

#include "controller.h"
#include "regulator.h"

namespace rig {

constexpr uint8_t kProtocolVersion = 3;  // newest; Config::protocol_version 1 = v1 exactly
constexpr uint8_t kChambers = 6;
constexpr size_t kMaxPayload = 64;
constexpr size_t kMaxEncoded = kMaxPayload + kMaxPayload / 254 + 1;
constexpr size_t kSensorLineMax = 40;
constexpr int16_t kPressureAbsent = -32768;
constexpr uint16_t kAgeNone = 0xFFFF;

enum Valve : uint8_t { kInflate = 1, kHold = 2, kExhaust = 3 };
enum MsgType : uint8_t {
  kHello = 0x01, kPing = 0x02, kArm = 0x03, kDisarm = 0x04, kSetValves = 0x05,
  kSetPressures = 0x06, kExhaustAll = 0x07, kCtrlParams = 0x08, kCtrlStart = 0x09,
  kCtrlRef = 0x0A,
  kCaps = 0x81, kPong = 0x82, kAck = 0x83, kTelemetry = 0x84, kCtrlStatus = 0x85, kError = 0x8F,
};
enum ErrorCode : uint8_t {
  kErrUnknownType = 1, kErrBadLength = 2, kErrBadValue = 3, kErrNotArmed = 4,
  kErrFaultLatched = 5, kErrNoPressureSensor = 6, kErrSetpointRange = 7,
  kErrSensorLinkDown = 8, kErrLimitActive = 9, kErrCtrlActive = 10, kErrCtrlParams = 11,
  kErrCtrlNotRunning = 12,
};
// kCapSmcOptions (firmware 0.2): the 140-byte SMC image with the reference model and the
// switching average (controller.h options); boards without it take the 132-byte image only
// kCapTrack: the tracking SMC's feedback (ST_KIND_TRACK, 36-byte image, 12-byte CTRL_REF).
// kCapRefStep: CTRL_START flag kCtrlRefStep: CTRL_REF carries the step it is for (8 / 16
// bytes) and waits in a ring of kRefSlots; CTRL_STATUS adds the step of the values used (34).
enum Capability : uint8_t {
  kCapSmc = 0x01, kCapPid = 0x02, kCapSmcOptions = 0x04, kCapTrack = 0x08, kCapRefStep = 0x10
};
enum CtrlFlag : uint8_t { kCtrlOpposite = 0x01, kCtrlFeedPressure = 0x02, kCtrlRefStep = 0x04 };
constexpr uint8_t kRefSlots = 4;  // CTRL_REFs the board holds ahead of its step
constexpr uint8_t kCtrlImageMax = 140;  // bytes: the larger of st_smc_params, st_pid_params
enum Fault : uint16_t {
  kFaultWatchdog = 0x01, kFaultPressureLimit = 0x02, kFaultAngleLimit = 0x04,
  kFaultSensorLink = 0x08,
};
enum State : uint8_t { kDisarmed = 0, kArmed = 1, kFaulted = 2 };

// Board configuration; sent verbatim in CAPS (but for the regulator's model).
struct Config {
  uint8_t protocol_version = kProtocolVersion;  // 1: v1 exactly (no controller messages)
  uint8_t fw_major = 0, fw_minor = 2, fw_patch = 0;
  uint8_t chambers_fitted = 0x3F;   // bit i: chamber i has a valve
  uint8_t pressure_fitted = 0x00;   // bit i: chamber i has a pressure sensor
  uint16_t telemetry_period_us = 20000;
  uint16_t watchdog_ms = 100;
  uint16_t link_timeout_ms = 200;
  int16_t angle_limit_cdeg = 7000;  // 0.01 deg
  int16_t max_pressure_dapa = 6000; // 10 Pa
  int16_t pressure_band_dapa = 200;  // regulator hold band half-width, 10 Pa (README)
  RegulatorConfig regulator;         // valve dead time and model (regulator.h; not in CAPS)
  // true: poll() and SET_PRESSURES run the regulator (host tests, the timing image); false: the
  // sketch's fixed-rate timer interrupt does, through tick() (not in CAPS)
  bool regulate_in_poll = true;
  // true: TELEMETRY (and the on-board controller's step) right after each new orientation
  // sample, the periodic one only when samples stop (1.5 periods after the last); false: on
  // the free-running telemetry_period_us grid, whatever the sample's age (not in CAPS)
  bool sync_to_sample = false;
};

typedef void (*WriteFn)(const uint8_t* data, size_t len, void* ctx);
typedef uint32_t (*ClockFn)();  // free-running microseconds, to time the controller step

// Parses "ORI,<angle>,<direction>*HH" (no '$', no newline); returns false if malformed.
bool parse_sensor_line(const char* line, size_t len, int16_t* angle_cdeg, int16_t* dir_cdeg);

class Core {
 public:
  Core(const Config& cfg, uint32_t now_us, WriteFn write, void* ctx);

  void on_host_byte(uint8_t b, uint32_t now_us);
  void on_sensor_byte(uint8_t b, uint32_t now_us);
  void set_pressure_dapa(uint8_t chamber, int32_t value);
  void poll(uint32_t now_us);  // safety checks, regulator, telemetry when due; call often
  // The regulator at a fixed rate (Config::regulate_in_poll false; from a timer interrupt):
  // regulates when armed in pressure or controller mode; above max_pressure it exhausts all
  // valves at once and leaves the trip (latch, telemetry) to the next poll().
  void tick(uint32_t now_us);
  // The same for one chamber, right after its pressure sample (the sketch's ADC scan).
  void tick_chamber(uint8_t chamber, uint32_t now_us);
  void set_clock(ClockFn clock) { clock_ = clock; }  // optional: CTRL_STATUS step_us

  uint8_t valve(uint8_t chamber) const { return valves_[chamber]; }
  // Whether the regulator has work on ``chamber``: a setpoint, or a valve not yet exhausted.
  bool regulating(uint8_t chamber) const {
    return (state_ == kArmed && mode_ != 0 && setpoints_[chamber] > 0) ||
           valves_[chamber] != kExhaust;
  }
  State state() const { return state_; }
  uint16_t faults() const { return faults_; }

 private:
  void handle(uint8_t type, uint16_t seq, const uint8_t* body, size_t len, uint32_t now);
  void end_frame(uint32_t now);
  void bump_bad() { ++rx_bad_frames_; }
  void bad_line() { ++sensor_bad_lines_; }
  bool fitted(uint8_t i) const { return (cfg_.chambers_fitted >> i) & 1; }
  bool has_sensor(uint8_t i) const { return (cfg_.pressure_fitted >> i) & 1; }
  bool link_ok(uint32_t now) const;
  bool pressure_over() const;
  void exhaust_all();
  void trip(uint16_t fault, uint32_t now);
  void regulate(uint32_t now);
  void regulate_one(uint8_t chamber, uint32_t now);
  void send(uint8_t type, const uint8_t* body, size_t len);
  void error(uint8_t code, uint8_t type, uint16_t seq);
  void ack(uint8_t type, uint16_t seq);
  void send_caps();
  void send_telemetry(uint32_t now);
  void note_valves(uint32_t now);
  uint8_t not_armed_code() const { return state_ == kFaulted ? kErrFaultLatched : kErrNotArmed; }
  // rig_onboard.cpp (protocol v2)
  bool handle_ctrl(uint8_t type, uint16_t seq, const uint8_t* body, size_t len, uint32_t now);
  bool start_ctrl(uint16_t seq, const uint8_t* body, uint32_t now);
  void smc_params_from_image(st_smc_params* p, uint16_t image_len) const;
  void control_step(uint32_t now);
  void send_ctrl_status();
  float signed_angle_rad() const;
  float signed_pressure_pa() const;

  Config cfg_;
  WriteFn write_;
  void* ctx_;
  State state_ = kDisarmed;
  uint16_t faults_ = 0;
  uint8_t mode_ = 0;  // 0 valves, 1 pressure, 2 on-board controller
  uint8_t valves_[kChambers];
  uint8_t noted_[kChambers];     // v3: the valve states last stamped
  uint32_t valves_since_us_;     // v3: when valves_ last changed (any cause)
  uint8_t valve_changes_ = 0;    // v3: how often (wraps)
  ValveHistory history_[kChambers];  // the regulator's record of each valve's switches
  int16_t setpoints_[kChambers];
  int16_t pressures_[kChambers];
  int16_t angle_cdeg_ = 0;
  int16_t direction_cdeg_ = 0;
  bool have_sample_ = false;
  uint32_t last_sample_us_;
  uint16_t sample_count_ = 0;
  uint32_t last_cmd_us_;
  uint16_t last_host_seq_ = 0;
  uint16_t rx_bad_frames_ = 0;
  uint16_t sensor_bad_lines_ = 0;
  uint16_t tx_seq_ = 0;
  uint32_t next_tx_us_;
  uint16_t synced_count_ = 0;  // sample_count_ of the last sample-synchronous frame
  uint8_t rx_buf_[kMaxEncoded];
  size_t rx_len_ = 0;
  bool rx_overflow_ = false;
  char line_[kSensorLineMax + 1];
  size_t line_len_ = 0;
  bool in_line_ = false;
  // on-board controller (protocol v2)
  ClockFn clock_ = nullptr;
  uint8_t image_[kCtrlImageMax];
  uint8_t ctrl_kind_ = 0, ctrl_chamber_ = 0, ctrl_flags_ = 0;
  union {
    st_smc smc;
    st_pid pid;
    st_track track;
  } ctrl_;
  float ref_next_ = 0.0f;
  // CTRL_REF values by the step that uses them (slot step % kRefSlots; step 0: empty)
  struct RefSlot {
    uint32_t step;
    float ref, u_ff, target;
  };
  RefSlot refs_[kRefSlots];
  uint32_t ref_step_ = 0;  // the step whose CTRL_REF values are in force (0: CTRL_START's)
  float theta_ = 0.0f;
  float p_prev_ = 0.0f;
  bool have_p_prev_ = false;
  uint32_t ctrl_steps_ = 0;
  uint16_t step_us_ = 0;
};

}  // namespace rig
