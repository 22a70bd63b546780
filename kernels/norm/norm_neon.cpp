// NEON versions: the 32 canonical partial sums of norm.h live in eight 4-lane registers
// (register k holds lanes 4k .. 4k+3); per-element arithmetic is the scalar reference's.
#include <arm_neon.h>

#include <cmath>
#include <cstring>

#include "kernels/math/math_neon.h"
#include "kernels/math/math_scalar.h"
#include "kernels/norm/norm.h"

namespace dvr {

namespace {

struct Lanes32 {
  float32x4_t v[8];
};

Lanes32 zero_lanes() {
  Lanes32 s;
  for (float32x4_t& r : s.v) r = vdupq_n_f32(0.0f);
  return s;
}

// The halving tree of norm.h: h = 16, 8, 4 across registers, then 2 and 1 inside one.
float reduce_lanes(const Lanes32& s) {
  float32x4_t t[4];
  for (int k = 0; k < 4; ++k) t[k] = vaddq_f32(s.v[k], s.v[k + 4]);
  const float32x4_t u0 = vaddq_f32(t[0], t[2]);
  const float32x4_t u1 = vaddq_f32(t[1], t[3]);
  const float32x4_t w = vaddq_f32(u0, u1);
  const float32x2_t p = vadd_f32(vget_low_f32(w), vget_high_f32(w));
  return vget_lane_f32(p, 0) + vget_lane_f32(p, 1);
}

void load_tail(const float* v, int64_t count, float pad, float* chunk) {
  for (int j = 0; j < kRowSumLanes; ++j) chunk[j] = pad;
  std::memcpy(chunk, v, static_cast<size_t>(count) * sizeof(float));
}

float row_sum(const float* v, int64_t n) {
  Lanes32 s = zero_lanes();
  int64_t i = 0;
  for (; i + kRowSumLanes <= n; i += kRowSumLanes)
    for (int k = 0; k < 8; ++k) s.v[k] = vaddq_f32(s.v[k], vld1q_f32(v + i + 4 * k));
  if (i < n) {
    float chunk[kRowSumLanes];
    load_tail(v + i, n - i, -0.0f, chunk);
    for (int k = 0; k < 8; ++k) s.v[k] = vaddq_f32(s.v[k], vld1q_f32(chunk + 4 * k));
  }
  return reduce_lanes(s);
}

// S2(v - centre); the padding equals the centre, so padded lanes add fma(+0, +0, s) = s.
float row_sum_sq_centered(const float* v, int64_t n, float centre) {
  Lanes32 s = zero_lanes();
  const float32x4_t c = vdupq_n_f32(centre);
  int64_t i = 0;
  for (; i + kRowSumLanes <= n; i += kRowSumLanes) {
    for (int k = 0; k < 8; ++k) {
      const float32x4_t d = vsubq_f32(vld1q_f32(v + i + 4 * k), c);
      s.v[k] = vfmaq_f32(s.v[k], d, d);
    }
  }
  if (i < n) {
    float chunk[kRowSumLanes];
    load_tail(v + i, n - i, centre, chunk);
    for (int k = 0; k < 8; ++k) {
      const float32x4_t d = vsubq_f32(vld1q_f32(chunk + 4 * k), c);
      s.v[k] = vfmaq_f32(s.v[k], d, d);
    }
  }
  return reduce_lanes(s);
}

float row_sum_sq(const float* v, int64_t n) { return row_sum_sq_centered(v, n, 0.0f); }

}  // namespace

void layer_norm_neon(const LayerNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float mean = row_sum(x, a.n) / n;
    const float var = row_sum_sq_centered(x, a.n, mean) / n;
    const float rstd = 1.0f / std::sqrt(var + a.eps);
    const float32x4_t vmean = vdupq_n_f32(mean), vrstd = vdupq_n_f32(rstd);
    int64_t i = 0;
    for (; i + 4 <= a.n; i += 4) {
      const float32x4_t t = vmulq_f32(vsubq_f32(vld1q_f32(x + i), vmean), vrstd);
      vst1q_f32(y + i, vfmaq_f32(vld1q_f32(a.beta + i), t, vld1q_f32(a.gamma + i)));
    }
    for (; i < a.n; ++i) y[i] = std::fma((x[i] - mean) * rstd, a.gamma[i], a.beta[i]);
  }
}

void rms_norm_neon(const RmsNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float rstd = 1.0f / std::sqrt(row_sum_sq(x, a.n) / n + a.eps);
    const float32x4_t vrstd = vdupq_n_f32(rstd);
    int64_t i = 0;
    for (; i + 4 <= a.n; i += 4)
      vst1q_f32(y + i, vmulq_f32(vmulq_f32(vld1q_f32(x + i), vrstd), vld1q_f32(a.w + i)));
    for (; i < a.n; ++i) y[i] = (x[i] * rstd) * a.w[i];
  }
}

void softmax_neon(const SoftmaxArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float32x4_t scale = vdupq_n_f32(a.scale);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    // The maximum does not depend on the order (the max of ordinary numbers is exact; +0 and -0
    // give the same exp(z - m)).
    float32x4_t vm = vdupq_n_f32(-INFINITY);
    int64_t i = 0;
    for (; i + 4 <= a.n; i += 4) vm = vmaxq_f32(vm, vmulq_f32(vld1q_f32(x + i), scale));
    float m = vmaxvq_f32(vm);
    for (; i < a.n; ++i) {
      const float z = x[i] * a.scale;
      m = z > m ? z : m;
    }
    if (m == -INFINITY) {
      for (i = 0; i < a.n; ++i) y[i] = 0.0f;
      continue;
    }
    const float32x4_t vmax = vdupq_n_f32(m);
    for (i = 0; i + 4 <= a.n; i += 4) {
      const float32x4_t z = vmulq_f32(vld1q_f32(x + i), scale);
      vst1q_f32(y + i, math::exp_f32x4(vsubq_f32(z, vmax)));
    }
    for (; i < a.n; ++i) y[i] = math::exp_f32(x[i] * a.scale - m);
    const float inv = 1.0f / row_sum(y, a.n);
    const float32x4_t vinv = vdupq_n_f32(inv);
    for (i = 0; i + 4 <= a.n; i += 4) vst1q_f32(y + i, vmulq_f32(vld1q_f32(y + i), vinv));
    for (; i < a.n; ++i) y[i] = y[i] * inv;
  }
}

}  // namespace dvr
