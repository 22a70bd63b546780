// Reference implementations of elementwise.h, one element at a time.
#include <cmath>

#include "kernels/elementwise/elementwise.h"
#include "kernels/math/math_scalar.h"

namespace dvr {

const char* activation_name(Activation a) {
  switch (a) {
    case Activation::gelu:
      return "gelu";
    case Activation::quick_gelu:
      return "quick_gelu";
    case Activation::silu:
      return "silu";
    case Activation::sigmoid:
      return "sigmoid";
    case Activation::tanh:
      return "tanh";
  }
  return "?";
}

namespace {

template <float (*F)(float)>
void apply(const float* x, float* y, Range r) {
  for (int64_t i = r.begin; i < r.end; ++i) y[i] = F(x[i]);
}

}  // namespace

void activation_scalar(const ActivationArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  switch (a.act) {
    case Activation::gelu:
      return apply<math::gelu_f32>(a.x, a.y, r);
    case Activation::quick_gelu:
      return apply<math::quick_gelu_f32>(a.x, a.y, r);
    case Activation::silu:
      return apply<math::silu_f32>(a.x, a.y, r);
    case Activation::sigmoid:
      return apply<math::sigmoid_f32>(a.x, a.y, r);
    case Activation::tanh:
      return apply<math::tanh_f32>(a.x, a.y, r);
  }
}

void swiglu_scalar(const SwigluArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* g = a.gate + r * a.ldg;
    const float* u = a.up + r * a.ldu;
    float* y = a.y + r * a.ldy;
    for (int64_t j = 0; j < a.n; ++j) y[j] = math::silu_f32(g[j]) * u[j];
  }
}

void residual_add_scalar(const ResidualAddArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  for (int64_t i = r.begin; i < r.end; ++i) a.y[i] = std::fma(a.alpha, a.b[i], a.a[i]);
}

}  // namespace dvr
