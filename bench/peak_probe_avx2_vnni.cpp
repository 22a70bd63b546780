// AVX-VNNI probes: 256-bit VEX-encoded vpdpbusd and the q8_0 AVX-VNNI tile ceiling.
#include <immintrin.h>

#include "bench/peak_probe_tile.h"
#include "bench/peak_probes.h"

namespace dvr::bench::probe {

namespace {
volatile float g_sink_f32;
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

// One 4-k group of one row: its 4 codes broadcast, 2 vpdpbusd with the weight vectors w0, w1.
// clang-format off
#define DVR_VNNI_ROW(row, off)                          \
  "vpbroadcastd " off "(%[x]), %[a]\n\t"                \
  "%{vex%} vpdpbusd %[a], %[w0], %[s" row "0]\n\t"      \
  "%{vex%} vpdpbusd %[a], %[w1], %[s" row "1]\n\t"
// clang-format on

// q8_0 with AVX-VNNI: per group the 2 weight vectors are loaded and flipped to unsigned (xor
// 0x80), each row's 4 codes broadcast, 6 vpdpbusd.
double q8_0_tile_avx_vnni(int64_t iters) {
  const __m256i flip = _mm256_set1_epi8(static_cast<char>(0x80));
  g_sink_f32 = run_tile<TileAvx2>(iters, 128, [flip](const TileOperands& t, __m256i(&s)[3][2]) {
#pragma GCC unroll 8
    for (int g = 0; g < 8; ++g) {
      __m256i w0, w1, a;
      __asm__(
          "vpxor (%[w]), %[flip], %[w0]\n\t"
          "vpxor 32(%[w]), %[flip], %[w1]\n\t"  //
          DVR_VNNI_ROW("0", "0") DVR_VNNI_ROW("1", "64") DVR_VNNI_ROW("2", "128")
          : [s00] "+x"(s[0][0]), [s01] "+x"(s[0][1]), [s10] "+x"(s[1][0]), [s11] "+x"(s[1][1]),
            [s20] "+x"(s[2][0]), [s21] "+x"(s[2][1]), [w0] "=&x"(w0), [w1] "=&x"(w1), [a] "=&x"(a)
          : [w] "r"(t.w + 64 * g), [x] "r"(t.x + 4 * g), [flip] "x"(flip), [wm] "m"(t.w),
            [xm] "m"(t.x));
    }
  });
  return static_cast<double>(iters) * 3 * 2 * 8 * 32 * 2;
}

#undef DVR_VNNI_ROW

}  // namespace dvr::bench::probe
