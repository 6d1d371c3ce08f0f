// Host unit test of the firmware core against the Python-generated vectors (tests/vectors/).
// Usage: test_rig_core <vectors dir>. Exit 0 when every vector matches byte for byte.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "cobs.h"
#include "crc16.h"
#include "rig_core.h"

namespace {

int failures = 0;
int checks = 0;

void expect(bool ok, const std::string& what) {
  ++checks;
  if (!ok) {
    ++failures;
    if (failures <= 20) std::fprintf(stderr, "FAIL: %s\n", what.c_str());
  }
}

std::vector<uint8_t> unhex(const std::string& s) {
  std::vector<uint8_t> out;
  if (s == "-") return out;
  for (size_t i = 0; i + 1 < s.size(); i += 2) {
    out.push_back(static_cast<uint8_t>(std::strtoul(s.substr(i, 2).c_str(), nullptr, 16)));
  }
  return out;
}

std::string hex(const std::vector<uint8_t>& v) {
  if (v.empty()) return "-";
  static const char* d = "0123456789abcdef";
  std::string s;
  for (uint8_t b : v) {
    s += d[b >> 4];
    s += d[b & 15];
  }
  return s;
}

std::vector<std::string> lines_of(const std::string& path) {
  std::ifstream f(path);
  if (!f) {
    std::fprintf(stderr, "cannot open %s\n", path.c_str());
    std::exit(2);
  }
  std::vector<std::string> out;
  std::string line;
  while (std::getline(f, line)) {
    if (!line.empty() && line[0] != '#') out.push_back(line);
  }
  return out;
}

void test_codec(const std::string& dir) {
  for (const std::string& line : lines_of(dir + "/codec.txt")) {
    std::istringstream in(line);
    std::string kind;
    in >> kind;
    if (kind == "crc") {
      std::string data, crc;
      in >> data >> crc;
      std::vector<uint8_t> d = unhex(data);
      expect(crc16_ccitt_false(d.data(), d.size()) == std::strtoul(crc.c_str(), nullptr, 16),
             "crc " + data);
    } else if (kind == "cobs") {
      std::string raw, enc;
      in >> raw >> enc;
      std::vector<uint8_t> r = unhex(raw), e = unhex(enc), out(300), back(300);
      size_t n = cobs_encode(r.data(), r.size(), out.data(), out.size());
      out.resize(n);
      expect(out == e, "cobs encode " + raw + " -> " + hex(out) + " want " + enc);
      int m = cobs_decode(e.data(), e.size(), back.data(), back.size());
      back.resize(m < 0 ? 0 : static_cast<size_t>(m));
      expect(m >= 0 && back == r, "cobs decode " + enc);
    } else if (kind == "frame") {
      std::string type, body, want;
      unsigned long seq;
      in >> type >> seq >> body >> want;
      std::vector<uint8_t> p = {static_cast<uint8_t>(std::strtoul(type.c_str(), nullptr, 16)),
                                static_cast<uint8_t>(seq), static_cast<uint8_t>(seq >> 8)};
      for (uint8_t b : unhex(body)) p.push_back(b);
      uint16_t crc = crc16_ccitt_false(p.data(), p.size());
      p.push_back(static_cast<uint8_t>(crc));
      p.push_back(static_cast<uint8_t>(crc >> 8));
      std::vector<uint8_t> out(100);
      size_t n = cobs_encode(p.data(), p.size(), out.data() + 1, out.size() - 2);
      out[0] = 0;
      out[n + 1] = 0;
      out.resize(n + 2);
      expect(hex(out) == want, "frame type " + type + ": " + hex(out) + " want " + want);
    }
  }
}

void test_sensor(const std::string& dir) {
  for (const std::string& line : lines_of(dir + "/sensor.txt")) {
    std::istringstream in(line);
    std::string kind, text;
    int ok, angle, direction;
    in >> kind >> text >> ok >> angle >> direction;
    int16_t a = 0, d = 0;
    bool got = rig::parse_sensor_line(text.c_str(), text.size(), &a, &d);
    expect(got == (ok != 0), "sensor parse ok " + text);
    if (ok) expect(a == angle && d == direction, "sensor values " + text);
  }
}

void collect(const uint8_t* data, size_t len, void* ctx) {
  auto* out = static_cast<std::vector<uint8_t>*>(ctx);
  out->insert(out->end(), data, data + len);
}

// True when the frames in `hex_frames` (00-delimited COBS) include a CAPS (0x81) frame.
bool has_caps(const std::string& hex_frames) {
  std::vector<uint8_t> raw = unhex(hex_frames), chunk, payload(80);
  raw.push_back(0);
  for (uint8_t b : raw) {
    if (b != 0) {
      chunk.push_back(b);
      continue;
    }
    if (!chunk.empty()) {
      int n = cobs_decode(chunk.data(), chunk.size(), payload.data(), payload.size());
      if (n > 0 && payload[0] == 0x81) return true;
    }
    chunk.clear();
  }
  return false;
}

// scenario.txt comes from the v1 Python mirror (twin/rig/board/core.py). Replayed with
// protocol_version 1 every byte must match; with 2 (the default) every byte except the CAPS
// frames (v2 CAPS is 23 bytes): the v1 messages keep their meaning in v2.
void test_scenario(const std::string& dir, uint8_t version, const std::string& file = "scenario.txt") {
  std::vector<std::string> lines = lines_of(dir + "/" + file);
  std::istringstream head(lines.at(0));
  std::string kind;
  unsigned v[11];
  unsigned long t0;
  head >> kind;
  for (unsigned& x : v) head >> x;
  head >> t0;
  rig::Config cfg;
  cfg.fw_major = static_cast<uint8_t>(v[0]);
  cfg.fw_minor = static_cast<uint8_t>(v[1]);
  cfg.fw_patch = static_cast<uint8_t>(v[2]);
  cfg.chambers_fitted = static_cast<uint8_t>(v[3]);
  cfg.pressure_fitted = static_cast<uint8_t>(v[4]);
  cfg.telemetry_period_us = static_cast<uint16_t>(v[5]);
  cfg.watchdog_ms = static_cast<uint16_t>(v[6]);
  cfg.link_timeout_ms = static_cast<uint16_t>(v[7]);
  cfg.angle_limit_cdeg = static_cast<int16_t>(v[8]);
  cfg.max_pressure_dapa = static_cast<int16_t>(v[9]);
  cfg.pressure_band_dapa = static_cast<int16_t>(v[10]);
  cfg.protocol_version = version;
  std::vector<uint8_t> out;
  rig::Core core(cfg, static_cast<uint32_t>(t0), collect, &out);
  for (size_t k = 1; k < lines.size(); ++k) {
    std::istringstream in(lines[k]);
    std::string ev, what, arg, want, valves;
    unsigned long t;
    int state, faults;
    in >> ev >> what >> t >> arg >> want >> state >> faults >> valves;
    out.clear();
    const uint32_t now = static_cast<uint32_t>(t);
    if (what == "host") {
      for (uint8_t b : unhex(arg)) core.on_host_byte(b, now);
    } else if (what == "sensor") {
      for (uint8_t b : unhex(arg)) core.on_sensor_byte(b, now);
    } else if (what == "pressure") {
      size_t colon = arg.find(':');
      core.set_pressure_dapa(static_cast<uint8_t>(std::atoi(arg.substr(0, colon).c_str())),
                             std::atoi(arg.substr(colon + 1).c_str()));
    } else {
      core.poll(now);
    }
    std::string got_valves;
    for (uint8_t i = 0; i < rig::kChambers; ++i) got_valves += static_cast<char>('0' + core.valve(i));
    const std::string where = "scenario v" + std::to_string(version) + " line " +
                              std::to_string(k + 3) + " (" + what + ")";
    if (version != 2 || !has_caps(want)) {  // v1 and v3 (scenario_v3.txt): every byte
      expect(hex(out) == want, where + ": output " + hex(out) + " want " + want);
    } else {
      expect(has_caps(hex(out)), where + ": CAPS expected, got " + hex(out));
    }
    expect(core.state() == state && core.faults() == faults && got_valves == valves,
           where + ": state/faults/valves " + std::to_string(core.state()) + " " +
               std::to_string(core.faults()) + " " + got_valves);
  }
}

}  // namespace

int test_regulator();

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s <vectors dir>\n", argv[0]);
    return 2;
  }
  const char* check = "123456789";
  expect(crc16_ccitt_false(reinterpret_cast<const uint8_t*>(check), 9) == 0x29B1, "check value");
  test_codec(argv[1]);
  test_sensor(argv[1]);
  test_scenario(argv[1], 1);
  test_scenario(argv[1], 2);
  test_scenario(argv[1], 3, "scenario_v3.txt");  // TELEMETRY with the valve states' apply time
  failures += test_regulator();  // test_regulator.cpp
  std::printf("%d checks, %d failures\n", checks, failures);
  return failures == 0 ? 0 : 1;
}
