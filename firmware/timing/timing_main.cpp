// Timing image for simavr (firmware/build.sh builds it as build/softtwin_timing.elf): counts
// CPU cycles with Timer1 at clk/1 (16 bits, differences modulo 65536: every interval timed here
// is below 4 ms; Timer0's millis interrupt stays on, as on the board) around
//   smc_step / pid_step : one st_smc_step / st_pid_step (SMC n = 2, m = 2, input delay 1),
//   smc_steps_step      : the robust steps without the reference model, same loop,
//   smc_robust_step     : the default robust SMC (reference model included), same loop,
//   period             : one control period of the board with the default robust SMC running:
//                        the bytes of one CTRL_REF frame and one sensor line parsed, two
//                        pressures set, and the poll() that steps the controller, regulates
//                        and encodes TELEMETRY + CTRL_STATUS (written to RAM: the UART time is
//                        reported apart as bytes at 115200 baud),
//   poll_idle          : a poll() between periods (safety checks and regulator only),
// minus the cost of reading the counter, and prints "name min max mean n" lines on Serial
// (UART0), then sleeps with interrupts off so that simavr stops. It also prints the 200 SMC
// commands as float bits ("u <hex>"), which tests/test_firmware_avr.py compares with the host
// build of controller.c on the same float32 plant.
#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include <math.h>
#include <string.h>

#include "cobs.h"
#include "controller.h"
#include "crc16.h"
#include "rig_core.h"

namespace {

uint16_t cycles() { return TCNT1; }

struct Stat {
  uint32_t lo = 0xFFFFFFFFUL, hi = 0, sum = 0, n = 0;
  void add(uint32_t c) {
    lo = c < lo ? c : lo;
    hi = c > hi ? c : hi;
    sum += c;
    ++n;
  }
};

void report(const char* name, const Stat& s) {
  Serial.print(name);
  Serial.print(' ');
  Serial.print(s.lo);
  Serial.print(' ');
  Serial.print(s.hi);
  Serial.print(' ');
  Serial.print(s.n ? s.sum / s.n : 0);
  Serial.print(' ');
  Serial.println(s.n);
}

uint8_t sink[256];
size_t sink_len = 0;
uint32_t tx_bytes = 0;
void collect(const uint8_t* data, size_t len, void*) {
  tx_bytes += len;
  if (sink_len + len > sizeof(sink)) sink_len = 0;
  memcpy(sink + sink_len, data, len);
  sink_len += len;
}

uint16_t host_seq = 0;
size_t make_frame(uint8_t type, const uint8_t* body, size_t len, uint8_t* out) {
  uint8_t payload[rig::kMaxPayload];
  payload[0] = type;
  payload[1] = static_cast<uint8_t>(host_seq);
  payload[2] = static_cast<uint8_t>(host_seq >> 8);
  ++host_seq;
  memcpy(payload + 3, body, len);
  const uint16_t crc = crc16_ccitt_false(payload, 3 + len);
  payload[3 + len] = static_cast<uint8_t>(crc);
  payload[4 + len] = static_cast<uint8_t>(crc >> 8);
  out[0] = 0;
  const size_t n = cobs_encode(payload, 5 + len, out + 1, rig::kMaxEncoded);
  out[n + 1] = 0;
  return n + 2;
}

void feed_frame(rig::Core& core, uint8_t type, const uint8_t* body, size_t len, uint32_t now) {
  uint8_t buf[rig::kMaxEncoded + 2];
  const size_t n = make_frame(type, body, len, buf);
  for (size_t i = 0; i < n; ++i) core.on_host_byte(buf[i], now);
}

// "$ORI,<a>.<aa>,-180.00*HH\r\n" for an angle in 0.01 deg (chamber 0: direction 180 deg)
size_t sensor_line(int16_t cdeg, char* out) {
  char body[32];
  size_t n = 0;
  const char* head = "ORI,";
  while (*head) body[n++] = *head++;
  char digits[6];
  int d = 0;
  int whole = cdeg / 100;
  do {
    digits[d++] = static_cast<char>('0' + whole % 10);
    whole /= 10;
  } while (whole);
  while (d) body[n++] = digits[--d];
  body[n++] = '.';
  body[n++] = static_cast<char>('0' + (cdeg / 10) % 10);
  body[n++] = static_cast<char>('0' + cdeg % 10);
  const char* tail = ",-180.00";
  while (*tail) body[n++] = *tail++;
  uint8_t x = 0;
  for (size_t i = 0; i < n; ++i) x ^= static_cast<uint8_t>(body[i]);
  static const char hexd[] = "0123456789ABCDEF";
  size_t k = 0;
  out[k++] = '$';
  memcpy(out + k, body, n);
  k += n;
  out[k++] = '*';
  out[k++] = hexd[x >> 4];
  out[k++] = hexd[x & 15];
  out[k++] = '\r';
  out[k++] = '\n';
  return k;
}

void feed_line(rig::Core& core, int16_t cdeg, uint32_t now) {
  char line[48];
  const size_t n = sensor_line(cdeg, line);
  for (size_t i = 0; i < n; ++i) core.on_sensor_byte(static_cast<uint8_t>(line[i]), now);
}

st_smc_params smc_params() {
  st_smc_params p;
  memset(&p, 0, sizeof(p));
  const float T = 0.02f, m = 1.0f, b = 12.0f, k = 36.0f;
  p.dt = T;
  p.u_lo = -50000.0f;
  p.u_hi = 50000.0f;
  p.theta_limit = 1.5707964f;
  p.y_scale = 1.0f;
  p.u_scale = 1.0f;
  p.c1 = m / (T * T);
  p.c2 = -2.0f * m / (T * T) - b / T;
  p.c3 = m / (T * T) + b / T + k;
  p.G = 40.0f;
  p.delta = 50.0f;
  p.A[0] = 1.6f;
  p.A[1] = -0.68f;
  p.B[0] = 2.0e-6f;
  p.B[1] = 1.0e-6f;
  p.n = 2;
  p.m = 2;
  p.input_delay = 1;
  return p;
}

// the default robust SMC (SmcParams(variant="robust")): d_hat mean + low-pass (tau = 25 ms),
// gain decay 0.7, deadband 2 kPa, reference model with tracking pole 0.7
st_smc_params robust_params() {
  st_smc_params p = smc_params();
  p.variant = ST_SMC_ROBUST;
  p.dhat_weight = 0.02f / (0.025f + 0.02f);
  p.gain_decay = 0.7f;
  p.deadband_pa = 2000.0f;
  p.options = ST_SMC_REFERENCE_MODEL;
  p.tracking_pole = 0.7f;
  return p;
}

uint16_t overhead = 0;
uint32_t since(uint16_t t0) { return static_cast<uint16_t>(cycles() - t0 - overhead); }

}  // namespace

void setup() {
  Serial.begin(115200);
  TCCR1A = 0;
  TCCR1B = _BV(CS10);  // normal mode, clk/1: one count per CPU cycle
  TIMSK1 = 0;
  Stat ovh;
  for (uint8_t i = 0; i < 16; ++i) {
    const uint16_t t0 = cycles();
    ovh.add(static_cast<uint16_t>(cycles() - t0));
  }
  overhead = static_cast<uint16_t>(ovh.lo);

  // one controller step, closed loop on the ARX plant the parameters describe
  const st_smc_params sp = smc_params();
  static st_smc smc;
  Stat s_smc;
  st_smc_init(&smc, &sp);
  float y[2] = {0.5f, 0.5f}, v[2] = {0.0f, 0.0f}, u = 0.0f;
  static float smc_u[200];  // printed as float bits: tests compare them with the host build
  st_smc_reset(&smc, 0.5f, 0.0f, 1, 0.0f);
  for (uint16_t k = 0; k < 200; ++k) {
    const uint16_t t0 = cycles();
    st_smc_step(&smc, y[0], 0.0f, 1, v[0], &u);
    s_smc.add(since(t0));
    smc_u[k] = u;
    const float ynext = sp.A[0] * y[0] + sp.A[1] * y[1] + sp.B[0] * v[0] + sp.B[1] * v[1];
    y[1] = y[0];
    y[0] = ynext;
    v[1] = v[0];
    v[0] = u;
  }
  st_pid_params pp;
  memset(&pp, 0, sizeof(pp));
  pp.dt = 0.02f;
  pp.u_lo = -50000.0f;
  pp.u_hi = 50000.0f;
  pp.theta_limit = 1.5707964f;
  pp.k1 = 5.0f;
  pp.k2 = 2.0f;
  pp.gain = 20000.0f;
  pp.epsilon = 0.05f;
  pp.brake_only = 1;
  pp.anti_windup = 1;
  static st_pid pid;
  Stat s_pid;
  st_pid_init(&pid, &pp);
  st_pid_reset(&pid, 0.5f, 1, 0.0f);
  float th = 0.5f, w = 0.0f;
  for (uint16_t k = 0; k < 200; ++k) {
    const uint16_t t0 = cycles();
    st_pid_step(&pid, th, 0.0f, &u);
    s_pid.add(since(t0));
    w += -0.02f * (30.0f * th + 2.0f * w);  // a damped oscillator, only to vary the input
    th += 0.02f * w;
  }

  // the tracking SMC's feedback (kind 3, the default --smc tracking on the board): the values a
  // CTRL_REF brings, then the step (as rig_onboard.cpp's control_step does per step)
  st_track_params tp;
  memset(&tp, 0, sizeof(tp));
  tp.dt = 0.02f;
  tp.u_lo = -40000.0f;
  tp.u_hi = 40000.0f;
  tp.theta_limit = 1.2217305f;
  tp.lambda = 8.0f;
  tp.phi = 3.0f;
  tp.K = 10500.0f;
  tp.deadband_pa = 1554.0f;
  tp.span = 2;
  static st_track track;
  Stat s_track;
  st_track_init(&track, &tp);
  st_track_reset(&track, 0.5f, 20000.0f);
  th = 0.5f, w = 0.0f;
  for (uint16_t k = 0; k < 200; ++k) {
    const float target = 0.5f * expf(-0.1f * k);
    const uint16_t t0 = cycles();
    st_track_set_next(&track, 20000.0f * expf(-0.05f * k), target);
    st_track_step(&track, th, &u);
    s_track.add(since(t0));
    w += -0.02f * (30.0f * th + 2.0f * w);
    th += 0.02f * w;
  }

  // the whole control period in the core with the controller on board
  rig::Config cfg;
  cfg.pressure_fitted = 0x09;  // chambers 0 and 3 (released and opposite)
  uint32_t now = 1000;
  static rig::Core core(cfg, now, collect, nullptr);
  feed_line(core, 2865, now);  // 28.65 deg
  feed_frame(core, rig::kArm, nullptr, 0, now);
  const st_smc_params full = robust_params();  // the default on-board SMC runs the period
  uint8_t image[sizeof(st_smc_params)];
  memcpy(image, &full, sizeof(full));
  for (uint8_t off = 0; off < sizeof(image); off += 56) {
    uint8_t body[57];
    const uint8_t len = sizeof(image) - off < 56 ? sizeof(image) - off : 56;
    body[0] = off;
    memcpy(body + 1, image + off, len);
    feed_frame(core, rig::kCtrlParams, body, 1u + len, now);
  }
  uint8_t start[16] = {ST_KIND_SMC, 0, rig::kCtrlOpposite | rig::kCtrlFeedPressure, 0};
  const uint16_t crc = crc16_ccitt_false(image, sizeof(image));
  start[4] = sizeof(image);
  start[5] = 0;
  start[6] = static_cast<uint8_t>(crc);
  start[7] = static_cast<uint8_t>(crc >> 8);
  feed_frame(core, rig::kCtrlStart, start, sizeof(start), now);
  Stat s_period, s_poll, s_idle;
  const uint32_t bytes0 = tx_bytes;
  uint16_t periods = 0;
  float ref = 0.0f;
  for (uint16_t k = 0; k < 100; ++k) {
    now += 20000;
    int16_t cdeg = static_cast<int16_t>(2865 - 25 * k);
    if (cdeg < 0) cdeg = -cdeg;
    uint8_t refb[4];
    memcpy(refb, &ref, 4);
    uint8_t frame[rig::kMaxEncoded + 2];
    const size_t nf = make_frame(rig::kCtrlRef, refb, 4, frame);
    const uint16_t t0 = cycles();
    for (size_t i = 0; i < nf; ++i) core.on_host_byte(frame[i], now - 1000);
    feed_line(core, cdeg, now - 500);
    core.set_pressure_dapa(0, 1500);
    core.set_pressure_dapa(3, 0);
    const uint16_t t1 = cycles();
    core.poll(now);
    s_poll.add(since(t1));
    s_period.add(since(t0));
    ++periods;
    const uint16_t t2 = cycles();
    core.poll(now + 2000);
    s_idle.add(since(t2));
  }
  // the sketch's regulator tick (Core::tick, Config::regulate_in_poll false): two chambers with
  // setpoints (as the on-board controller with the opposite chamber), every 500 us, pressures
  // rising toward and then past the setpoints, so each of inflate, hold, trim and vent is timed
  Stat s_tick;
  {
    rig::Config tc;
    tc.pressure_fitted = 0x3F;
    tc.regulate_in_poll = false;
    tc.regulator.tick_us = 500;
    uint32_t tn = 1000;
    static rig::Core tcore(tc, tn, collect, nullptr);
    feed_line(tcore, 100, tn);
    feed_frame(tcore, rig::kArm, nullptr, 0, tn);
    uint8_t spb[12] = {0};
    spb[0] = static_cast<uint8_t>(2000 & 0xFF);
    spb[1] = static_cast<uint8_t>(2000 >> 8);
    spb[6] = static_cast<uint8_t>(1000 & 0xFF);
    spb[7] = static_cast<uint8_t>(1000 >> 8);
    feed_frame(tcore, rig::kSetPressures, spb, sizeof(spb), tn);
    for (uint16_t k = 0; k < 400; ++k) {
      tn += 500;
      const int32_t p0 = k < 100 ? 20 * k : 2000 + ((k * 7) % 60) - 30;
      const int32_t p3 = k < 100 ? 10 * k : 1000 + ((k * 11) % 80) - 40;
      for (uint8_t i = 0; i < rig::kChambers; ++i) tcore.set_pressure_dapa(i, 0);
      tcore.set_pressure_dapa(0, p0);
      tcore.set_pressure_dapa(3, p3);
      const uint16_t t0 = cycles();
      tcore.tick(tn);
      s_tick.add(since(t0));
      if (k % 40 == 39) {  // the host's setpoints again (watchdog) and a sensor sample
        feed_line(tcore, 100, tn);
        feed_frame(tcore, rig::kSetPressures, spb, sizeof(spb), tn);
      }
    }
  }
  // the robust steps without the reference model, then the default robust SMC, same loop
  Stat s_steps, s_robust;
  for (uint8_t which = 0; which < 2; ++which) {
    st_smc_params rp = robust_params();
    if (which == 0) rp.options = 0;
    Stat& st = which == 0 ? s_steps : s_robust;
    st_smc_init(&smc, &rp);
    st_smc_reset(&smc, 0.5f, 0.0f, 1, 0.0f);
    float yr[2] = {0.5f, 0.5f}, vr[2] = {0.0f, 0.0f};
    for (uint16_t k = 0; k < 200; ++k) {
      const uint16_t t0 = cycles();
      st_smc_step(&smc, yr[0], 0.0f, 1, vr[0], &u);
      st.add(since(t0));
      const float ynext = rp.A[0] * yr[0] + rp.A[1] * yr[1] + rp.B[0] * vr[0] + rp.B[1] * vr[1];
      yr[1] = yr[0];
      yr[0] = ynext;
      vr[1] = vr[0];
      vr[0] = u;
    }
  }
  for (uint16_t k = 0; k < 200; ++k) {
    uint32_t bits;
    memcpy(&bits, &smc_u[k], 4);
    Serial.print("u ");
    Serial.println(bits, HEX);
  }
  report("smc_step", s_smc);
  report("smc_steps_step", s_steps);
  report("smc_robust_step", s_robust);
  report("pid_step", s_pid);
  report("track_step", s_track);
  report("period", s_period);
  report("poll_step", s_poll);
  report("poll_idle", s_idle);
  report("regulator_tick", s_tick);
  Serial.print("tx_bytes_per_period ");
  Serial.println((tx_bytes - bytes0) / periods);
  Serial.print("state ");
  Serial.print(static_cast<int>(core.state()));
  Serial.print(' ');
  Serial.println(static_cast<int>(core.faults()));
  Serial.println("done");
  Serial.flush();
  delay(2);
  cli();
  sleep_enable();
  sleep_cpu();
}

void loop() {}
