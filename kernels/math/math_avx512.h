#pragma once
// The project's float transcendentals on 16 lanes (AVX-512 F + DQ). Each function performs, lane
// by lane, exactly the operations of its math_scalar.h counterpart in the same order, so results
// are bit-identical to the scalar reference; see math_scalar.h for the algorithms and error bounds.
// Needs -mavx512f -mavx512dq; functions are `static` so that copies compiled with other ISA flags
// never merge across translation units.
#include <immintrin.h>

#include "kernels/math/math_coeffs.h"

// GCC 12 reports the self-initialised _mm512_undefined_ps() inside its own intrinsics (sqrt,
// conversions) as maybe-uninitialized wherever they are inlined; the warning is spurious.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

namespace dvr::math {

namespace detail_avx512 {

static inline __m512 splat(float v) { return _mm512_set1_ps(v); }

static inline __m512 fmadd(__m512 a, __m512 b, __m512 c) { return _mm512_fmadd_ps(a, b, c); }

// mask ? if_true : if_false, bit for bit.
static inline __m512 select(__mmask16 mask, __m512 if_true, __m512 if_false) {
  return _mm512_mask_blend_ps(mask, if_false, if_true);
}

static inline __mmask16 less(__m512 a, __m512 b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
static inline __mmask16 greater(__m512 a, __m512 b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }

static inline __m512 abs_bits(__m512 x) {
  return _mm512_and_ps(x, _mm512_castsi512_ps(_mm512_set1_epi32(0x7fffffff)));
}

static inline __m512 negate(__m512 x) { return _mm512_xor_ps(x, splat(-0.0f)); }

static inline __m512 with_sign_of(__m512 magnitude, __m512 sign_source) {
  return _mm512_or_ps(magnitude, _mm512_and_ps(sign_source, splat(-0.0f)));
}

static inline __m512 nan_pass(__m512 x, __m512 y) {
  return select(_mm512_cmp_ps_mask(x, x, _CMP_UNORD_Q), x, y);
}

static inline __m512 scale_by_pow2(__m512 p, __m512 t) {
  const __m512i n = _mm512_sub_epi32(_mm512_castps_si512(t), _mm512_set1_epi32(0x4b400000));
  const __m512i n1 = _mm512_srai_epi32(n, 1);
  const __m512i n2 = _mm512_sub_epi32(n, n1);
  const __m512i bias = _mm512_set1_epi32(127);
  const __m512 s1 = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_add_epi32(n1, bias), 23));
  const __m512 s2 = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_add_epi32(n2, bias), 23));
  return _mm512_mul_ps(_mm512_mul_ps(p, s1), s2);
}

static inline __m512 exp_core(__m512 x) {
  // max/min agree with the scalar compare-and-select for every non-NaN input (the bounds are
  // not zero); NaN lanes are replaced by the caller's nan_pass.
  __m512 xc = _mm512_max_ps(x, splat(coef::kExpMin));
  xc = _mm512_min_ps(xc, splat(coef::kExpMax));
  const __m512 magic = splat(coef::kRoundMagic);
  const __m512 t = fmadd(xc, splat(coef::kLog2e), magic);
  const __m512 n = _mm512_sub_ps(t, magic);
  const __m512 minus_n = negate(n);
  __m512 r = fmadd(minus_n, splat(coef::kLn2Hi), xc);
  r = fmadd(minus_n, splat(coef::kLn2Lo), r);
  __m512 p = splat(coef::kExp4);
  p = fmadd(p, r, splat(coef::kExp3));
  p = fmadd(p, r, splat(coef::kExp2));
  p = fmadd(p, r, splat(coef::kExp1));
  p = fmadd(p, r, splat(coef::kExp0));
  p = fmadd(p, r, splat(1.0f));
  p = fmadd(p, r, splat(1.0f));
  return scale_by_pow2(p, t);
}

static inline __m512 erf_small(__m512 x) {
  const __m512 s = _mm512_mul_ps(x, x);
  __m512 p = splat(coef::kErf6);
  p = fmadd(p, s, splat(coef::kErf5));
  p = fmadd(p, s, splat(coef::kErf4));
  p = fmadd(p, s, splat(coef::kErf3));
  p = fmadd(p, s, splat(coef::kErf2));
  p = fmadd(p, s, splat(coef::kErf1));
  p = fmadd(p, s, splat(coef::kErf0));
  return fmadd(x, p, x);
}

static inline __m512 erfc_large(__m512 a) {
  const __m512 ac = _mm512_min_ps(a, splat(coef::kErfcMax));
  const __m512 u = _mm512_sub_ps(ac, splat(coef::kErfcCentre));
  __m512 q = splat(coef::kErfc9);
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

}  // namespace detail_avx512

static inline __m512 exp_f32x16(__m512 x) {
  return detail_avx512::nan_pass(x, detail_avx512::exp_core(x));
}

static inline __m512 sigmoid_f32x16(__m512 x) {
  using namespace detail_avx512;
  const __m512 e = exp_core(negate(abs_bits(x)));
  const __m512 num = select(less(x, splat(0.0f)), e, splat(1.0f));
  return nan_pass(x, _mm512_div_ps(num, _mm512_add_ps(splat(1.0f), e)));
}

static inline __m512 silu_f32x16(__m512 x) {
  using namespace detail_avx512;
  const __m512 e = exp_core(negate(abs_bits(x)));
  const __m512 num = select(less(x, splat(0.0f)), e, splat(1.0f));
  const __m512 xc = _mm512_max_ps(x, splat(-coef::kMaxFinite));
  return nan_pass(x, _mm512_div_ps(_mm512_mul_ps(xc, num), _mm512_add_ps(splat(1.0f), e)));
}

static inline __m512 quick_gelu_f32x16(__m512 x) {
  using namespace detail_avx512;
  const __m512 t = _mm512_mul_ps(splat(coef::kQuickGeluAlpha), x);
  const __m512 e = exp_core(negate(abs_bits(t)));
  const __m512 num = select(less(t, splat(0.0f)), e, splat(1.0f));
  const __m512 xc = _mm512_max_ps(x, splat(-coef::kMaxFinite));
  return nan_pass(x, _mm512_div_ps(_mm512_mul_ps(xc, num), _mm512_add_ps(splat(1.0f), e)));
}

static inline __m512 tanh_f32x16(__m512 x) {
  using namespace detail_avx512;
  const __m512 a = abs_bits(x);
  const __m512 s = _mm512_mul_ps(a, a);
  __m512 p = splat(coef::kTanh4);
  p = fmadd(p, s, splat(coef::kTanh3));
  p = fmadd(p, s, splat(coef::kTanh2));
  p = fmadd(p, s, splat(coef::kTanh1));
  p = fmadd(p, s, splat(coef::kTanh0));
  const __m512 small = fmadd(_mm512_mul_ps(a, s), p, a);
  const __m512 e = exp_core(_mm512_add_ps(a, a));
  const __m512 large =
      _mm512_sub_ps(splat(1.0f), _mm512_div_ps(splat(2.0f), _mm512_add_ps(e, splat(1.0f))));
  const __m512 y = select(less(a, splat(coef::kTanhSmall)), small, large);
  return nan_pass(x, with_sign_of(y, x));
}

static inline __m512 erf_f32x16(__m512 x) {
  using namespace detail_avx512;
  const __m512 a = abs_bits(x);
  const __m512 small = erf_small(x);
  const __m512 large = with_sign_of(_mm512_sub_ps(splat(1.0f), erfc_large(a)), x);
  const __m512 y = select(less(a, splat(coef::kErfSmall)), small, large);
  return nan_pass(x, y);
}

static inline __m512 gelu_f32x16(__m512 x) {
  using namespace detail_avx512;
  const __m512 z = _mm512_mul_ps(x, splat(coef::kSqrtHalf));
  const __m512 a = abs_bits(z);
  const __m512 phi_small = fmadd(erf_small(z), splat(0.5f), splat(0.5f));
  const __m512 c = _mm512_maskz_mov_ps(static_cast<__mmask16>(~greater(a, splat(coef::kErfcMax))),
                                       erfc_large(a));
  const __m512 half_c = _mm512_mul_ps(splat(0.5f), c);
  const __m512 phi_large = select(less(z, splat(0.0f)), half_c, _mm512_sub_ps(splat(1.0f), half_c));
  const __m512 phi = select(less(a, splat(coef::kGeluSmall)), phi_small, phi_large);
  const __m512 xc = _mm512_max_ps(x, splat(-coef::kMaxFinite));
  return nan_pass(x, _mm512_mul_ps(xc, phi));
}

static inline __m512 rsqrt_f32x16(__m512 x) {
  return _mm512_div_ps(_mm512_set1_ps(1.0f), _mm512_sqrt_ps(x));
}

}  // namespace dvr::math
