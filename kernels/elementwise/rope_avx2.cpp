// AVX2 rope: 8 pairs at a time, the scalar reference's arithmetic per pair.
#include <immintrin.h>

#include <cmath>

#include "kernels/elementwise/rope.h"

namespace dvr {

void rope_avx2(const RopeArgs& a, ThreadSlice ts) {
  const Range tokens = split_range(a.tokens, ts);
  const int64_t half = a.head_dim / 2;
  for (int64_t t = tokens.begin; t < tokens.end; ++t) {
    const float* c = a.cos_table + static_cast<int64_t>(a.positions[t]) * half;
    const float* s = a.sin_table + static_cast<int64_t>(a.positions[t]) * half;
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* x = a.x + t * a.ldx + h * a.head_dim;
      float* y = a.y + t * a.ldy + h * a.head_dim;
      int64_t i = 0;
      for (; i + 8 <= half; i += 8) {
        const __m256 x1 = _mm256_loadu_ps(x + i), x2 = _mm256_loadu_ps(x + i + half);
        const __m256 vc = _mm256_loadu_ps(c + i), vs = _mm256_loadu_ps(s + i);
        // fmsub(x1, c, x2 s) == fma(x1, c, -(x2 s)): negation is exact.
        _mm256_storeu_ps(y + i, _mm256_fmsub_ps(x1, vc, _mm256_mul_ps(x2, vs)));
        _mm256_storeu_ps(y + i + half, _mm256_fmadd_ps(x2, vc, _mm256_mul_ps(x1, vs)));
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
