// AVX2 probes: 256-bit FMA, the pre-VNNI int8 dot-product sequence and the q8_0 AVX2 tile ceiling.
#include <immintrin.h>

#include "bench/peak_probe_tile.h"
#include "bench/peak_probes.h"

namespace dvr::bench::probe {

namespace {
volatile float g_sink_f32;
volatile int g_sink_i32;
}  // namespace

// 12 chains of acc = acc * 0.999999 + 1e-7: 12 independent FMAs per iteration, two vector
// registers for the constants, values stay normal (they converge to 0.1).
double fp32_fma_avx2(int64_t iters) {
  constexpr int kChains = 12;
  const __m256 mul = _mm256_set1_ps(0.999999f);
  const __m256 add = _mm256_set1_ps(1e-7f);
  __m256 acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = _mm256_set1_ps(0.01f * static_cast<float>(j + 1));
  for (int64_t i = 0; i < iters; ++i) {
#pragma GCC unroll 12
    for (int j = 0; j < kChains; ++j) acc[j] = _mm256_fmadd_ps(acc[j], mul, add);
  }
  __m256 s = acc[0];
  for (int j = 1; j < kChains; ++j) s = _mm256_add_ps(s, acc[j]);
  g_sink_f32 = _mm256_cvtss_f32(s);
  return static_cast<double>(iters) * kChains * 8 * 2;
}

// u8 x s8 pairs -> s16 (vpmaddubsw), pairs of s16 -> s32 (vpmaddwd with ones), accumulate
// (vpaddd): 32 multiply-adds per step, 8 independent accumulators. The loop body is written in
// assembly so that the compiler neither hoists the loop-invariant products nor spills.
double int8_maddubs_avx2(int64_t iters) {
  const __m256i a = _mm256_set1_epi8(3);
  const __m256i b = _mm256_set1_epi8(-2);
  const __m256i ones = _mm256_set1_epi16(1);
  __m256i c0 = _mm256_setzero_si256(), c1 = c0, c2 = c0, c3 = c0, c4 = c0, c5 = c0, c6 = c0,
          c7 = c0;
  __m256i t0, t1;
  for (int64_t i = 0; i < iters; ++i) {
    __asm__(
        "vpmaddubsw %[b], %[a], %[t0]\n\t"
        "vpmaddwd %[ones], %[t0], %[t0]\n\t"
        "vpaddd %[t0], %[c0], %[c0]\n\t"
        "vpmaddubsw %[b], %[a], %[t1]\n\t"
        "vpmaddwd %[ones], %[t1], %[t1]\n\t"
        "vpaddd %[t1], %[c1], %[c1]\n\t"
        "vpmaddubsw %[b], %[a], %[t0]\n\t"
        "vpmaddwd %[ones], %[t0], %[t0]\n\t"
        "vpaddd %[t0], %[c2], %[c2]\n\t"
        "vpmaddubsw %[b], %[a], %[t1]\n\t"
        "vpmaddwd %[ones], %[t1], %[t1]\n\t"
        "vpaddd %[t1], %[c3], %[c3]\n\t"
        "vpmaddubsw %[b], %[a], %[t0]\n\t"
        "vpmaddwd %[ones], %[t0], %[t0]\n\t"
        "vpaddd %[t0], %[c4], %[c4]\n\t"
        "vpmaddubsw %[b], %[a], %[t1]\n\t"
        "vpmaddwd %[ones], %[t1], %[t1]\n\t"
        "vpaddd %[t1], %[c5], %[c5]\n\t"
        "vpmaddubsw %[b], %[a], %[t0]\n\t"
        "vpmaddwd %[ones], %[t0], %[t0]\n\t"
        "vpaddd %[t0], %[c6], %[c6]\n\t"
        "vpmaddubsw %[b], %[a], %[t1]\n\t"
        "vpmaddwd %[ones], %[t1], %[t1]\n\t"
        "vpaddd %[t1], %[c7], %[c7]\n\t"
        : [c0] "+x"(c0), [c1] "+x"(c1), [c2] "+x"(c2), [c3] "+x"(c3), [c4] "+x"(c4), [c5] "+x"(c5),
          [c6] "+x"(c6), [c7] "+x"(c7), [t0] "=&x"(t0), [t1] "=&x"(t1)
        : [a] "x"(a), [b] "x"(b), [ones] "x"(ones));
  }
  const __m256i s =
      _mm256_add_epi32(_mm256_add_epi32(_mm256_add_epi32(c0, c1), _mm256_add_epi32(c2, c3)),
                       _mm256_add_epi32(_mm256_add_epi32(c4, c5), _mm256_add_epi32(c6, c7)));
  g_sink_i32 = _mm256_cvtsi256_si32(s);
  return static_cast<double>(iters) * 8 * 32 * 2;
}

// One 4-k group of one row: its 4 codes broadcast and their absolute values taken, then for each
// of the 2 weight vectors sign, maddubs, madd with ones and the int32 add.
// clang-format off
#define DVR_MADDUBS_ROW(row, off)                   \
  "vpbroadcastd " off "(%[x]), %[a]\n\t"            \
  "vpabsb %[a], %[b]\n\t"                           \
  "vpsignb %[a], %[w0], %[p0]\n\t"                  \
  "vpmaddubsw %[p0], %[b], %[p0]\n\t"               \
  "vpmaddwd %[ones], %[p0], %[p0]\n\t"              \
  "vpaddd %[p0], %[s" row "0], %[s" row "0]\n\t"    \
  "vpsignb %[a], %[w1], %[p1]\n\t"                  \
  "vpmaddubsw %[p1], %[b], %[p1]\n\t"               \
  "vpmaddwd %[ones], %[p1], %[p1]\n\t"              \
  "vpaddd %[p1], %[s" row "1], %[s" row "1]\n\t"
// clang-format on

// q8_0 on plain AVX2: per group the 2 weight vectors are loaded; per row the 4 codes are
// broadcast and their absolute values taken; per accumulator sign(w, x), maddubs(|x|, .), madd
// with ones and an int32 add: 4 instructions per 32 products where the peak loop has 3.
double q8_0_tile_avx2_maddubs(int64_t iters) {
  const __m256i ones = _mm256_set1_epi16(1);
  g_sink_f32 = run_tile<TileAvx2>(iters, 0, [ones](const TileOperands& t, __m256i(&s)[3][2]) {
#pragma GCC unroll 8
    for (int g = 0; g < 8; ++g) {
      __m256i w0, w1, a, b, p0, p1;
      __asm__(
          "vmovdqu (%[w]), %[w0]\n\t"
          "vmovdqu 32(%[w]), %[w1]\n\t"  //
          DVR_MADDUBS_ROW("0", "0") DVR_MADDUBS_ROW("1", "64") DVR_MADDUBS_ROW("2", "128")
          : [s00] "+x"(s[0][0]), [s01] "+x"(s[0][1]), [s10] "+x"(s[1][0]), [s11] "+x"(s[1][1]),
            [s20] "+x"(s[2][0]), [s21] "+x"(s[2][1]), [w0] "=&x"(w0), [w1] "=&x"(w1), [a] "=&x"(a),
            [b] "=&x"(b), [p0] "=&x"(p0), [p1] "=&x"(p1)
          : [w] "r"(t.w + 64 * g), [x] "r"(t.x + 4 * g), [ones] "x"(ones), [wm] "m"(t.w),
            [xm] "m"(t.x));
    }
  });
  return static_cast<double>(iters) * 3 * 2 * 8 * 32 * 2;
}

#undef DVR_MADDUBS_ROW

}  // namespace dvr::bench::probe
