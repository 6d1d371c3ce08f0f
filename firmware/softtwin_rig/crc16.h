// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout); check 0x29B1.
#pragma once
#include <stddef.h>
#include <stdint.h>

uint16_t crc16_ccitt_false(const uint8_t* data, size_t len, uint16_t crc = 0xFFFF);
