// A section the regulator's timer interrupt must not cut (the sketch runs rig::Core::tick from
// it): interrupts off for the scope on the AVR, restored as they were (so it nests and is safe
// inside the interrupt itself); nothing on the host, where nothing interrupts the core.
#pragma once

#if defined(__AVR__)
#include <avr/interrupt.h>
#include <avr/io.h>
namespace rig {
class Critical {
 public:
  Critical() : sreg_(SREG) { cli(); }
  ~Critical() { SREG = sreg_; }

 private:
  uint8_t sreg_;
};
}  // namespace rig
#else
namespace rig {
class Critical {
 public:
  Critical() {}
};
}  // namespace rig
#endif
