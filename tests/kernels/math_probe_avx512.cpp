#include <cstring>

#include "kernels/math/math_avx512.h"
#include "tests/kernels/math_probes.h"

namespace dvr::test {

namespace {

__m512 apply(MathFn f, __m512 v) {
  switch (f) {
    case MathFn::exp:
      return math::exp_f32x16(v);
    case MathFn::sigmoid:
      return math::sigmoid_f32x16(v);
    case MathFn::silu:
      return math::silu_f32x16(v);
    case MathFn::quick_gelu:
      return math::quick_gelu_f32x16(v);
    case MathFn::tanh:
      return math::tanh_f32x16(v);
    case MathFn::erf:
      return math::erf_f32x16(v);
    case MathFn::gelu:
      return math::gelu_f32x16(v);
    case MathFn::rsqrt:
      return math::rsqrt_f32x16(v);
  }
  return v;
}

}  // namespace

void math_apply_avx512(MathFn f, const float* x, float* y, int64_t n) {
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) _mm512_storeu_ps(y + i, apply(f, _mm512_loadu_ps(x + i)));
  if (i < n) {
    float buf[16] = {};
    std::memcpy(buf, x + i, static_cast<size_t>(n - i) * sizeof(float));
    _mm512_storeu_ps(buf, apply(f, _mm512_loadu_ps(buf)));
    std::memcpy(y + i, buf, static_cast<size_t>(n - i) * sizeof(float));
  }
}

}  // namespace dvr::test
