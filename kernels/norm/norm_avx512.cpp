// AVX-512 versions: the 32 canonical partial sums of norm.h live in two 16-lane registers
// (register k holds lanes 16k .. 16k+15); short chunks use masked loads and stores. Per-element
// arithmetic is the scalar reference's.
#include <immintrin.h>

#include <cmath>

#include "kernels/math/math_avx512.h"
#include "kernels/norm/norm.h"

namespace dvr {

namespace {

__mmask16 tail_mask(int64_t count) {
  return count >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << count) - 1u);
}

// The halving tree of norm.h: h = 16 across the registers, then 8, 4, 2, 1 on the stored lanes.
float reduce_lanes(__m512 s0, __m512 s1) {
  alignas(64) float s[16];
  _mm512_store_ps(s, _mm512_add_ps(s0, s1));
  for (int h = 8; h >= 1; h /= 2)
    for (int j = 0; j < h; ++j) s[j] = s[j] + s[j + h];
  return s[0];
}

float row_sum(const float* v, int64_t n) {
  __m512 s0 = _mm512_setzero_ps(), s1 = _mm512_setzero_ps();
  int64_t i = 0;
  for (; i + kRowSumLanes <= n; i += kRowSumLanes) {
    s0 = _mm512_add_ps(s0, _mm512_loadu_ps(v + i));
    s1 = _mm512_add_ps(s1, _mm512_loadu_ps(v + i + 16));
  }
  if (i < n) {
    const __m512 pad = _mm512_set1_ps(-0.0f);
    const int64_t rest = n - i;
    s0 = _mm512_add_ps(s0, _mm512_mask_loadu_ps(pad, tail_mask(rest), v + i));
    if (rest > 16)
      s1 = _mm512_add_ps(s1, _mm512_mask_loadu_ps(pad, tail_mask(rest - 16), v + i + 16));
    else
      s1 = _mm512_add_ps(s1, pad);
  }
  return reduce_lanes(s0, s1);
}

// S2(v - centre); padded lanes hold the centre, so they add fma(+0, +0, s) = s.
float row_sum_sq_centered(const float* v, int64_t n, float centre) {
  __m512 s0 = _mm512_setzero_ps(), s1 = _mm512_setzero_ps();
  const __m512 c = _mm512_set1_ps(centre);
  int64_t i = 0;
  for (; i + kRowSumLanes <= n; i += kRowSumLanes) {
    const __m512 d0 = _mm512_sub_ps(_mm512_loadu_ps(v + i), c);
    const __m512 d1 = _mm512_sub_ps(_mm512_loadu_ps(v + i + 16), c);
    s0 = _mm512_fmadd_ps(d0, d0, s0);
    s1 = _mm512_fmadd_ps(d1, d1, s1);
  }
  if (i < n) {
    const int64_t rest = n - i;
    const __m512 d0 = _mm512_sub_ps(_mm512_mask_loadu_ps(c, tail_mask(rest), v + i), c);
    const __m512 d1 =
        _mm512_sub_ps(rest > 16 ? _mm512_mask_loadu_ps(c, tail_mask(rest - 16), v + i + 16) : c, c);
    s0 = _mm512_fmadd_ps(d0, d0, s0);
    s1 = _mm512_fmadd_ps(d1, d1, s1);
  }
  return reduce_lanes(s0, s1);
}

float row_sum_sq(const float* v, int64_t n) { return row_sum_sq_centered(v, n, 0.0f); }

}  // namespace

void layer_norm_avx512(const LayerNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float mean = row_sum(x, a.n) / n;
    const float var = row_sum_sq_centered(x, a.n, mean) / n;
    const float rstd = 1.0f / std::sqrt(var + a.eps);
    const __m512 vmean = _mm512_set1_ps(mean), vrstd = _mm512_set1_ps(rstd);
    for (int64_t i = 0; i < a.n; i += 16) {
      const __mmask16 k = tail_mask(a.n - i);
      const __m512 t = _mm512_mul_ps(_mm512_sub_ps(_mm512_maskz_loadu_ps(k, x + i), vmean), vrstd);
      const __m512 out = _mm512_fmadd_ps(t, _mm512_maskz_loadu_ps(k, a.gamma + i),
                                         _mm512_maskz_loadu_ps(k, a.beta + i));
      _mm512_mask_storeu_ps(y + i, k, out);
    }
  }
}

void rms_norm_avx512(const RmsNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const __m512 vrstd = _mm512_set1_ps(1.0f / std::sqrt(row_sum_sq(x, a.n) / n + a.eps));
    for (int64_t i = 0; i < a.n; i += 16) {
      const __mmask16 k = tail_mask(a.n - i);
      const __m512 t = _mm512_mul_ps(_mm512_maskz_loadu_ps(k, x + i), vrstd);
      _mm512_mask_storeu_ps(y + i, k, _mm512_mul_ps(t, _mm512_maskz_loadu_ps(k, a.w + i)));
    }
  }
}

void softmax_avx512(const SoftmaxArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const __m512 scale = _mm512_set1_ps(a.scale);
  const __m512 minus_inf = _mm512_set1_ps(-INFINITY);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    // The maximum does not depend on the order (the max of ordinary numbers is exact; +0 and -0
    // give the same exp(z - m)). Masked-off lanes hold -inf.
    __m512 vm = minus_inf;
    for (int64_t i = 0; i < a.n; i += 16) {
      const __mmask16 k = tail_mask(a.n - i);
      vm = _mm512_mask_max_ps(vm, k, vm, _mm512_mul_ps(_mm512_maskz_loadu_ps(k, x + i), scale));
    }
    alignas(64) float lanes[16];
    _mm512_store_ps(lanes, vm);
    float m = lanes[0];
    for (float l : lanes) m = l > m ? l : m;
    if (m == -INFINITY) {
      for (int64_t i = 0; i < a.n; ++i) y[i] = 0.0f;
      continue;
    }
    const __m512 vmax = _mm512_set1_ps(m);
    for (int64_t i = 0; i < a.n; i += 16) {
      const __mmask16 k = tail_mask(a.n - i);
      const __m512 z = _mm512_mul_ps(_mm512_maskz_loadu_ps(k, x + i), scale);
      _mm512_mask_storeu_ps(y + i, k, math::exp_f32x16(_mm512_sub_ps(z, vmax)));
    }
    const __m512 inv = _mm512_set1_ps(1.0f / row_sum(y, a.n));
    for (int64_t i = 0; i < a.n; i += 16) {
      const __mmask16 k = tail_mask(a.n - i);
      _mm512_mask_storeu_ps(y + i, k, _mm512_mul_ps(_mm512_maskz_loadu_ps(k, y + i), inv));
    }
  }
}

}  // namespace dvr
