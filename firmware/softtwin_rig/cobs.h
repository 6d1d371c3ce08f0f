// Consistent Overhead Byte Stuffing, as twin/rig/protocol/framing.py (a 254-byte run ends with code 0x01).
#pragma once
#include <stddef.h>
#include <stdint.h>

// Encodes len bytes into out (capacity cap); returns the encoded length, 0 if out is too small.
size_t cobs_encode(const uint8_t* in, size_t len, uint8_t* out, size_t cap);
// Decodes len bytes into out (capacity cap); returns the decoded length, -1 if malformed/too big.
int cobs_decode(const uint8_t* in, size_t len, uint8_t* out, size_t cap);
