// CRC-32 (zlib) with the ARMv8 CRC32 instructions, which implement exactly this polynomial
// (reflected 0xEDB88320) one 8-, 4-, 2- or 1-byte step at a time. Optional in ARMv8.0 (present on
// every Cortex-A53 and later), mandatory from ARMv8.1; detected through HWCAP_CRC32.
#include <arm_acle.h>
#include <sys/auxv.h>

#include <cstring>

#include "weights/crc32_impl.h"

#ifndef HWCAP_CRC32
#define HWCAP_CRC32 (1 << 7)
#endif

namespace dvr::crc32_impl {

bool armv8_crc_available() { return (getauxval(AT_HWCAP) & HWCAP_CRC32) != 0; }

uint32_t armv8_crc(const void* data, size_t n, uint32_t crc) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  uint32_t c = ~crc;
  while (n >= 32) {
    uint64_t w[4];
    std::memcpy(w, p, sizeof w);
    c = __crc32d(c, w[0]);
    c = __crc32d(c, w[1]);
    c = __crc32d(c, w[2]);
    c = __crc32d(c, w[3]);
    p += 32;
    n -= 32;
  }
  while (n >= 8) {
    uint64_t w;
    std::memcpy(&w, p, sizeof w);
    c = __crc32d(c, w);
    p += 8;
    n -= 8;
  }
  while (n-- > 0) c = __crc32b(c, *p++);
  return ~c;
}

}  // namespace dvr::crc32_impl
