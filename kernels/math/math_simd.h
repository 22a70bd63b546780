#pragma once
// The project's float transcendentals over a vector-traits type T (kernels/simd/vec_*.h), written
// once for every SIMD level. Each function performs, lane by lane, exactly the operations of its
// math_scalar.h counterpart in the same order, so results are bit-identical to the scalar
// reference; see math_scalar.h for the algorithms and error bounds. math_avx2.h, math_avx512.h and
// math_neon.h name the instantiations (exp_f32x8, exp_f32x16, exp_f32x4, ...).
//
// Primitives used: splat, add, sub, mul, div, sqrt, fmadd, max, min, less, greater, ordered,
// select, zero_where, abs, negate, with_sign_of and the int32 lane operations of scale_by_pow2.
// max and min appear only where their NaN and signed-zero rules cannot show: the clamp bounds are
// non-zero and a NaN input is restored by nan_pass.
#include "kernels/math/math_coeffs.h"

namespace dvr::math_simd {

namespace coef = math::coef;

template <class T>
using V = typename T::V;

// y, except x where x is NaN.
template <class T>
inline V<T> nan_pass(V<T> x, V<T> y) {
  return T::select(T::ordered(x), y, x);
}

// p * 2^n with n = bits(t) - bits(2^23 + 2^22) (t = n + kRoundMagic), as two exact power-of-two
// scalings 2^(n/2) and 2^(n - n/2) so that neither factor overflows.
template <class T>
inline V<T> scale_by_pow2(V<T> p, V<T> t) {
  const auto n = T::isub(T::bits(t), T::isplat(0x4b400000));
  const auto n1 = T::template shift_right_arith<1>(n);
  const auto n2 = T::isub(n, n1);
  const auto bias = T::isplat(127);
  const V<T> s1 = T::from_bits(T::template shift_left<23>(T::iadd(n1, bias)));
  const V<T> s2 = T::from_bits(T::template shift_left<23>(T::iadd(n2, bias)));
  return T::mul(T::mul(p, s1), s2);
}

template <class T>
inline V<T> exp_core(V<T> x) {
  // max/min agree with the scalar compare-and-select for every non-NaN input (the bounds are
  // not zero); NaN lanes are replaced by the caller's nan_pass.
  V<T> xc = T::max(x, T::splat(coef::kExpMin));
  xc = T::min(xc, T::splat(coef::kExpMax));
  const V<T> magic = T::splat(coef::kRoundMagic);
  const V<T> t = T::fmadd(xc, T::splat(coef::kLog2e), magic);
  const V<T> n = T::sub(t, magic);
  const V<T> minus_n = T::negate(n);
  V<T> r = T::fmadd(minus_n, T::splat(coef::kLn2Hi), xc);
  r = T::fmadd(minus_n, T::splat(coef::kLn2Lo), r);
  V<T> p = T::splat(coef::kExp4);
  p = T::fmadd(p, r, T::splat(coef::kExp3));
  p = T::fmadd(p, r, T::splat(coef::kExp2));
  p = T::fmadd(p, r, T::splat(coef::kExp1));
  p = T::fmadd(p, r, T::splat(coef::kExp0));
  p = T::fmadd(p, r, T::splat(1.0f));
  p = T::fmadd(p, r, T::splat(1.0f));
  return scale_by_pow2<T>(p, t);
}

template <class T>
inline V<T> erf_small(V<T> x) {
  const V<T> s = T::mul(x, x);
  V<T> p = T::splat(coef::kErf6);
  p = T::fmadd(p, s, T::splat(coef::kErf5));
  p = T::fmadd(p, s, T::splat(coef::kErf4));
  p = T::fmadd(p, s, T::splat(coef::kErf3));
  p = T::fmadd(p, s, T::splat(coef::kErf2));
  p = T::fmadd(p, s, T::splat(coef::kErf1));
  p = T::fmadd(p, s, T::splat(coef::kErf0));
  return T::fmadd(x, p, x);
}

template <class T>
inline V<T> erfc_large(V<T> a) {
  const V<T> ac = T::min(a, T::splat(coef::kErfcMax));
  const V<T> u = T::sub(ac, T::splat(coef::kErfcCentre));
  V<T> q = T::splat(coef::kErfc9);
  q = T::fmadd(q, u, T::splat(coef::kErfc8));
  q = T::fmadd(q, u, T::splat(coef::kErfc7));
  q = T::fmadd(q, u, T::splat(coef::kErfc6));
  q = T::fmadd(q, u, T::splat(coef::kErfc5));
  q = T::fmadd(q, u, T::splat(coef::kErfc4));
  q = T::fmadd(q, u, T::splat(coef::kErfc3));
  q = T::fmadd(q, u, T::splat(coef::kErfc2));
  q = T::fmadd(q, u, T::splat(coef::kErfc1));
  q = T::fmadd(q, u, T::splat(coef::kErfc0));
  return exp_core<T>(T::fmadd(T::negate(ac), ac, q));
}

template <class T>
inline V<T> exp(V<T> x) {
  return nan_pass<T>(x, exp_core<T>(x));
}

template <class T>
inline V<T> sigmoid(V<T> x) {
  const V<T> one = T::splat(1.0f);
  const V<T> e = exp_core<T>(T::negate(T::abs(x)));
  const V<T> num = T::select(T::less(x, T::zero()), e, one);
  return nan_pass<T>(x, T::div(num, T::add(one, e)));
}

template <class T>
inline V<T> silu(V<T> x) {
  const V<T> one = T::splat(1.0f);
  const V<T> e = exp_core<T>(T::negate(T::abs(x)));
  const V<T> num = T::select(T::less(x, T::zero()), e, one);
  const V<T> xc = T::max(x, T::splat(-coef::kMaxFinite));
  return nan_pass<T>(x, T::div(T::mul(xc, num), T::add(one, e)));
}

template <class T>
inline V<T> quick_gelu(V<T> x) {
  const V<T> one = T::splat(1.0f);
  const V<T> t = T::mul(T::splat(coef::kQuickGeluAlpha), x);
  const V<T> e = exp_core<T>(T::negate(T::abs(t)));
  const V<T> num = T::select(T::less(t, T::zero()), e, one);
  const V<T> xc = T::max(x, T::splat(-coef::kMaxFinite));
  return nan_pass<T>(x, T::div(T::mul(xc, num), T::add(one, e)));
}

template <class T>
inline V<T> tanh(V<T> x) {
  const V<T> one = T::splat(1.0f);
  const V<T> a = T::abs(x);
  const V<T> s = T::mul(a, a);
  V<T> p = T::splat(coef::kTanh4);
  p = T::fmadd(p, s, T::splat(coef::kTanh3));
  p = T::fmadd(p, s, T::splat(coef::kTanh2));
  p = T::fmadd(p, s, T::splat(coef::kTanh1));
  p = T::fmadd(p, s, T::splat(coef::kTanh0));
  const V<T> small = T::fmadd(T::mul(a, s), p, a);
  const V<T> e = exp_core<T>(T::add(a, a));
  const V<T> large = T::sub(one, T::div(T::splat(2.0f), T::add(e, one)));
  const V<T> y = T::select(T::less(a, T::splat(coef::kTanhSmall)), small, large);
  return nan_pass<T>(x, T::with_sign_of(y, x));
}

template <class T>
inline V<T> erf(V<T> x) {
  const V<T> a = T::abs(x);
  const V<T> small = erf_small<T>(x);
  const V<T> large = T::with_sign_of(T::sub(T::splat(1.0f), erfc_large<T>(a)), x);
  const V<T> y = T::select(T::less(a, T::splat(coef::kErfSmall)), small, large);
  return nan_pass<T>(x, y);
}

template <class T>
inline V<T> gelu(V<T> x) {
  const V<T> half = T::splat(0.5f);
  const V<T> z = T::mul(x, T::splat(coef::kSqrtHalf));
  const V<T> a = T::abs(z);
  const V<T> phi_small = T::fmadd(erf_small<T>(z), half, half);
  const V<T> c = T::zero_where(T::greater(a, T::splat(coef::kErfcMax)), erfc_large<T>(a));
  const V<T> half_c = T::mul(half, c);
  const V<T> phi_large = T::select(T::less(z, T::zero()), half_c, T::sub(T::splat(1.0f), half_c));
  const V<T> phi = T::select(T::less(a, T::splat(coef::kGeluSmall)), phi_small, phi_large);
  const V<T> xc = T::max(x, T::splat(-coef::kMaxFinite));
  return nan_pass<T>(x, T::mul(xc, phi));
}

template <class T>
inline V<T> rsqrt(V<T> x) {
  return T::div(T::splat(1.0f), T::sqrt(x));
}

}  // namespace dvr::math_simd
