// CRC-32 (zlib) by carry-less multiplication, after Intel's "Fast CRC Computation for Generic
// Polynomials Using PCLMULQDQ Instruction" (Gopal et al., 2009), in its bit-reflected form.
//
// Four 128-bit accumulators each fold 16 bytes per step: acc = lo(acc) * k1 ^ hi(acc) * k2 ^ next,
// where k1 = x^(4*128+32) mod P and k2 = x^(4*128-32) mod P (reflected) move a 128-bit lane 512
// bits ahead. The four lanes are then folded into one (k3, k4: 128 bits ahead), 128 bits are
// reduced to 64 and then 32 (k5), and a Barrett reduction (mu = floor(x^64 / P), P) gives the CRC.
// Bytes that do not fill a 16-byte block go through the portable path.
#include <immintrin.h>

#include "weights/crc32_impl.h"

namespace dvr::crc32_impl {
namespace {

constexpr long long kK1 = 0x154442bd4LL, kK2 = 0x1c6e41596LL;  // fold by 512 bits
constexpr long long kK3 = 0x1751997d0LL, kK4 = 0x0ccaa009eLL;  // fold by 128 bits
constexpr long long kK5 = 0x163cd6124LL;                       // 64 -> 32 bits
constexpr long long kPoly = 0x1db710641LL, kMu = 0x1f7011641LL;

inline __m128i fold(__m128i acc, __m128i k, __m128i next) {
  const __m128i lo = _mm_clmulepi64_si128(acc, k, 0x00);
  const __m128i hi = _mm_clmulepi64_si128(acc, k, 0x11);
  return _mm_xor_si128(_mm_xor_si128(lo, hi), next);
}

inline __m128i load(const unsigned char* p) {
  return _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
}

}  // namespace

bool pclmul_available() {
  return __builtin_cpu_supports("pclmul") && __builtin_cpu_supports("sse4.1");
}

uint32_t pclmul(const void* data, size_t n, uint32_t crc) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  if (n < 64) return slicing16(p, n, crc);
  uint32_t c = ~crc;

  __m128i x0 = _mm_xor_si128(load(p), _mm_cvtsi32_si128(static_cast<int>(c)));
  __m128i x1 = load(p + 16), x2 = load(p + 32), x3 = load(p + 48);
  p += 64;
  n -= 64;
  const __m128i k12 = _mm_set_epi64x(kK2, kK1);
  while (n >= 64) {
    x0 = fold(x0, k12, load(p));
    x1 = fold(x1, k12, load(p + 16));
    x2 = fold(x2, k12, load(p + 32));
    x3 = fold(x3, k12, load(p + 48));
    p += 64;
    n -= 64;
  }
  const __m128i k34 = _mm_set_epi64x(kK4, kK3);
  __m128i x = fold(x0, k34, x1);
  x = fold(x, k34, x2);
  x = fold(x, k34, x3);
  while (n >= 16) {
    x = fold(x, k34, load(p));
    p += 16;
    n -= 16;
  }

  // 128 -> 64 bits: the low half times k4, added to the high half.
  x = _mm_xor_si128(_mm_srli_si128(x, 8), _mm_clmulepi64_si128(x, k34, 0x10));
  // 64 -> 32 bits (the fold also appends the 32 zero bits the CRC definition implies).
  const __m128i mask32 = _mm_set_epi32(0, 0, 0, -1);
  const __m128i k5 = _mm_set_epi64x(0, kK5);
  x = _mm_xor_si128(_mm_srli_si128(x, 4), _mm_clmulepi64_si128(_mm_and_si128(x, mask32), k5, 0x00));
  // Barrett reduction to 32 bits.
  const __m128i poly_mu = _mm_set_epi64x(kMu, kPoly);
  __m128i t = _mm_clmulepi64_si128(_mm_and_si128(x, mask32), poly_mu, 0x10);
  t = _mm_clmulepi64_si128(_mm_and_si128(t, mask32), poly_mu, 0x00);
  x = _mm_xor_si128(x, t);
  c = static_cast<uint32_t>(_mm_extract_epi32(x, 1));

  return slicing16(p, n, ~c);
}

}  // namespace dvr::crc32_impl
