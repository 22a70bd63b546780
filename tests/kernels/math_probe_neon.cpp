#include <cstring>

#include "kernels/math/math_neon.h"
#include "tests/kernels/math_probes.h"

namespace dvr::test {

namespace {

float32x4_t apply(MathFn f, float32x4_t v) {
  switch (f) {
    case MathFn::exp:
      return math::exp_f32x4(v);
    case MathFn::sigmoid:
      return math::sigmoid_f32x4(v);
    case MathFn::silu:
      return math::silu_f32x4(v);
    case MathFn::quick_gelu:
      return math::quick_gelu_f32x4(v);
    case MathFn::tanh:
      return math::tanh_f32x4(v);
    case MathFn::erf:
      return math::erf_f32x4(v);
    case MathFn::gelu:
      return math::gelu_f32x4(v);
    case MathFn::rsqrt:
      return math::rsqrt_f32x4(v);
  }
  return v;
}

}  // namespace

void math_apply_neon(MathFn f, const float* x, float* y, int64_t n) {
  int64_t i = 0;
  for (; i + 4 <= n; i += 4) vst1q_f32(y + i, apply(f, vld1q_f32(x + i)));
  if (i < n) {
    float buf[4] = {};
    std::memcpy(buf, x + i, static_cast<size_t>(n - i) * sizeof(float));
    vst1q_f32(buf, apply(f, vld1q_f32(buf)));
    std::memcpy(y + i, buf, static_cast<size_t>(n - i) * sizeof(float));
  }
}

}  // namespace dvr::test
