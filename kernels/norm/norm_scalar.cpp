// Reference implementations: the canonical order of norm.h written out one element at a time.
#include <cmath>

#include "kernels/math/math_scalar.h"
#include "kernels/norm/norm.h"

namespace dvr {

namespace {

float reduce_lanes(float* s) {
  for (int h = kRowSumLanes / 2; h >= 1; h /= 2)
    for (int j = 0; j < h; ++j) s[j] = s[j] + s[j + h];
  return s[0];
}

float row_sum(const float* v, int64_t n) {
  float s[kRowSumLanes] = {};
  for (int64_t i = 0; i < n; ++i) s[i % kRowSumLanes] = s[i % kRowSumLanes] + v[i];
  return reduce_lanes(s);
}

float row_sum_sq(const float* v, int64_t n) {
  float s[kRowSumLanes] = {};
  for (int64_t i = 0; i < n; ++i) s[i % kRowSumLanes] = std::fma(v[i], v[i], s[i % kRowSumLanes]);
  return reduce_lanes(s);
}

// S2(x - mean) without storing the differences.
float row_sum_sq_centered(const float* v, int64_t n, float mean) {
  float s[kRowSumLanes] = {};
  for (int64_t i = 0; i < n; ++i) {
    const float d = v[i] - mean;
    s[i % kRowSumLanes] = std::fma(d, d, s[i % kRowSumLanes]);
  }
  return reduce_lanes(s);
}

}  // namespace

void layer_norm_scalar(const LayerNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float mean = row_sum(x, a.n) / n;
    const float var = row_sum_sq_centered(x, a.n, mean) / n;
    const float rstd = 1.0f / std::sqrt(var + a.eps);
    for (int64_t i = 0; i < a.n; ++i) y[i] = std::fma((x[i] - mean) * rstd, a.gamma[i], a.beta[i]);
  }
}

void rms_norm_scalar(const RmsNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float rstd = 1.0f / std::sqrt(row_sum_sq(x, a.n) / n + a.eps);
    for (int64_t i = 0; i < a.n; ++i) y[i] = (x[i] * rstd) * a.w[i];
  }
}

void softmax_scalar(const SoftmaxArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    float m = -INFINITY;
    for (int64_t i = 0; i < a.n; ++i) {
      const float z = x[i] * a.scale;
      m = z > m ? z : m;
    }
    if (m == -INFINITY) {
      for (int64_t i = 0; i < a.n; ++i) y[i] = 0.0f;
      continue;
    }
    for (int64_t i = 0; i < a.n; ++i) y[i] = math::exp_f32(x[i] * a.scale - m);
    const float inv = 1.0f / row_sum(y, a.n);
    for (int64_t i = 0; i < a.n; ++i) y[i] = y[i] * inv;
  }
}

}  // namespace dvr
