// AVX-512 attention: attention_simd.h over 16-lane vectors. Scores in tiles of 4 query rows x 64
// keys, p V in tiles of 4 rows x 64 values of d (16 accumulators each; measured faster than
// 4 x 32 at the LLM and CLIP shapes once the values are read contiguously).
#include <immintrin.h>

#include "kernels/attention/attention_simd.h"
#include "kernels/math/math_avx512.h"

namespace dvr {

namespace {

struct Avx512 {
  using V = __m512;
  static constexpr int W = 16;
  static constexpr int kScoreRows = 4, kScoreVecs = 4;
  static constexpr int kPvRows = 4, kPvVecs = 4;
  static V load(const float* p) { return _mm512_loadu_ps(p); }
  static void store(float* p, V v) { _mm512_storeu_ps(p, v); }
  static V zero() { return _mm512_setzero_ps(); }
  static V splat(float f) { return _mm512_set1_ps(f); }
  static V fmadd(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
  static V mul(V a, V b) { return _mm512_mul_ps(a, b); }
  static V add(V a, V b) { return _mm512_add_ps(a, b); }
  static V sub(V a, V b) { return _mm512_sub_ps(a, b); }
  static V max(V a, V b) { return _mm512_max_ps(a, b); }
  static V exp(V a) { return math::exp_f32x16(a); }
  static float lane_max(V v) {
    const __m256 m8 = _mm256_max_ps(_mm512_castps512_ps256(v), _mm512_extractf32x8_ps(v, 1));
    __m128 m4 = _mm_max_ps(_mm256_castps256_ps128(m8), _mm256_extractf128_ps(m8, 1));
    m4 = _mm_max_ps(m4, _mm_movehl_ps(m4, m4));
    return _mm_cvtss_f32(_mm_max_ss(m4, _mm_shuffle_ps(m4, m4, 1)));
  }
  static float lane_halving_sum(V v) {
    const __m256 s8 = _mm256_add_ps(_mm512_castps512_ps256(v), _mm512_extractf32x8_ps(v, 1));
    __m128 s4 = _mm_add_ps(_mm256_castps256_ps128(s8), _mm256_extractf128_ps(s8, 1));
    s4 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
    return _mm_cvtss_f32(_mm_add_ss(s4, _mm_shuffle_ps(s4, s4, 1)));
  }
};

}  // namespace

void mha_avx512(const MhaArgs& args, ThreadSlice ts) { attention_simd::mha<Avx512>(args, ts); }

void flash_attention_avx512(const FlashAttentionArgs& args, ThreadSlice ts) {
  attention_simd::flash_attention<Avx512>(args, ts);
}

}  // namespace dvr
