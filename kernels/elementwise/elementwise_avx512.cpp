// AVX-512 versions of the transcendental ops of elementwise.h (the residual add is memory bound
// and keeps its AVX2 version): 16 lanes at a time, the tail through a masked vector.
#include <immintrin.h>

#include "kernels/elementwise/elementwise.h"
#include "kernels/math/math_avx512.h"

namespace dvr {

namespace {

__mmask16 tail_mask(int64_t count) {
  return count >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << count) - 1u);
}

template <__m512 (*V)(__m512)>
void apply(const float* x, float* y, int64_t begin, int64_t end) {
  int64_t i = begin;
  for (; i + 32 <= end; i += 32) {
    const __m512 a = V(_mm512_loadu_ps(x + i));
    const __m512 b = V(_mm512_loadu_ps(x + i + 16));
    _mm512_storeu_ps(y + i, a);
    _mm512_storeu_ps(y + i + 16, b);
  }
  for (; i < end; i += 16) {
    const __mmask16 k = tail_mask(end - i);
    _mm512_mask_storeu_ps(y + i, k, V(_mm512_maskz_loadu_ps(k, x + i)));
  }
}

}  // namespace

void activation_avx512(const ActivationArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  switch (a.act) {
    case Activation::gelu:
      return apply<math::gelu_f32x16>(a.x, a.y, r.begin, r.end);
    case Activation::quick_gelu:
      return apply<math::quick_gelu_f32x16>(a.x, a.y, r.begin, r.end);
    case Activation::silu:
      return apply<math::silu_f32x16>(a.x, a.y, r.begin, r.end);
    case Activation::sigmoid:
      return apply<math::sigmoid_f32x16>(a.x, a.y, r.begin, r.end);
    case Activation::tanh:
      return apply<math::tanh_f32x16>(a.x, a.y, r.begin, r.end);
  }
}

void swiglu_avx512(const SwigluArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* g = a.gate + r * a.ldg;
    const float* u = a.up + r * a.ldu;
    float* y = a.y + r * a.ldy;
    for (int64_t j = 0; j < a.n; j += 16) {
      const __mmask16 k = tail_mask(a.n - j);
      const __m512 s = math::silu_f32x16(_mm512_maskz_loadu_ps(k, g + j));
      _mm512_mask_storeu_ps(y + j, k, _mm512_mul_ps(s, _mm512_maskz_loadu_ps(k, u + j)));
    }
  }
}

}  // namespace dvr
