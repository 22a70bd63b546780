// CRC-32 as zlib computes it: reflected polynomial 0xEDB88320, initial value and final xor
// 0xFFFFFFFF, so crc32(data, n) == zlib.crc32(data) and a running CRC continues across calls.
// dvr::crc32 uses the CPU's CRC instructions where it has them (PCLMULQDQ folding on x86-64, the
// ARMv8 CRC32 instructions on aarch64), chosen once, and the portable slicing-by-16 otherwise.
//
// Slicing-by-16: table[k][b] is the CRC contribution of byte b followed by k zero bytes, so 16
// input bytes fold into the state with 16 independent table look-ups per step instead of a chain
// of 16 dependent ones. The tables are built at compile time.
#include <array>
#include <cstring>

#include "weights/crc32_impl.h"
#include "weights/model_file.h"

namespace dvr {
namespace {

constexpr uint32_t kPolyReflected = 0xEDB88320u;
constexpr int kSlices = 16;

using Crc32Tables = std::array<std::array<uint32_t, 256>, kSlices>;

constexpr Crc32Tables make_tables() {
  Crc32Tables t{};
  for (uint32_t b = 0; b < 256; ++b) {
    uint32_t c = b;
    for (int bit = 0; bit < 8; ++bit) c = (c & 1u) ? (c >> 1) ^ kPolyReflected : c >> 1;
    t[0][b] = c;
  }
  for (int k = 1; k < kSlices; ++k) {
    for (uint32_t b = 0; b < 256; ++b) {
      const uint32_t prev = t[k - 1][b];
      t[k][b] = (prev >> 8) ^ t[0][prev & 0xFFu];
    }
  }
  return t;
}

constexpr Crc32Tables kTables = make_tables();

inline uint32_t load_le32(const unsigned char* p) {
  uint32_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

}  // namespace

namespace crc32_impl {

uint32_t slicing16(const void* data, size_t n, uint32_t crc) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  uint32_t c = ~crc;
  const auto& t = kTables;
  while (n >= 16) {
    const uint32_t w0 = load_le32(p) ^ c;
    const uint32_t w1 = load_le32(p + 4);
    const uint32_t w2 = load_le32(p + 8);
    const uint32_t w3 = load_le32(p + 12);
    c = t[15][w0 & 0xFFu] ^ t[14][(w0 >> 8) & 0xFFu] ^ t[13][(w0 >> 16) & 0xFFu] ^ t[12][w0 >> 24] ^
        t[11][w1 & 0xFFu] ^ t[10][(w1 >> 8) & 0xFFu] ^ t[9][(w1 >> 16) & 0xFFu] ^ t[8][w1 >> 24] ^
        t[7][w2 & 0xFFu] ^ t[6][(w2 >> 8) & 0xFFu] ^ t[5][(w2 >> 16) & 0xFFu] ^ t[4][w2 >> 24] ^
        t[3][w3 & 0xFFu] ^ t[2][(w3 >> 8) & 0xFFu] ^ t[1][(w3 >> 16) & 0xFFu] ^ t[0][w3 >> 24];
    p += 16;
    n -= 16;
  }
  while (n-- > 0) c = (c >> 8) ^ t[0][(c ^ *p++) & 0xFFu];
  return ~c;
}

}  // namespace crc32_impl

namespace {

using Crc32Fn = uint32_t (*)(const void*, size_t, uint32_t);

Crc32Fn select_crc32() {
#if defined(__x86_64__)
  if (crc32_impl::pclmul_available()) return crc32_impl::pclmul;
#elif defined(__aarch64__)
  if (crc32_impl::armv8_crc_available()) return crc32_impl::armv8_crc;
#endif
  return crc32_impl::slicing16;
}

}  // namespace

uint32_t crc32(const void* data, size_t n, uint32_t crc) {
  static const Crc32Fn fn = select_crc32();
  return fn(data, n, crc);
}

}  // namespace dvr
