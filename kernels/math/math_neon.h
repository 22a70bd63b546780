#pragma once
// The project's float transcendentals on 4 lanes (aarch64 Advanced SIMD). Each function performs,
// lane by lane, exactly the operations of its math_scalar.h counterpart in the same order, so
// results are bit-identical to the scalar reference; see math_scalar.h for the algorithms and error
// bounds. Functions are `static` so that copies compiled with other ISA flags never merge across
// translation units.
#include <arm_neon.h>

#include "kernels/math/math_coeffs.h"

namespace dvr::math {

namespace detail_neon {

static inline float32x4_t splat(float v) { return vdupq_n_f32(v); }

static inline float32x4_t fmadd(float32x4_t a, float32x4_t b, float32x4_t c) {
  return vfmaq_f32(c, a, b);
}

// mask ? if_true : if_false, bit for bit.
static inline float32x4_t select(uint32x4_t mask, float32x4_t if_true, float32x4_t if_false) {
  return vbslq_f32(mask, if_true, if_false);
}

static inline uint32x4_t less(float32x4_t a, float32x4_t b) { return vcltq_f32(a, b); }
static inline uint32x4_t greater(float32x4_t a, float32x4_t b) { return vcgtq_f32(a, b); }

static inline float32x4_t abs_bits(float32x4_t x) {
  return vreinterpretq_f32_u32(vandq_u32(vreinterpretq_u32_f32(x), vdupq_n_u32(0x7fffffffu)));
}

static inline float32x4_t negate(float32x4_t x) {
  return vreinterpretq_f32_u32(veorq_u32(vreinterpretq_u32_f32(x), vdupq_n_u32(0x80000000u)));
}

static inline float32x4_t with_sign_of(float32x4_t magnitude, float32x4_t sign_source) {
  const uint32x4_t sign = vandq_u32(vreinterpretq_u32_f32(sign_source), vdupq_n_u32(0x80000000u));
  return vreinterpretq_f32_u32(vorrq_u32(vreinterpretq_u32_f32(magnitude), sign));
}

static inline float32x4_t nan_pass(float32x4_t x, float32x4_t y) {
  return select(vceqq_f32(x, x), y, x);
}

static inline float32x4_t scale_by_pow2(float32x4_t p, float32x4_t t) {
  const int32x4_t n = vsubq_s32(vreinterpretq_s32_f32(t), vdupq_n_s32(0x4b400000));
  const int32x4_t n1 = vshrq_n_s32(n, 1);
  const int32x4_t n2 = vsubq_s32(n, n1);
  const int32x4_t bias = vdupq_n_s32(127);
  const float32x4_t s1 = vreinterpretq_f32_s32(vshlq_n_s32(vaddq_s32(n1, bias), 23));
  const float32x4_t s2 = vreinterpretq_f32_s32(vshlq_n_s32(vaddq_s32(n2, bias), 23));
  return vmulq_f32(vmulq_f32(p, s1), s2);
}

static inline float32x4_t exp_core(float32x4_t x) {
  // max/min agree with the scalar compare-and-select for every non-NaN input (the bounds are
  // not zero); NaN lanes are replaced by the caller's nan_pass.
  float32x4_t xc = vmaxq_f32(x, splat(coef::kExpMin));
  xc = vminq_f32(xc, splat(coef::kExpMax));
  const float32x4_t magic = splat(coef::kRoundMagic);
  const float32x4_t t = fmadd(xc, splat(coef::kLog2e), magic);
  const float32x4_t n = vsubq_f32(t, magic);
  const float32x4_t minus_n = negate(n);
  float32x4_t r = fmadd(minus_n, splat(coef::kLn2Hi), xc);
  r = fmadd(minus_n, splat(coef::kLn2Lo), r);
  float32x4_t p = splat(coef::kExp4);
  p = fmadd(p, r, splat(coef::kExp3));
  p = fmadd(p, r, splat(coef::kExp2));
  p = fmadd(p, r, splat(coef::kExp1));
  p = fmadd(p, r, splat(coef::kExp0));
  p = fmadd(p, r, splat(1.0f));
  p = fmadd(p, r, splat(1.0f));
  return scale_by_pow2(p, t);
}

static inline float32x4_t erf_small(float32x4_t x) {
  const float32x4_t s = vmulq_f32(x, x);
  float32x4_t p = splat(coef::kErf6);
  p = fmadd(p, s, splat(coef::kErf5));
  p = fmadd(p, s, splat(coef::kErf4));
  p = fmadd(p, s, splat(coef::kErf3));
  p = fmadd(p, s, splat(coef::kErf2));
  p = fmadd(p, s, splat(coef::kErf1));
  p = fmadd(p, s, splat(coef::kErf0));
  return fmadd(x, p, x);
}

static inline float32x4_t erfc_large(float32x4_t a) {
  const float32x4_t ac = vminq_f32(a, splat(coef::kErfcMax));
  const float32x4_t u = vsubq_f32(ac, splat(coef::kErfcCentre));
  float32x4_t q = splat(coef::kErfc9);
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

}  // namespace detail_neon

static inline float32x4_t exp_f32x4(float32x4_t x) {
  return detail_neon::nan_pass(x, detail_neon::exp_core(x));
}

static inline float32x4_t sigmoid_f32x4(float32x4_t x) {
  using namespace detail_neon;
  const float32x4_t e = exp_core(negate(abs_bits(x)));
  const float32x4_t num = select(less(x, splat(0.0f)), e, splat(1.0f));
  return nan_pass(x, vdivq_f32(num, vaddq_f32(splat(1.0f), e)));
}

static inline float32x4_t silu_f32x4(float32x4_t x) {
  using namespace detail_neon;
  const float32x4_t e = exp_core(negate(abs_bits(x)));
  const float32x4_t num = select(less(x, splat(0.0f)), e, splat(1.0f));
  const float32x4_t xc = vmaxq_f32(x, splat(-coef::kMaxFinite));
  return nan_pass(x, vdivq_f32(vmulq_f32(xc, num), vaddq_f32(splat(1.0f), e)));
}

static inline float32x4_t quick_gelu_f32x4(float32x4_t x) {
  using namespace detail_neon;
  const float32x4_t t = vmulq_f32(splat(coef::kQuickGeluAlpha), x);
  const float32x4_t e = exp_core(negate(abs_bits(t)));
  const float32x4_t num = select(less(t, splat(0.0f)), e, splat(1.0f));
  const float32x4_t xc = vmaxq_f32(x, splat(-coef::kMaxFinite));
  return nan_pass(x, vdivq_f32(vmulq_f32(xc, num), vaddq_f32(splat(1.0f), e)));
}

static inline float32x4_t tanh_f32x4(float32x4_t x) {
  using namespace detail_neon;
  const float32x4_t a = abs_bits(x);
  const float32x4_t s = vmulq_f32(a, a);
  float32x4_t p = splat(coef::kTanh4);
  p = fmadd(p, s, splat(coef::kTanh3));
  p = fmadd(p, s, splat(coef::kTanh2));
  p = fmadd(p, s, splat(coef::kTanh1));
  p = fmadd(p, s, splat(coef::kTanh0));
  const float32x4_t small = fmadd(vmulq_f32(a, s), p, a);
  const float32x4_t e = exp_core(vaddq_f32(a, a));
  const float32x4_t large =
      vsubq_f32(splat(1.0f), vdivq_f32(splat(2.0f), vaddq_f32(e, splat(1.0f))));
  const float32x4_t y = select(less(a, splat(coef::kTanhSmall)), small, large);
  return nan_pass(x, with_sign_of(y, x));
}

static inline float32x4_t erf_f32x4(float32x4_t x) {
  using namespace detail_neon;
  const float32x4_t a = abs_bits(x);
  const float32x4_t small = erf_small(x);
  const float32x4_t large = with_sign_of(vsubq_f32(splat(1.0f), erfc_large(a)), x);
  const float32x4_t y = select(less(a, splat(coef::kErfSmall)), small, large);
  return nan_pass(x, y);
}

static inline float32x4_t gelu_f32x4(float32x4_t x) {
  using namespace detail_neon;
  const float32x4_t z = vmulq_f32(x, splat(coef::kSqrtHalf));
  const float32x4_t a = abs_bits(z);
  const float32x4_t phi_small = fmadd(erf_small(z), splat(0.5f), splat(0.5f));
  const float32x4_t c = vreinterpretq_f32_u32(
      vbicq_u32(vreinterpretq_u32_f32(erfc_large(a)), greater(a, splat(coef::kErfcMax))));
  const float32x4_t half_c = vmulq_f32(splat(0.5f), c);
  const float32x4_t phi_large =
      select(less(z, splat(0.0f)), half_c, vsubq_f32(splat(1.0f), half_c));
  const float32x4_t phi = select(less(a, splat(coef::kGeluSmall)), phi_small, phi_large);
  const float32x4_t xc = vmaxq_f32(x, splat(-coef::kMaxFinite));
  return nan_pass(x, vmulq_f32(xc, phi));
}

static inline float32x4_t rsqrt_f32x4(float32x4_t x) {
  return vdivq_f32(vdupq_n_f32(1.0f), vsqrtq_f32(x));
}

}  // namespace dvr::math
