// NEON rope: 4 pairs at a time, the scalar reference's arithmetic per pair.
#include <arm_neon.h>

#include <cmath>

#include "kernels/elementwise/rope.h"

namespace dvr {

void rope_neon(const RopeArgs& a, ThreadSlice ts) {
  const Range tokens = split_range(a.tokens, ts);
  const int64_t half = a.head_dim / 2;
  for (int64_t t = tokens.begin; t < tokens.end; ++t) {
    const float* c = a.cos_table + static_cast<int64_t>(a.positions[t]) * half;
    const float* s = a.sin_table + static_cast<int64_t>(a.positions[t]) * half;
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* x = a.x + t * a.ldx + h * a.head_dim;
      float* y = a.y + t * a.ldy + h * a.head_dim;
      int64_t i = 0;
      for (; i + 4 <= half; i += 4) {
        const float32x4_t x1 = vld1q_f32(x + i), x2 = vld1q_f32(x + i + half);
        const float32x4_t vc = vld1q_f32(c + i), vs = vld1q_f32(s + i);
        vst1q_f32(y + i, vfmaq_f32(vnegq_f32(vmulq_f32(x2, vs)), x1, vc));
        vst1q_f32(y + i + half, vfmaq_f32(vmulq_f32(x1, vs), x2, vc));
      }
      for (; i < half; ++i) {
        const float x1 = x[i], x2 = x[i + half];
        y[i] = std::fma(x1, c[i], -(x2 * s[i]));
        y[i + half] = std::fma(x2, c[i], x1 * s[i]);
      }
    }
  }
}

}  // namespace dvr
