// AVX2 attention: attention_simd.h over 8-lane vectors. Scores in tiles of 4 query rows x 16
// keys, p V in tiles of 4 rows x 16 values of d (8 accumulators each).
#include <immintrin.h>

#include "kernels/attention/attention_simd.h"
#include "kernels/math/math_avx2.h"

namespace dvr {

namespace {

struct Avx2 {
  using V = __m256;
  static constexpr int W = 8;
  static constexpr int kScoreRows = 4, kScoreVecs = 2;
  static constexpr int kPvRows = 4, kPvVecs = 2;
  static V load(const float* p) { return _mm256_loadu_ps(p); }
  static void store(float* p, V v) { _mm256_storeu_ps(p, v); }
  static V zero() { return _mm256_setzero_ps(); }
  static V splat(float f) { return _mm256_set1_ps(f); }
  static V fmadd(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
  static V mul(V a, V b) { return _mm256_mul_ps(a, b); }
  static V add(V a, V b) { return _mm256_add_ps(a, b); }
  static V sub(V a, V b) { return _mm256_sub_ps(a, b); }
  static V max(V a, V b) { return _mm256_max_ps(a, b); }
  static V exp(V a) { return math::exp_f32x8(a); }
  static float lane_max(V v) {
    __m128 m4 = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    m4 = _mm_max_ps(m4, _mm_movehl_ps(m4, m4));
    return _mm_cvtss_f32(_mm_max_ss(m4, _mm_shuffle_ps(m4, m4, 1)));
  }
  static float lane_halving_sum(V v) {
    __m128 s4 = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    s4 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
    return _mm_cvtss_f32(_mm_add_ss(s4, _mm_shuffle_ps(s4, s4, 1)));
  }
};

}  // namespace

void mha_avx2(const MhaArgs& args, ThreadSlice ts) { attention_simd::mha<Avx2>(args, ts); }

void flash_attention_avx2(const FlashAttentionArgs& args, ThreadSlice ts) {
  attention_simd::flash_attention<Avx2>(args, ts);
}

}  // namespace dvr
