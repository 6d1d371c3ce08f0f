#include "cobs.h"

size_t cobs_encode(const uint8_t* in, size_t len, uint8_t* out, size_t cap) {
  size_t code_at = 0;
  size_t o = 1;
  uint8_t code = 1;
  if (cap == 0) return 0;
  for (size_t i = 0; i < len; ++i) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = o++;
      code = 1;
      if (o > cap) return 0;
    } else {
      if (o >= cap) return 0;
      out[o++] = in[i];
      if (++code == 0xFF) {
        out[code_at] = code;
        code_at = o++;
        code = 1;
        if (o > cap) return 0;
      }
    }
  }
  out[code_at] = code;
  return o;
}

int cobs_decode(const uint8_t* in, size_t len, uint8_t* out, size_t cap) {
  size_t i = 0;
  size_t o = 0;
  if (len == 0) return -1;
  while (i < len) {
    uint8_t code = in[i];
    if (code == 0) return -1;
    size_t end = i + code;
    if (end > len) return -1;
    for (size_t j = i + 1; j < end; ++j) {
      if (in[j] == 0 || o >= cap) return -1;
      out[o++] = in[j];
    }
    i = end;
    if (code != 0xFF && i < len) {
      if (o >= cap) return -1;
      out[o++] = 0;
    }
  }
  return static_cast<int>(o);
}
