#include <cstring>

#include "kernels/math/math_avx2.h"
#include "tests/kernels/math_probes.h"

namespace dvr::test {

namespace {

__m256 apply(MathFn f, __m256 v) {
  switch (f) {
    case MathFn::exp:
      return math::exp_f32x8(v);
    case MathFn::sigmoid:
      return math::sigmoid_f32x8(v);
    case MathFn::silu:
      return math::silu_f32x8(v);
    case MathFn::quick_gelu:
      return math::quick_gelu_f32x8(v);
    case MathFn::tanh:
      return math::tanh_f32x8(v);
    case MathFn::erf:
      return math::erf_f32x8(v);
    case MathFn::gelu:
      return math::gelu_f32x8(v);
    case MathFn::rsqrt:
      return math::rsqrt_f32x8(v);
  }
  return v;
}

}  // namespace

void math_apply_avx2(MathFn f, const float* x, float* y, int64_t n) {
  int64_t i = 0;
  for (; i + 8 <= n; i += 8) _mm256_storeu_ps(y + i, apply(f, _mm256_loadu_ps(x + i)));
  if (i < n) {
    float buf[8] = {};
    std::memcpy(buf, x + i, static_cast<size_t>(n - i) * sizeof(float));
    _mm256_storeu_ps(buf, apply(f, _mm256_loadu_ps(buf)));
    std::memcpy(y + i, buf, static_cast<size_t>(n - i) * sizeof(float));
  }
}

}  // namespace dvr::test
