#pragma once
// The SIMD form of norm.h, written once over a vector-traits type T and instantiated by
// norm_avx2.cpp, norm_avx512.cpp and norm_neon.cpp (each with its own ISA flags; T lives in an
// anonymous namespace there, so every instantiation stays inside its file).
//
// Exactness: every lane performs the scalar reference's operations in its order, and the
// arithmetic of a lane never depends on W, so every variant is bit-identical to norm_scalar.cpp.
//   - The 32 canonical partial sums of norm.h are kRowSumLanes / W registers (register k holds
//     lanes k W .. k W + W - 1); the halving tree adds registers for the distances 16 .. W and
//     then T::lane_halving_sum does W/2 .. 1 inside register 0.
//   - The one difference between ISAs is the short end of a row. A last chunk of fewer than 32
//     is padded as norm.h says: through a 32-float copy where T has no masked loads (AVX2, NEON),
//     through masked loads with the padding value where it has them (AVX-512, whose masked
//     loads never touch the lanes left out). The per-element passes go through simd::map
//     (kernels/simd/map_simd.h): the last elements one at a time through the scalar body on AVX2
//     and NEON, one masked vector step on AVX-512.
//   - The softmax maximum keeps, per lane, z > m ? z : m (T::max_step; m is never NaN, so a NaN z
//     is skipped as in the reference), and the lanes are combined in any order (T::lane_max):
//     the maximum of numbers is exact, and +0 and -0 give the same exp(z - m).
//
// T provides the shared traits of kernels/simd/vec_*.h (V, W, load, store, zero, splat, add,
// sub, mul, fmadd, select, lane_halving_sum, lane_max) plus max_step(m, z) = z > m ? z : m for m
// not NaN (the sign of a zero result may differ).
#include <cmath>
#include <cstdint>
#include <cstring>

#include "kernels/math/math_scalar.h"
#include "kernels/math/math_simd.h"
#include "kernels/norm/norm.h"
#include "kernels/simd/map_simd.h"

namespace dvr::norm_simd {

template <class T>
using V = typename T::V;

// The canonical 32-lane sum of norm.h with s[k] = step(s[k], chunk vector k); the last n mod 32
// elements are padded with `pad`, which the caller chooses so that step leaves a lane unchanged.
template <class T, class Step>
inline float lane_sums(const float* v, int64_t n, float pad, Step step) {
  constexpr int NV = kRowSumLanes / T::W;
  V<T> s[NV];
#pragma GCC unroll 8
  for (int k = 0; k < NV; ++k) s[k] = T::zero();
  int64_t i = 0;
  for (; i + kRowSumLanes <= n; i += kRowSumLanes) {
#pragma GCC unroll 8
    for (int k = 0; k < NV; ++k) s[k] = step(s[k], T::load(v + i + k * T::W));
  }
  if (i < n) {
    const int64_t rest = n - i;
    if constexpr (simd::kMaskedTail<T>) {
      const V<T> vpad = T::splat(pad);
#pragma GCC unroll 8
      for (int k = 0; k < NV; ++k) {
        const int64_t count = rest - k * T::W;
        s[k] = step(s[k],
                    count > 0 ? T::load_masked(T::tail_mask(count), v + i + k * T::W, vpad) : vpad);
      }
    } else {
      float chunk[kRowSumLanes];
      for (int j = 0; j < kRowSumLanes; ++j) chunk[j] = pad;
      std::memcpy(chunk, v + i, static_cast<size_t>(rest) * sizeof(float));
#pragma GCC unroll 8
      for (int k = 0; k < NV; ++k) s[k] = step(s[k], T::load(chunk + k * T::W));
    }
  }
#pragma GCC unroll 8
  for (int h = NV / 2; h >= 1; h /= 2) {
#pragma GCC unroll 8
    for (int k = 0; k < h; ++k) s[k] = T::add(s[k], s[k + h]);
  }
  return T::lane_halving_sum(s[0]);
}

// S(v); the padding -0 leaves every partial sum unchanged (x + -0 == x).
template <class T>
inline float row_sum(const float* v, int64_t n) {
  return lane_sums<T>(v, n, -0.0f, [](V<T> s, V<T> x) { return T::add(s, x); });
}

// S2(v - centre); the padding equals the centre, so padded lanes add fma(+0, +0, s) = s.
template <class T>
inline float row_sum_sq_centered(const float* v, int64_t n, float centre) {
  const V<T> c = T::splat(centre);
  return lane_sums<T>(v, n, centre, [c](V<T> s, V<T> x) {
    const V<T> d = T::sub(x, c);
    return T::fmadd(d, d, s);
  });
}

// S2(v): v - (+0) is v for every v (-0 - +0 = -0), so this is S2 itself.
template <class T>
inline float row_sum_sq(const float* v, int64_t n) {
  return row_sum_sq_centered<T>(v, n, 0.0f);
}

template <class T>
inline void layer_norm(const LayerNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float mean = row_sum<T>(x, a.n) / n;
    const float var = row_sum_sq_centered<T>(x, a.n, mean) / n;
    const float rstd = 1.0f / std::sqrt(var + a.eps);
    const V<T> vmean = T::splat(mean), vrstd = T::splat(rstd);
    simd::map<T, 1>(
        0, a.n, y,
        [vmean, vrstd](V<T> xv, V<T> g, V<T> b) {
          return T::fmadd(T::mul(T::sub(xv, vmean), vrstd), g, b);
        },
        [mean, rstd](float xv, float g, float b) { return std::fma((xv - mean) * rstd, g, b); }, x,
        a.gamma, a.beta);
  }
}

template <class T>
inline void rms_norm(const RmsNormArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float n = static_cast<float>(a.n);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float rstd = 1.0f / std::sqrt(row_sum_sq<T>(x, a.n) / n + a.eps);
    const V<T> vrstd = T::splat(rstd);
    simd::map<T, 1>(
        0, a.n, y, [vrstd](V<T> xv, V<T> w) { return T::mul(T::mul(xv, vrstd), w); },
        [rstd](float xv, float w) { return (xv * rstd) * w; }, x, a.w);
  }
}

// max over i of x[i] * scale, NaN products skipped (the reference's z > m ? z : m from -inf).
template <class T>
inline float scaled_max(const float* x, int64_t n, float scale) {
  const V<T> vscale = T::splat(scale);
  V<T> vm = T::splat(-INFINITY);
  int64_t i = 0;
  for (; i + T::W <= n; i += T::W) vm = T::max_step(vm, T::mul(T::load(x + i), vscale));
  if constexpr (simd::kMaskedTail<T>) {
    if (i < n) {
      const auto k = T::tail_mask(n - i);
      const V<T> z = T::mul(T::load_masked(k, x + i), vscale);
      vm = T::select(k, T::max_step(vm, z), vm);
    }
    return T::lane_max(vm);
  } else {
    float m = T::lane_max(vm);
    for (; i < n; ++i) {
      const float z = x[i] * scale;
      m = z > m ? z : m;
    }
    return m;
  }
}

template <class T>
inline void softmax(const SoftmaxArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const float scale = a.scale;
  const V<T> vscale = T::splat(scale);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.ldx;
    float* y = a.y + r * a.ldy;
    const float m = scaled_max<T>(x, a.n, scale);
    if (m == -INFINITY) {
      for (int64_t i = 0; i < a.n; ++i) y[i] = 0.0f;
      continue;
    }
    const V<T> vmax = T::splat(m);
    simd::map<T, 1>(
        0, a.n, y,
        [vscale, vmax](V<T> xv) { return math_simd::exp<T>(T::sub(T::mul(xv, vscale), vmax)); },
        [scale, m](float xv) { return math::exp_f32(xv * scale - m); }, x);
    const float inv = 1.0f / row_sum<T>(y, a.n);
    const V<T> vinv = T::splat(inv);
    simd::map<T, 1>(
        0, a.n, y, [vinv](V<T> e) { return T::mul(e, vinv); }, [inv](float e) { return e * inv; },
        y);
  }
}

}  // namespace dvr::norm_simd
