// AVX2 versions of elementwise.h: 8 lanes at a time, the short tail through the scalar
// functions (which return the same bits).
#include <immintrin.h>

#include <cmath>

#include "kernels/elementwise/elementwise.h"
#include "kernels/math/math_avx2.h"
#include "kernels/math/math_scalar.h"

namespace dvr {

namespace {

template <__m256 (*V)(__m256), float (*F)(float)>
void apply(const float* x, float* y, int64_t begin, int64_t end) {
  int64_t i = begin;
  for (; i + 16 <= end; i += 16) {
    const __m256 a = V(_mm256_loadu_ps(x + i));
    const __m256 b = V(_mm256_loadu_ps(x + i + 8));
    _mm256_storeu_ps(y + i, a);
    _mm256_storeu_ps(y + i + 8, b);
  }
  for (; i + 8 <= end; i += 8) _mm256_storeu_ps(y + i, V(_mm256_loadu_ps(x + i)));
  for (; i < end; ++i) y[i] = F(x[i]);
}

}  // namespace

void activation_avx2(const ActivationArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  switch (a.act) {
    case Activation::gelu:
      return apply<math::gelu_f32x8, math::gelu_f32>(a.x, a.y, r.begin, r.end);
    case Activation::quick_gelu:
      return apply<math::quick_gelu_f32x8, math::quick_gelu_f32>(a.x, a.y, r.begin, r.end);
    case Activation::silu:
      return apply<math::silu_f32x8, math::silu_f32>(a.x, a.y, r.begin, r.end);
    case Activation::sigmoid:
      return apply<math::sigmoid_f32x8, math::sigmoid_f32>(a.x, a.y, r.begin, r.end);
    case Activation::tanh:
      return apply<math::tanh_f32x8, math::tanh_f32>(a.x, a.y, r.begin, r.end);
  }
}

void swiglu_avx2(const SwigluArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* g = a.gate + r * a.ldg;
    const float* u = a.up + r * a.ldu;
    float* y = a.y + r * a.ldy;
    int64_t j = 0;
    for (; j + 8 <= a.n; j += 8) {
      const __m256 s = math::silu_f32x8(_mm256_loadu_ps(g + j));
      _mm256_storeu_ps(y + j, _mm256_mul_ps(s, _mm256_loadu_ps(u + j)));
    }
    for (; j < a.n; ++j) y[j] = math::silu_f32(g[j]) * u[j];
  }
}

void residual_add_avx2(const ResidualAddArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  const __m256 alpha = _mm256_set1_ps(a.alpha);
  int64_t i = r.begin;
  for (; i + 8 <= r.end; i += 8) {
    _mm256_storeu_ps(a.y + i,
                     _mm256_fmadd_ps(alpha, _mm256_loadu_ps(a.b + i), _mm256_loadu_ps(a.a + i)));
  }
  for (; i < r.end; ++i) a.y[i] = std::fma(a.alpha, a.b[i], a.a[i]);
}

}  // namespace dvr
