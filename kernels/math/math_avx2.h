#pragma once
// The project's float transcendentals on 8 lanes (AVX2 + FMA). Each function performs, lane by
// lane, exactly the operations of its math_scalar.h counterpart in the same order, so results are
// bit-identical to the scalar reference; see math_scalar.h for the algorithms and error bounds.
// Needs -mavx2 -mfma; functions are `static` so that copies compiled with other ISA flags never
// merge across translation units.
#include <immintrin.h>

#include "kernels/math/math_coeffs.h"

namespace dvr::math {

namespace detail_avx2 {

static inline __m256 splat(float v) { return _mm256_set1_ps(v); }

static inline __m256 fmadd(__m256 a, __m256 b, __m256 c) { return _mm256_fmadd_ps(a, b, c); }

// mask ? if_true : if_false, bit for bit.
static inline __m256 select(__m256 mask, __m256 if_true, __m256 if_false) {
  return _mm256_blendv_ps(if_false, if_true, mask);
}

static inline __m256 less(__m256 a, __m256 b) { return _mm256_cmp_ps(a, b, _CMP_LT_OQ); }
static inline __m256 greater(__m256 a, __m256 b) { return _mm256_cmp_ps(a, b, _CMP_GT_OQ); }

static inline __m256 abs_bits(__m256 x) {
  return _mm256_and_ps(x, _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff)));
}

static inline __m256 negate(__m256 x) { return _mm256_xor_ps(x, splat(-0.0f)); }

static inline __m256 with_sign_of(__m256 magnitude, __m256 sign_source) {
  return _mm256_or_ps(magnitude, _mm256_and_ps(sign_source, splat(-0.0f)));
}

static inline __m256 nan_pass(__m256 x, __m256 y) {
  return select(_mm256_cmp_ps(x, x, _CMP_UNORD_Q), x, y);
}

static inline __m256 scale_by_pow2(__m256 p, __m256 t) {
  const __m256i n = _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_set1_epi32(0x4b400000));
  const __m256i n1 = _mm256_srai_epi32(n, 1);
  const __m256i n2 = _mm256_sub_epi32(n, n1);
  const __m256i bias = _mm256_set1_epi32(127);
  const __m256 s1 = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(n1, bias), 23));
  const __m256 s2 = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(n2, bias), 23));
  return _mm256_mul_ps(_mm256_mul_ps(p, s1), s2);
}

static inline __m256 exp_core(__m256 x) {
  // max/min agree with the scalar compare-and-select for every non-NaN input (the bounds are
  // not zero); NaN lanes are replaced by the caller's nan_pass.
  __m256 xc = _mm256_max_ps(x, splat(coef::kExpMin));
  xc = _mm256_min_ps(xc, splat(coef::kExpMax));
  const __m256 magic = splat(coef::kRoundMagic);
  const __m256 t = fmadd(xc, splat(coef::kLog2e), magic);
  const __m256 n = _mm256_sub_ps(t, magic);
  const __m256 minus_n = negate(n);
  __m256 r = fmadd(minus_n, splat(coef::kLn2Hi), xc);
  r = fmadd(minus_n, splat(coef::kLn2Lo), r);
  __m256 p = splat(coef::kExp4);
  p = fmadd(p, r, splat(coef::kExp3));
  p = fmadd(p, r, splat(coef::kExp2));
  p = fmadd(p, r, splat(coef::kExp1));
  p = fmadd(p, r, splat(coef::kExp0));
  p = fmadd(p, r, splat(1.0f));
  p = fmadd(p, r, splat(1.0f));
  return scale_by_pow2(p, t);
}

static inline __m256 erf_small(__m256 x) {
  const __m256 s = _mm256_mul_ps(x, x);
  __m256 p = splat(coef::kErf6);
  p = fmadd(p, s, splat(coef::kErf5));
  p = fmadd(p, s, splat(coef::kErf4));
  p = fmadd(p, s, splat(coef::kErf3));
  p = fmadd(p, s, splat(coef::kErf2));
  p = fmadd(p, s, splat(coef::kErf1));
  p = fmadd(p, s, splat(coef::kErf0));
  return fmadd(x, p, x);
}

static inline __m256 erfc_large(__m256 a) {
  const __m256 ac = _mm256_min_ps(a, splat(coef::kErfcMax));
  const __m256 u = _mm256_sub_ps(ac, splat(coef::kErfcCentre));
  __m256 q = splat(coef::kErfc9);
  q = fmadd(q, u, splat(coef::kErfc8));
  q = fmadd(q, u, splat(coef::kErfc7));
  q = fmadd(q, u, splat(coef::kErfc6));
  q = fmadd(q, u, splat(coef::kErfc5));
  q = fmadd(q, u, splat(coef::kErfc4));
  q = fmadd(q, u, splat(coef::kErfc3));
  q = fmadd(q, u, splat(coef::kErfc2));
  q = fmadd(q, u, splat(coef::kErfc1));
  q = fmadd(q, u, splat(coef::kErfc0));
  return exp_core(fmadd(negate(ac), ac, q));
}

}  // namespace detail_avx2

static inline __m256 exp_f32x8(__m256 x) {
  return detail_avx2::nan_pass(x, detail_avx2::exp_core(x));
}

static inline __m256 sigmoid_f32x8(__m256 x) {
  using namespace detail_avx2;
  const __m256 e = exp_core(negate(abs_bits(x)));
  const __m256 num = select(less(x, splat(0.0f)), e, splat(1.0f));
  return nan_pass(x, _mm256_div_ps(num, _mm256_add_ps(splat(1.0f), e)));
}

static inline __m256 silu_f32x8(__m256 x) {
  using namespace detail_avx2;
  const __m256 e = exp_core(negate(abs_bits(x)));
  const __m256 num = select(less(x, splat(0.0f)), e, splat(1.0f));
  const __m256 xc = _mm256_max_ps(x, splat(-coef::kMaxFinite));
  return nan_pass(x, _mm256_div_ps(_mm256_mul_ps(xc, num), _mm256_add_ps(splat(1.0f), e)));
}

static inline __m256 quick_gelu_f32x8(__m256 x) {
  using namespace detail_avx2;
  const __m256 t = _mm256_mul_ps(splat(coef::kQuickGeluAlpha), x);
  const __m256 e = exp_core(negate(abs_bits(t)));
  const __m256 num = select(less(t, splat(0.0f)), e, splat(1.0f));
  const __m256 xc = _mm256_max_ps(x, splat(-coef::kMaxFinite));
  return nan_pass(x, _mm256_div_ps(_mm256_mul_ps(xc, num), _mm256_add_ps(splat(1.0f), e)));
}

static inline __m256 tanh_f32x8(__m256 x) {
  using namespace detail_avx2;
  const __m256 a = abs_bits(x);
  const __m256 s = _mm256_mul_ps(a, a);
  __m256 p = splat(coef::kTanh4);
  p = fmadd(p, s, splat(coef::kTanh3));
  p = fmadd(p, s, splat(coef::kTanh2));
  p = fmadd(p, s, splat(coef::kTanh1));
  p = fmadd(p, s, splat(coef::kTanh0));
  const __m256 small = fmadd(_mm256_mul_ps(a, s), p, a);
  const __m256 e = exp_core(_mm256_add_ps(a, a));
  const __m256 large =
      _mm256_sub_ps(splat(1.0f), _mm256_div_ps(splat(2.0f), _mm256_add_ps(e, splat(1.0f))));
  const __m256 y = select(less(a, splat(coef::kTanhSmall)), small, large);
  return nan_pass(x, with_sign_of(y, x));
}

static inline __m256 erf_f32x8(__m256 x) {
  using namespace detail_avx2;
  const __m256 a = abs_bits(x);
  const __m256 small = erf_small(x);
  const __m256 large = with_sign_of(_mm256_sub_ps(splat(1.0f), erfc_large(a)), x);
  const __m256 y = select(less(a, splat(coef::kErfSmall)), small, large);
  return nan_pass(x, y);
}

static inline __m256 gelu_f32x8(__m256 x) {
  using namespace detail_avx2;
  const __m256 z = _mm256_mul_ps(x, splat(coef::kSqrtHalf));
  const __m256 a = abs_bits(z);
  const __m256 phi_small = fmadd(erf_small(z), splat(0.5f), splat(0.5f));
  const __m256 c = _mm256_andnot_ps(greater(a, splat(coef::kErfcMax)), erfc_large(a));
  const __m256 half_c = _mm256_mul_ps(splat(0.5f), c);
  const __m256 phi_large = select(less(z, splat(0.0f)), half_c, _mm256_sub_ps(splat(1.0f), half_c));
  const __m256 phi = select(less(a, splat(coef::kGeluSmall)), phi_small, phi_large);
  const __m256 xc = _mm256_max_ps(x, splat(-coef::kMaxFinite));
  return nan_pass(x, _mm256_mul_ps(xc, phi));
}

static inline __m256 rsqrt_f32x8(__m256 x) {
  return _mm256_div_ps(_mm256_set1_ps(1.0f), _mm256_sqrt_ps(x));
}

}  // namespace dvr::math
