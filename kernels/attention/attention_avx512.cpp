// AVX-512 attention: attention_simd.h over 16-lane vectors. Scores in tiles of 4 query rows x 32
// keys, p V in tiles of 4 rows x 32 values of d (8 accumulators each; 32 fits the model's
// 32-wide heads).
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
};

}  // namespace

void mha_avx512(const MhaArgs& args, ThreadSlice ts) { attention_simd::mha<Avx512>(args, ts); }

void flash_attention_avx512(const FlashAttentionArgs& args, ThreadSlice ts) {
  attention_simd::flash_attention<Avx512>(args, ts);
}

}  // namespace dvr
