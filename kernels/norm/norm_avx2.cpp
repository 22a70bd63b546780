// AVX2 versions: the 32 canonical partial sums of norm.h live in four 8-lane registers
// (register k holds lanes 8k .. 8k+7); per-element arithmetic is the scalar reference's.
#include <immintrin.h>

#include <cmath>
#include <cstring>

#include "kernels/math/math_avx2.h"
#include "kernels/math/math_scalar.h"
#include "kernels/norm/norm.h"

namespace dvr {

namespace {

struct Lanes32 {
  __m256 v[4];
};

// The halving tree of norm.h: h = 16, 8 across registers, then 4, 2, 1 inside one.
float reduce_lanes(const Lanes32& s) {
  const __m256 a = _mm256_add_ps(s.v[0], s.v[2]);
  const __m256 b = _mm256_add_ps(s.v[1], s.v[3]);
  const __m256 c = _mm256_add_ps(a, b);
  const __m128 d = _mm_add_ps(_mm256_castps256_ps128(c), _mm256_extractf128_ps(c, 1));
  const __m128 e = _mm_add_ps(d, _mm_movehl_ps(d, d));
  return _mm_cvtss_f32(_mm_add_ss(e, _mm_shuffle_ps(e, e, 1)));
}

// Copies the last n % 32 elements into a 32-float chunk filled with `pad`.
void load_tail(const float* v, int64_t count, float pad, float* chunk) {
  for (int j = 0; j < kRowSumLanes; ++j) chunk[j] = pad;
  std::memcpy(chunk, v, static_cast<size_t>(count) * sizeof(float));
}

float row_sum(const float* v, int64_t n) {
  Lanes32 s{{_mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps()}};
  int64_t i = 0;
  for (; i + kRowSumLanes <= n; i += kRowSumLanes)
    for (int k = 0; k < 4; ++k) s.v[k] = _mm256_add_ps(s.v[k], _mm256_loadu_ps(v + i + 8 * k));
  if (i < n) {
    float chunk[kRowSumLanes];
    load_tail(v + i, n - i, -0.0f, chunk);
    for (int k = 0; k < 4; ++k) s.v[k] = _mm256_add_ps(s.v[k], _mm256_loadu_ps(chunk + 8 * k));
  }
  return reduce_lanes(s);
}

// S2(v - centre); the padding equals the centre, so padded lanes add fma(+0, +0, s) = s.
float row_sum_sq_centered(const float* v, int64_t n, float centre) {
  Lanes32 s{{_mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps()}};
  const __m256 c = _mm256_set1_ps(centre);
  int64_t i = 0;
  for (; i + kRowSumLanes <= n; i += kRowSumLanes) {
    for (int k = 0; k < 4; ++k) {
      const __m256 d = _mm256_sub_ps(_mm256_loadu_ps(v + i + 8 * k), c);
      s.v[k] = _mm256_fmadd_ps(d, d, s.v[k]);
    }
  }
  if (i < n) {
    float chunk[kRowSumLanes];
    load_tail(v + i, n - i, centre, chunk);
    for (int k = 0; k < 4; ++k) {
      const __m256 d = _mm256_sub_ps(_mm256_loadu_ps(chunk + 8 * k), c);
      s.v[k] = _mm256_fmadd_ps(d, d, s.v[k]);
    }
  }
  return reduce_lanes(s);
}

// x - 0 == x for every x except -0 (which becomes +0); its square is +0 either way.
float row_sum_sq(const float* v, int64_t n) { return row_sum_sq_centered(v, n, 0.0f); }

}  // namespace

void layer_norm_avx2(const LayerNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float mean = row_sum(x, a.n) / n;
    const float var = row_sum_sq_centered(x, a.n, mean) / n;
    const float rstd = 1.0f / std::sqrt(var + a.eps);
    const __m256 vmean = _mm256_set1_ps(mean), vrstd = _mm256_set1_ps(rstd);
    int64_t i = 0;
    for (; i + 8 <= a.n; i += 8) {
      const __m256 t = _mm256_mul_ps(_mm256_sub_ps(_mm256_loadu_ps(x + i), vmean), vrstd);
      _mm256_storeu_ps(
          y + i, _mm256_fmadd_ps(t, _mm256_loadu_ps(a.gamma + i), _mm256_loadu_ps(a.beta + i)));
    }
    for (; i < a.n; ++i) y[i] = std::fma((x[i] - mean) * rstd, a.gamma[i], a.beta[i]);
  }
}

void rms_norm_avx2(const RmsNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float rstd = 1.0f / std::sqrt(row_sum_sq(x, a.n) / n + a.eps);
    const __m256 vrstd = _mm256_set1_ps(rstd);
    int64_t i = 0;
    for (; i + 8 <= a.n; i += 8) {
      const __m256 t = _mm256_mul_ps(_mm256_loadu_ps(x + i), vrstd);
      _mm256_storeu_ps(y + i, _mm256_mul_ps(t, _mm256_loadu_ps(a.w + i)));
    }
    for (; i < a.n; ++i) y[i] = (x[i] * rstd) * a.w[i];
  }
}

void softmax_avx2(const SoftmaxArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const __m256 scale = _mm256_set1_ps(a.scale);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    // The maximum does not depend on the order (the max of ordinary numbers is exact; +0 and -0
    // give the same exp(z - m)).
    __m256 vm = _mm256_set1_ps(-INFINITY);
    int64_t i = 0;
    for (; i + 8 <= a.n; i += 8)
      vm = _mm256_max_ps(vm, _mm256_mul_ps(_mm256_loadu_ps(x + i), scale));
    float m = -INFINITY;
    for (; i < a.n; ++i) {
      const float z = x[i] * a.scale;
      m = z > m ? z : m;
    }
    alignas(32) float lanes[8];
    _mm256_store_ps(lanes, vm);
    for (float l : lanes) m = l > m ? l : m;
    if (m == -INFINITY) {
      for (i = 0; i < a.n; ++i) y[i] = 0.0f;
      continue;
    }
    const __m256 vmax = _mm256_set1_ps(m);
    for (i = 0; i + 8 <= a.n; i += 8) {
      const __m256 z = _mm256_mul_ps(_mm256_loadu_ps(x + i), scale);
      _mm256_storeu_ps(y + i, math::exp_f32x8(_mm256_sub_ps(z, vmax)));
    }
    for (; i < a.n; ++i) y[i] = math::exp_f32(x[i] * a.scale - m);
    const __m256 inv = _mm256_set1_ps(1.0f / row_sum(y, a.n));
    for (i = 0; i + 8 <= a.n; i += 8)
      _mm256_storeu_ps(y + i, _mm256_mul_ps(_mm256_loadu_ps(y + i), inv));
    const float inv_s = _mm256_cvtss_f32(inv);
    for (; i < a.n; ++i) y[i] = y[i] * inv_s;
  }
}

}  // namespace dvr
