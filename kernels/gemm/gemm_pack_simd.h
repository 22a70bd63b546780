#pragma once
// Register transposes for packing A blocks into the k-major micro-panels of gemm_f32_blocked.h
// (data movement only: the packed values, and so every result, are those of the plain loops).
// Compiled into whichever file includes it, with that file's ISA flags: 8 x 8 blocks with AVX2,
// 4 x 4 with NEON (kPackBlock, transpose_block, DVR_PACK_TRANSPOSE defined); elsewhere the callers
// keep their plain loops.
#include <cstdint>
#if defined(__AVX2__)
#include <immintrin.h>
#define DVR_PACK_TRANSPOSE 1
#elif defined(__ARM_NEON) && defined(__aarch64__)
#include <arm_neon.h>
#define DVR_PACK_TRANSPOSE 1
#endif

namespace dvr {
namespace {

#if defined(__AVX2__)
// d[t * ld + r] = s[r][j + t] for t < 8, r < n (1..8): the 8 x 8 block of rows s[0..7] at j,
// transposed (rows past n are read, from valid memory, and not stored).
inline void transpose8x8(const float* const* s, int64_t j, float* d, int64_t ld, int n) {
  const __m256 r0 = _mm256_loadu_ps(s[0] + j), r1 = _mm256_loadu_ps(s[1] + j);
  const __m256 r2 = _mm256_loadu_ps(s[2] + j), r3 = _mm256_loadu_ps(s[3] + j);
  const __m256 r4 = _mm256_loadu_ps(s[4] + j), r5 = _mm256_loadu_ps(s[5] + j);
  const __m256 r6 = _mm256_loadu_ps(s[6] + j), r7 = _mm256_loadu_ps(s[7] + j);
  const __m256 t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpackhi_ps(r0, r1);
  const __m256 t2 = _mm256_unpacklo_ps(r2, r3), t3 = _mm256_unpackhi_ps(r2, r3);
  const __m256 t4 = _mm256_unpacklo_ps(r4, r5), t5 = _mm256_unpackhi_ps(r4, r5);
  const __m256 t6 = _mm256_unpacklo_ps(r6, r7), t7 = _mm256_unpackhi_ps(r6, r7);
  const __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
  const __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
  const __m256 u4 = _mm256_shuffle_ps(t4, t6, 0x44), u5 = _mm256_shuffle_ps(t4, t6, 0xEE);
  const __m256 u6 = _mm256_shuffle_ps(t5, t7, 0x44), u7 = _mm256_shuffle_ps(t5, t7, 0xEE);
  const __m256 o[8] = {_mm256_permute2f128_ps(u0, u4, 0x20), _mm256_permute2f128_ps(u1, u5, 0x20),
                       _mm256_permute2f128_ps(u2, u6, 0x20), _mm256_permute2f128_ps(u3, u7, 0x20),
                       _mm256_permute2f128_ps(u0, u4, 0x31), _mm256_permute2f128_ps(u1, u5, 0x31),
                       _mm256_permute2f128_ps(u2, u6, 0x31), _mm256_permute2f128_ps(u3, u7, 0x31)};
  if (n == 8) {
    for (int t = 0; t < 8; ++t) _mm256_storeu_ps(d + t * ld, o[t]);
  } else {
    const __m256i mask =
        _mm256_cmpgt_epi32(_mm256_set1_epi32(n), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    for (int t = 0; t < 8; ++t) _mm256_maskstore_ps(d + t * ld, mask, o[t]);
  }
}
constexpr int kPackBlock = 8;
inline void transpose_block(const float* const* s, int64_t j, float* d, int64_t ld, int n) {
  transpose8x8(s, j, d, ld, n);
}
#elif defined(__ARM_NEON) && defined(__aarch64__)
// d[t * ld + r] = s[r][j + t] for t < 4, r < n (1..4) (rows past n are read, not stored).
inline void transpose4x4(const float* const* s, int64_t j, float* d, int64_t ld, int n) {
  const float32x4_t r0 = vld1q_f32(s[0] + j), r1 = vld1q_f32(s[1] + j);
  const float32x4_t r2 = vld1q_f32(s[2] + j), r3 = vld1q_f32(s[3] + j);
  const float64x2_t t0 = vreinterpretq_f64_f32(vtrn1q_f32(r0, r1));  // r0[0] r1[0] r0[2] r1[2]
  const float64x2_t t1 = vreinterpretq_f64_f32(vtrn2q_f32(r0, r1));  // r0[1] r1[1] r0[3] r1[3]
  const float64x2_t t2 = vreinterpretq_f64_f32(vtrn1q_f32(r2, r3));
  const float64x2_t t3 = vreinterpretq_f64_f32(vtrn2q_f32(r2, r3));
  const float32x4_t o[4] = {vreinterpretq_f32_f64(vtrn1q_f64(t0, t2)),
                            vreinterpretq_f32_f64(vtrn1q_f64(t1, t3)),
                            vreinterpretq_f32_f64(vtrn2q_f64(t0, t2)),
                            vreinterpretq_f32_f64(vtrn2q_f64(t1, t3))};
  if (n == 4) {
    for (int t = 0; t < 4; ++t) vst1q_f32(d + t * ld, o[t]);
  } else {
    for (int t = 0; t < 4; ++t) {
      float lanes[4];
      vst1q_f32(lanes, o[t]);
      for (int r = 0; r < n; ++r) d[t * ld + r] = lanes[r];
    }
  }
}
constexpr int kPackBlock = 4;
inline void transpose_block(const float* const* s, int64_t j, float* d, int64_t ld, int n) {
  transpose4x4(s, j, d, ld, n);
}
#endif

}  // namespace
}  // namespace dvr
