#pragma once
// The SIMD form of elementwise.h and rope.h, written once over a vector-traits type T and
// instantiated by elementwise_avx2.cpp, elementwise_avx512.cpp, elementwise_neon.cpp,
// rope_avx2.cpp and rope_neon.cpp (each with its own ISA flags; T lives in an anonymous namespace
// there, so every instantiation stays inside its file).
//
// Exactness: there is no reduction; every lane performs the scalar reference's operations in its
// order (the activations are kernels/math/math_simd.h, lane by lane the functions of
// math_scalar.h), and the arithmetic of a lane never depends on W, so every variant is
// bit-identical to elementwise_scalar.cpp and rope_scalar.cpp. The last partial vector of a row
// goes through simd::map (kernels/simd/map_simd.h): the scalar body on AVX2 and NEON, a masked
// vector step on AVX-512.
//
// T provides the shared traits of kernels/simd/vec_*.h; rope also needs
// fmsub(a, b, c) = fma(a, b, -c) (one rounding; the negation is exact).
#include <cmath>
#include <cstdint>

#include "kernels/elementwise/elementwise.h"
#include "kernels/elementwise/rope.h"
#include "kernels/math/math_scalar.h"
#include "kernels/math/math_simd.h"
#include "kernels/simd/map_simd.h"

namespace dvr::elementwise_simd {

template <class T>
using V = typename T::V;

// Two vectors per step: the activations are long dependency chains, and two of them interleave.
template <class T>
inline void activation(const ActivationArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  const auto run = [&](auto vf, auto sf) { simd::map<T, 2>(r.begin, r.end, a.y, vf, sf, a.x); };
  switch (a.act) {
    case Activation::gelu:
      return run([](V<T> x) { return math_simd::gelu<T>(x); },
                 [](float x) { return math::gelu_f32(x); });
    case Activation::quick_gelu:
      return run([](V<T> x) { return math_simd::quick_gelu<T>(x); },
                 [](float x) { return math::quick_gelu_f32(x); });
    case Activation::silu:
      return run([](V<T> x) { return math_simd::silu<T>(x); },
                 [](float x) { return math::silu_f32(x); });
    case Activation::sigmoid:
      return run([](V<T> x) { return math_simd::sigmoid<T>(x); },
                 [](float x) { return math::sigmoid_f32(x); });
    case Activation::tanh:
      return run([](V<T> x) { return math_simd::tanh<T>(x); },
                 [](float x) { return math::tanh_f32(x); });
  }
}

template <class T>
inline void swiglu(const SwigluArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    simd::map<T, 1>(
        0, a.n, a.y + r * a.ldy, [](V<T> g, V<T> u) { return T::mul(math_simd::silu<T>(g), u); },
        [](float g, float u) { return math::silu_f32(g) * u; }, a.gate + r * a.ldg,
        a.up + r * a.ldu);
  }
}

template <class T>
inline void residual_add(const ResidualAddArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.n, ts, kElementwiseGrain);
  const float alpha = a.alpha;
  const V<T> valpha = T::splat(alpha);
  simd::map<T, 1>(
      r.begin, r.end, a.y, [valpha](V<T> b, V<T> x) { return T::fmadd(valpha, b, x); },
      [alpha](float b, float x) { return std::fma(alpha, b, x); }, a.b, a.a);
}

// W pairs (i, i + d/2) at a time, the remaining pairs one by one.
template <class T>
inline void rope(const RopeArgs& a, ThreadSlice ts) {
  const Range tokens = split_range(a.tokens, ts);
  const int64_t half = a.head_dim / 2;
  for (int64_t t = tokens.begin; t < tokens.end; ++t) {
    const float* c = a.cos_table + static_cast<int64_t>(a.positions[t]) * half;
    const float* s = a.sin_table + static_cast<int64_t>(a.positions[t]) * half;
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* x = a.x + t * a.ldx + h * a.head_dim;
      float* y = a.y + t * a.ldy + h * a.head_dim;
      int64_t i = 0;
      for (; i + T::W <= half; i += T::W) {
        const V<T> x1 = T::load(x + i), x2 = T::load(x + i + half);
        const V<T> vc = T::load(c + i), vs = T::load(s + i);
        T::store(y + i, T::fmsub(x1, vc, T::mul(x2, vs)));
        T::store(y + i + half, T::fmadd(x2, vc, T::mul(x1, vs)));
      }
      for (; i < half; ++i) {
        const float x1 = x[i], x2 = x[i + half];
        y[i] = std::fma(x1, c[i], -(x2 * s[i]));
        y[i + half] = std::fma(x2, c[i], x1 * s[i]);
      }
    }
  }
}

}  // namespace dvr::elementwise_simd
