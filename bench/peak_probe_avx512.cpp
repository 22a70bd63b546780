// AVX-512 probes: 512-bit FMA and 512-bit VNNI vpdpbusd.
#include <immintrin.h>

#include "bench/peak_probes.h"

namespace dvr::bench::probe {

namespace {
volatile float g_sink_f32;
volatile int g_sink_i32;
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

}  // namespace dvr::bench::probe
