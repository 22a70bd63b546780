#pragma once
// Private to weights/ (and its tests): the CRC-32 implementations behind dvr::crc32. Each takes and
// returns the CRC in zlib's convention (pre- and post-inverted), so every one can stand in for
// another at any length and alignment.
#include <cstddef>
#include <cstdint>

namespace dvr::crc32_impl {

// Portable slicing-by-16 (crc32.cpp).
uint32_t slicing16(const void* data, size_t n, uint32_t crc);

// Carry-less multiply folding (x86-64 PCLMULQDQ, crc32_x86_pclmul.cpp); needs pclmul_available().
bool pclmul_available();
uint32_t pclmul(const void* data, size_t n, uint32_t crc);

// ARMv8 CRC32 instructions (crc32_arm.cpp); needs armv8_crc_available().
bool armv8_crc_available();
uint32_t armv8_crc(const void* data, size_t n, uint32_t crc);

}  // namespace dvr::crc32_impl
