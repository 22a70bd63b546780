// AVX-VNNI probe: 256-bit VEX-encoded vpdpbusd.
#include <immintrin.h>

#include "bench/peak_probes.h"

namespace dvr::bench::probe {

namespace {
volatile int g_sink_i32;
}  // namespace

// 12 independent accumulators, each taking 32 u8 x s8 multiply-adds per instruction. The loop body
// is written in assembly: with intrinsics GCC 12 copies the accumulators through the stack.
double int8_dpbusd_avx_vnni(int64_t iters) {
  const __m256i a = _mm256_set1_epi8(3);
  const __m256i b = _mm256_set1_epi8(-2);
  __m256i c0 = _mm256_set1_epi32(0), c1 = c0, c2 = c0, c3 = c0, c4 = c0, c5 = c0, c6 = c0, c7 = c0,
          c8 = c0, c9 = c0, c10 = c0, c11 = c0;
  for (int64_t i = 0; i < iters; ++i) {
    __asm__(
        "%{vex%} vpdpbusd %[b], %[a], %[c0]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c1]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c2]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c3]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c4]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c5]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c6]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c7]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c8]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c9]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c10]\n\t"
        "%{vex%} vpdpbusd %[b], %[a], %[c11]\n\t"
        : [c0] "+x"(c0), [c1] "+x"(c1), [c2] "+x"(c2), [c3] "+x"(c3), [c4] "+x"(c4), [c5] "+x"(c5),
          [c6] "+x"(c6), [c7] "+x"(c7), [c8] "+x"(c8), [c9] "+x"(c9), [c10] "+x"(c10),
          [c11] "+x"(c11)
        : [a] "x"(a), [b] "x"(b));
  }
  const __m256i s = _mm256_add_epi32(
      _mm256_add_epi32(_mm256_add_epi32(_mm256_add_epi32(c0, c1), _mm256_add_epi32(c2, c3)),
                       _mm256_add_epi32(_mm256_add_epi32(c4, c5), _mm256_add_epi32(c6, c7))),
      _mm256_add_epi32(_mm256_add_epi32(c8, c9), _mm256_add_epi32(c10, c11)));
  g_sink_i32 = _mm256_cvtsi256_si32(s);
  return static_cast<double>(iters) * 12 * 32 * 2;
}

}  // namespace dvr::bench::probe
