// AVX2 (vpmaddubsw) qgemm for q8_0 and q4_0 weights, and the x86 activation quantiser (serves every
// x86 level: it is memory bound and already exact). Tiles: kernels/qgemm/qgemm_avx2_tiles.h.
#include <immintrin.h>

#include <cstring>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_avx2_tiles.h"
#include "kernels/qgemm/qgemm_tiles.h"

namespace dvr {

void quantize_q8_rows_avx2(const QuantizeQ8RowsArgs& a, ThreadSlice ts) {
  const int64_t nb = a.K / kQBlock, stride = q8_rows_stride(a.K);
  const Range rows = split_range(a.M, ts);
  const __m256 abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  const __m256 lo = _mm256_set1_ps(-127.0f), hi = _mm256_set1_ps(127.0f);
  // packs interleaves the 128-bit halves; this restores row order.
  const __m256i order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
  for (int64_t m = rows.begin; m < rows.end; ++m) {
    const float* x = a.x + m * a.ldx;
    uint8_t* rec = a.out + m * stride;
    for (int64_t b = 0; b < nb; ++b) {
      __m256 v[4];
      for (int i = 0; i < 4; ++i) v[i] = _mm256_loadu_ps(x + b * kQBlock + 8 * i);
      __m256 mx = _mm256_max_ps(
          _mm256_max_ps(_mm256_and_ps(v[0], abs_mask), _mm256_and_ps(v[1], abs_mask)),
          _mm256_max_ps(_mm256_and_ps(v[2], abs_mask), _mm256_and_ps(v[3], abs_mask)));
      __m128 m4 = _mm_max_ps(_mm256_castps256_ps128(mx), _mm256_extractf128_ps(mx, 1));
      m4 = _mm_max_ps(m4, _mm_movehl_ps(m4, m4));
      m4 = _mm_max_ss(m4, _mm_shuffle_ps(m4, m4, 1));
      const float d = _mm_cvtss_f32(m4) / 127.0f;
      int32_t sum = 0;
      __m256i codes = _mm256_setzero_si256();
      if (d != 0.0f) {
        const __m256 dv = _mm256_set1_ps(d);
        __m256i q[4];
        for (int i = 0; i < 4; ++i) {
          // max_ps returns its second operand when the first is NaN: a NaN becomes -127.
          const __m256 y = _mm256_min_ps(_mm256_max_ps(_mm256_div_ps(v[i], dv), lo), hi);
          q[i] = _mm256_cvtps_epi32(y);  // round half to even (default MXCSR)
        }
        __m256i s8 = _mm256_add_epi32(_mm256_add_epi32(q[0], q[1]), _mm256_add_epi32(q[2], q[3]));
        __m128i s4 = _mm_add_epi32(_mm256_castsi256_si128(s8), _mm256_extracti128_si256(s8, 1));
        s4 = _mm_add_epi32(s4, _mm_shuffle_epi32(s4, 0x4e));
        s4 = _mm_add_epi32(s4, _mm_shuffle_epi32(s4, 0xb1));
        sum = _mm_cvtsi128_si32(s4);
        const __m256i packed =
            _mm256_packs_epi16(_mm256_packs_epi32(q[0], q[1]), _mm256_packs_epi32(q[2], q[3]));
        codes = _mm256_permutevar8x32_epi32(packed, order);
      }
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(rec + b * kQBlock), codes);
      std::memcpy(rec + a.K + 4 * b, &d, sizeof d);
      std::memcpy(rec + a.K + 4 * nb + 4 * b, &sum, sizeof sum);
    }
    std::memset(rec + a.K + 8 * nb, 0, static_cast<size_t>(stride - (a.K + 8 * nb)));
  }
}

void qgemm_q8_0_avx2(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<qgemm_detail::Avx2Tiles<QWeightType::q8_0, false>>(a, ts);
}

void qgemm_q4_0_avx2(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<qgemm_detail::Avx2Tiles<QWeightType::q4_0, false>>(a, ts);
}

}  // namespace dvr
