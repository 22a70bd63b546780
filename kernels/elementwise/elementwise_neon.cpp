// NEON versions of elementwise.h: 4 lanes at a time, the short tail through the scalar functions
// (which return the same bits).
#include <arm_neon.h>

#include <cmath>

#include "kernels/elementwise/elementwise.h"
#include "kernels/math/math_neon.h"
#include "kernels/math/math_scalar.h"

namespace dvr {

namespace {

template <float32x4_t (*V)(float32x4_t), float (*F)(float)>
void apply(const float* x, float* y, int64_t begin, int64_t end) {
  int64_t i = begin;
  for (; i + 8 <= end; i += 8) {
    const float32x4_t a = V(vld1q_f32(x + i));
    const float32x4_t b = V(vld1q_f32(x + i + 4));
    vst1q_f32(y + i, a);
    vst1q_f32(y + i + 4, b);
  }
  for (; i + 4 <= end; i += 4) vst1q_f32(y + i, V(vld1q_f32(x + i)));
  for (; i < end; ++i) y[i] = F(x[i]);
}

}  // namespace

void activation_neon(const ActivationArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  switch (a.act) {
    case Activation::gelu:
      return apply<math::gelu_f32x4, math::gelu_f32>(a.x, a.y, r.begin, r.end);
    case Activation::quick_gelu:
      return apply<math::quick_gelu_f32x4, math::quick_gelu_f32>(a.x, a.y, r.begin, r.end);
    case Activation::silu:
      return apply<math::silu_f32x4, math::silu_f32>(a.x, a.y, r.begin, r.end);
    case Activation::sigmoid:
      return apply<math::sigmoid_f32x4, math::sigmoid_f32>(a.x, a.y, r.begin, r.end);
    case Activation::tanh:
      return apply<math::tanh_f32x4, math::tanh_f32>(a.x, a.y, r.begin, r.end);
  }
}

void swiglu_neon(const SwigluArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* g = a.gate + r * a.ldg;
    const float* u = a.up + r * a.ldu;
    float* y = a.y + r * a.ldy;
    int64_t j = 0;
    for (; j + 4 <= a.n; j += 4)
      vst1q_f32(y + j, vmulq_f32(math::silu_f32x4(vld1q_f32(g + j)), vld1q_f32(u + j)));
    for (; j < a.n; ++j) y[j] = math::silu_f32(g[j]) * u[j];
  }
}

void residual_add_neon(const ResidualAddArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  const float32x4_t alpha = vdupq_n_f32(a.alpha);
  int64_t i = r.begin;
  for (; i + 4 <= r.end; i += 4)
    vst1q_f32(a.y + i, vfmaq_f32(vld1q_f32(a.a + i), alpha, vld1q_f32(a.b + i)));
  for (; i < r.end; ++i) a.y[i] = std::fma(a.alpha, a.b[i], a.a[i]);
}

}  // namespace dvr
