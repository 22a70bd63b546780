// Reference rope: the per-pair arithmetic of rope.h, one pair at a time.
#include <cmath>

#include "kernels/elementwise/rope.h"

namespace dvr {

void rope_scalar(const RopeArgs& a, ThreadSlice ts) {
  const Range tokens = split_range(a.tokens, ts);
  const int64_t half = a.head_dim / 2;
  for (int64_t t = tokens.begin; t < tokens.end; ++t) {
    const float* c = a.cos_table + static_cast<int64_t>(a.positions[t]) * half;
    const float* s = a.sin_table + static_cast<int64_t>(a.positions[t]) * half;
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* x = a.x + t * a.ldx + h * a.head_dim;
      float* y = a.y + t * a.ldy + h * a.head_dim;
      for (int64_t i = 0; i < half; ++i) {
        const float x1 = x[i], x2 = x[i + half];
        y[i] = std::fma(x1, c[i], -(x2 * s[i]));
        y[i + half] = std::fma(x2, c[i], x1 * s[i]);
      }
    }
  }
}

}  // namespace dvr
