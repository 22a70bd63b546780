// NEON attention: attention_simd.h over 4-lane vectors. Scores in tiles of 4 query rows x 16
// keys, p V in tiles of 4 rows x 16 values of d (16 accumulators each).
#include <arm_neon.h>

#include "kernels/attention/attention_simd.h"
#include "kernels/math/math_neon.h"

namespace dvr {

namespace {

struct Neon {
  using V = float32x4_t;
  static constexpr int W = 4;
  static constexpr int kScoreRows = 4, kScoreVecs = 4;
  static constexpr int kPvRows = 4, kPvVecs = 4;
  static V load(const float* p) { return vld1q_f32(p); }
  static void store(float* p, V v) { vst1q_f32(p, v); }
  static V zero() { return vdupq_n_f32(0.0f); }
  static V splat(float f) { return vdupq_n_f32(f); }
  static V fmadd(V a, V b, V c) { return vfmaq_f32(c, a, b); }
  static V mul(V a, V b) { return vmulq_f32(a, b); }
  static V add(V a, V b) { return vaddq_f32(a, b); }
  static V sub(V a, V b) { return vsubq_f32(a, b); }
  static V max(V a, V b) { return vmaxq_f32(a, b); }
  static V exp(V a) { return math::exp_f32x4(a); }
  static float lane_max(V v) { return vmaxvq_f32(v); }
  static float lane_halving_sum(V v) {
    const float32x2_t s2 = vadd_f32(vget_low_f32(v), vget_high_f32(v));  // lanes j + j + 2
    return vget_lane_f32(s2, 0) + vget_lane_f32(s2, 1);
  }
};

}  // namespace

void mha_neon(const MhaArgs& args, ThreadSlice ts) { attention_simd::mha<Neon>(args, ts); }

void flash_attention_neon(const FlashAttentionArgs& args, ThreadSlice ts) {
  attention_simd::flash_attention<Neon>(args, ts);
}

}  // namespace dvr
