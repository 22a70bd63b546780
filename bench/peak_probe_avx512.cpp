// AVX-512 probes: 512-bit FMA, 512-bit VNNI vpdpbusd and the qgemm AVX-512 tile ceilings.
// GCC 12 reports the self-initialised _mm512_undefined_ps() inside its own conversion intrinsics
// (here and in the tile of peak_probe_tile.h).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

#include <immintrin.h>

#include "bench/peak_probe_tile.h"
#include "bench/peak_probes.h"

namespace dvr::bench::probe {

namespace {
volatile float g_sink_f32;
volatile int g_sink_i32;

// One 4-k group of one row: its 4 codes broadcast, 4 vpdpbusd with the weight vectors w0..w3.
// clang-format off
#define DVR_DPBUSD_ROW(row, off)                \
  "vpbroadcastd " off "(%[x]), %[a]\n\t"        \
  "vpdpbusd %[a], %[w0], %[s" row "0]\n\t"      \
  "vpdpbusd %[a], %[w1], %[s" row "1]\n\t"      \
  "vpdpbusd %[a], %[w2], %[s" row "2]\n\t"      \
  "vpdpbusd %[a], %[w3], %[s" row "3]\n\t"

// q4_0: weight vector v at byte `off` split into low nibbles (w v) and high nibbles (h v); one
// row's low and high codes (at x and x + 16) times the 4 vectors.
#define DVR_NIBBLES(v, off)                     \
  "vmovdqu64 " off "(%[w]), %[h" v "]\n\t"       \
  "vpandd %[low4], %[h" v "], %[w" v "]\n\t"     \
  "vpsrlw $4, %[h" v "], %[h" v "]\n\t"          \
  "vpandd %[low4], %[h" v "], %[h" v "]\n\t"
#define DVR_NIBBLE_ROW                  \
  "vpbroadcastd (%[x]), %[a]\n\t"       \
  "vpbroadcastd 16(%[x]), %[b]\n\t"     \
  "vpdpbusd %[a], %[w0], %[s0]\n\t"     \
  "vpdpbusd %[b], %[h0], %[s0]\n\t"     \
  "vpdpbusd %[a], %[w1], %[s1]\n\t"     \
  "vpdpbusd %[b], %[h1], %[s1]\n\t"     \
  "vpdpbusd %[a], %[w2], %[s2]\n\t"     \
  "vpdpbusd %[b], %[h2], %[s2]\n\t"     \
  "vpdpbusd %[a], %[w3], %[s3]\n\t"     \
  "vpdpbusd %[b], %[h3], %[s3]\n\t"
// clang-format on
}  // namespace

// 24 chains of acc = acc * 0.999999 + 1e-7 in zmm registers (32 available).
double fp32_fma_avx512(int64_t iters) {
  constexpr int kChains = 24;
  const __m512 mul = _mm512_set1_ps(0.999999f);
  const __m512 add = _mm512_set1_ps(1e-7f);
  __m512 acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = _mm512_set1_ps(0.01f * static_cast<float>(j + 1));
  for (int64_t i = 0; i < iters; ++i) {
#pragma GCC unroll 24
    for (int j = 0; j < kChains; ++j) acc[j] = _mm512_fmadd_ps(acc[j], mul, add);
  }
  __m512 s = acc[0];
  for (int j = 1; j < kChains; ++j) s = _mm512_add_ps(s, acc[j]);
  alignas(64) float lanes[16];
  _mm512_store_ps(lanes, s);
  g_sink_f32 = lanes[0];
  return static_cast<double>(iters) * kChains * 16 * 2;
}

// 24 independent accumulators, each taking 64 u8 x s8 multiply-adds per instruction. The loop body
// is written in assembly: with intrinsics GCC 12 copies the accumulators through the stack.
double int8_dpbusd_avx512(int64_t iters) {
  const __m512i a = _mm512_set1_epi8(3);
  const __m512i b = _mm512_set1_epi8(-2);
  __m512i c0 = _mm512_setzero_si512(), c1 = c0, c2 = c0, c3 = c0, c4 = c0, c5 = c0, c6 = c0,
          c7 = c0, c8 = c0, c9 = c0, c10 = c0, c11 = c0, c12 = c0, c13 = c0, c14 = c0, c15 = c0,
          c16 = c0, c17 = c0, c18 = c0, c19 = c0, c20 = c0, c21 = c0, c22 = c0, c23 = c0;
  for (int64_t i = 0; i < iters; ++i) {
    // Two statements of 12: an asm statement takes at most 30 operands.
    __asm__(
        "vpdpbusd %[b], %[a], %[c0]\n\t"
        "vpdpbusd %[b], %[a], %[c1]\n\t"
        "vpdpbusd %[b], %[a], %[c2]\n\t"
        "vpdpbusd %[b], %[a], %[c3]\n\t"
        "vpdpbusd %[b], %[a], %[c4]\n\t"
        "vpdpbusd %[b], %[a], %[c5]\n\t"
        "vpdpbusd %[b], %[a], %[c6]\n\t"
        "vpdpbusd %[b], %[a], %[c7]\n\t"
        "vpdpbusd %[b], %[a], %[c8]\n\t"
        "vpdpbusd %[b], %[a], %[c9]\n\t"
        "vpdpbusd %[b], %[a], %[c10]\n\t"
        "vpdpbusd %[b], %[a], %[c11]\n\t"
        : [c0] "+v"(c0), [c1] "+v"(c1), [c2] "+v"(c2), [c3] "+v"(c3), [c4] "+v"(c4), [c5] "+v"(c5),
          [c6] "+v"(c6), [c7] "+v"(c7), [c8] "+v"(c8), [c9] "+v"(c9), [c10] "+v"(c10),
          [c11] "+v"(c11)
        : [a] "v"(a), [b] "v"(b));
    __asm__(
        "vpdpbusd %[b], %[a], %[c12]\n\t"
        "vpdpbusd %[b], %[a], %[c13]\n\t"
        "vpdpbusd %[b], %[a], %[c14]\n\t"
        "vpdpbusd %[b], %[a], %[c15]\n\t"
        "vpdpbusd %[b], %[a], %[c16]\n\t"
        "vpdpbusd %[b], %[a], %[c17]\n\t"
        "vpdpbusd %[b], %[a], %[c18]\n\t"
        "vpdpbusd %[b], %[a], %[c19]\n\t"
        "vpdpbusd %[b], %[a], %[c20]\n\t"
        "vpdpbusd %[b], %[a], %[c21]\n\t"
        "vpdpbusd %[b], %[a], %[c22]\n\t"
        "vpdpbusd %[b], %[a], %[c23]\n\t"
        : [c12] "+v"(c12), [c13] "+v"(c13), [c14] "+v"(c14), [c15] "+v"(c15), [c16] "+v"(c16),
          [c17] "+v"(c17), [c18] "+v"(c18), [c19] "+v"(c19), [c20] "+v"(c20), [c21] "+v"(c21),
          [c22] "+v"(c22), [c23] "+v"(c23)
        : [a] "v"(a), [b] "v"(b));
  }
  const __m512i all[24] = {c0,  c1,  c2,  c3,  c4,  c5,  c6,  c7,  c8,  c9,  c10, c11,
                           c12, c13, c14, c15, c16, c17, c18, c19, c20, c21, c22, c23};
  __m512i s = all[0];
  for (int j = 1; j < 24; ++j) s = _mm512_add_epi32(s, all[j]);
  alignas(64) int lanes[16];
  _mm512_store_si512(lanes, s);
  g_sink_i32 = lanes[0];
  return static_cast<double>(iters) * 24 * 64 * 2;
}

// q8_0: per group the 4 weight vectors are loaded and flipped to unsigned (xor 0x80), each row's 4
// codes broadcast, 12 vpdpbusd.
double q8_0_tile_avx512(int64_t iters) {
  const __m512i flip = _mm512_set1_epi8(static_cast<char>(0x80));
  g_sink_f32 = run_tile<TileAvx512>(iters, 128, [flip](const TileOperands& t, __m512i(&s)[3][4]) {
#pragma GCC unroll 8
    for (int g = 0; g < 8; ++g) {
      __m512i w0, w1, w2, w3, a;
      // Two statements: an asm statement takes at most 30 operands, and "+" counts twice.
      __asm__(
          "vpxord (%[w]), %[flip], %[w0]\n\t"
          "vpxord 512(%[w]), %[flip], %[w1]\n\t"
          "vpxord 1024(%[w]), %[flip], %[w2]\n\t"
          "vpxord 1536(%[w]), %[flip], %[w3]\n\t"  //
          DVR_DPBUSD_ROW("0", "0") DVR_DPBUSD_ROW("1", "64")
          : [s00] "+v"(s[0][0]), [s01] "+v"(s[0][1]), [s02] "+v"(s[0][2]), [s03] "+v"(s[0][3]),
            [s10] "+v"(s[1][0]), [s11] "+v"(s[1][1]), [s12] "+v"(s[1][2]), [s13] "+v"(s[1][3]),
            [w0] "=&v"(w0), [w1] "=&v"(w1), [w2] "=&v"(w2), [w3] "=&v"(w3), [a] "=&v"(a)
          : [w] "r"(t.w + 64 * g), [x] "r"(t.x + 4 * g), [flip] "v"(flip), [wm] "m"(t.w),
            [xm] "m"(t.x));
      __asm__(DVR_DPBUSD_ROW("2", "128")
              : [s20] "+v"(s[2][0]), [s21] "+v"(s[2][1]), [s22] "+v"(s[2][2]), [s23] "+v"(s[2][3]),
                [a] "=&v"(a)
              : [w0] "v"(w0), [w1] "v"(w1), [w2] "v"(w2), [w3] "v"(w3), [x] "r"(t.x + 4 * g),
                [wm] "m"(t.w), [xm] "m"(t.x));
    }
  });
  return static_cast<double>(iters) * 3 * 4 * 16 * 32 * 2;
}

// q4_0: per 4-k pair of groups the 4 weight vectors are loaded and split into low and high nibbles
// (and, shift, and), each row's low and high codes broadcast, 24 vpdpbusd.
double q4_0_tile_avx512(int64_t iters) {
  const __m512i low4 = _mm512_set1_epi8(0x0f);
  g_sink_f32 = run_tile<TileAvx512>(iters, 8, [low4](const TileOperands& t, __m512i(&s)[3][4]) {
#pragma GCC unroll 4
    for (int c = 0; c < 4; ++c) {
      __m512i w0, w1, w2, w3, h0, h1, h2, h3, a, b;
      __asm__(DVR_NIBBLES("0", "0") DVR_NIBBLES("1", "256") DVR_NIBBLES("2", "512")
                  DVR_NIBBLES("3", "768")
              : [w0] "=&v"(w0), [w1] "=&v"(w1), [w2] "=&v"(w2), [w3] "=&v"(w3), [h0] "=&v"(h0),
                [h1] "=&v"(h1), [h2] "=&v"(h2), [h3] "=&v"(h3)
              : [w] "r"(t.w + 64 * c), [low4] "v"(low4), [wm] "m"(t.w), [xm] "m"(t.x));
      // One statement per row: an asm statement takes at most 30 operands.
#pragma GCC unroll 3
      for (int r = 0; r < 3; ++r) {
        __asm__(DVR_NIBBLE_ROW
                : [s0] "+v"(s[r][0]), [s1] "+v"(s[r][1]), [s2] "+v"(s[r][2]), [s3] "+v"(s[r][3]),
                  [a] "=&v"(a), [b] "=&v"(b)
                : [w0] "v"(w0), [w1] "v"(w1), [w2] "v"(w2), [w3] "v"(w3), [h0] "v"(h0),
                  [h1] "v"(h1), [h2] "v"(h2), [h3] "v"(h3), [x] "r"(t.x + 64 * r + 4 * c),
                  [wm] "m"(t.w), [xm] "m"(t.x));
      }
    }
  });
  return static_cast<double>(iters) * 3 * 4 * 16 * 32 * 2;
}

#undef DVR_DPBUSD_ROW
#undef DVR_NIBBLES
#undef DVR_NIBBLE_ROW

}  // namespace dvr::bench::probe
