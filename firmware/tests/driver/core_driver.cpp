// Line-driven harness of rig::Core for tests/test_firmware_onboard.py: reads commands on stdin
// and prints what the core wrote, as hex (or "-"), one line per command.
//   cfg <pressure_fitted> <angle_limit_cdeg> <max_pressure_dapa> <t0_us>   (first line)
//   host <t_us> <hex>  |  sensor <t_us> <text>  |  pressure <t_us> <chamber> <dapa>  |  poll <t_us>
// After the output: " <state> <faults> <valves>".
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "rig_core.h"

namespace {
void collect(const uint8_t* data, size_t len, void* ctx) {
  auto* out = static_cast<std::vector<uint8_t>*>(ctx);
  out->insert(out->end(), data, data + len);
}
}  // namespace

int main() {
  std::string line;
  std::vector<uint8_t> out;
  rig::Core* core = nullptr;
  while (std::getline(std::cin, line)) {
    std::istringstream in(line);
    std::string what;
    in >> what;
    if (what == "cfg") {
      unsigned fitted, angle, pmax;
      unsigned long t0;
      in >> fitted >> angle >> pmax >> t0;
      rig::Config cfg;
      cfg.pressure_fitted = static_cast<uint8_t>(fitted);
      cfg.angle_limit_cdeg = static_cast<int16_t>(angle);
      cfg.max_pressure_dapa = static_cast<int16_t>(pmax);
      core = new rig::Core(cfg, static_cast<uint32_t>(t0), collect, &out);
      std::printf("ok\n");
      std::fflush(stdout);
      continue;
    }
    unsigned long t;
    in >> t;
    const uint32_t now = static_cast<uint32_t>(t);
    out.clear();
    if (what == "host") {
      std::string hex;
      in >> hex;
      for (size_t i = 0; i + 1 < hex.size(); i += 2) {
        core->on_host_byte(static_cast<uint8_t>(std::strtoul(hex.substr(i, 2).c_str(), nullptr, 16)), now);
      }
    } else if (what == "sensor") {
      std::string text;
      in >> text;
      text += "\r\n";
      for (char c : text) core->on_sensor_byte(static_cast<uint8_t>(c), now);
    } else if (what == "pressure") {
      int ch, v;
      in >> ch >> v;
      core->set_pressure_dapa(static_cast<uint8_t>(ch), v);
    } else {
      core->poll(now);
    }
    std::string h = out.empty() ? "-" : "";
    static const char* d = "0123456789abcdef";
    for (uint8_t b : out) {
      h += d[b >> 4];
      h += d[b & 15];
    }
    std::string valves;
    for (uint8_t i = 0; i < rig::kChambers; ++i) valves += static_cast<char>('0' + core->valve(i));
    std::printf("%s %d %d %s\n", h.c_str(), core->state(), core->faults(), valves.c_str());
    std::fflush(stdout);
  }
  delete core;
  return 0;
}
