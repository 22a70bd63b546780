#pragma once
// The project's float transcendentals, scalar reference. math_avx2.h, math_avx512.h and
// math_neon.h perform exactly the same IEEE operations in the same order, lane by lane, so every
// version returns the same bits for every input (tests/kernels/test_math.cpp checks this).
//
// Only correctly rounded IEEE operations are used: +, -, *, /, sqrt, fused multiply-add, compares,
// selects and bit operations. No libm, no hardware estimates. Selects are bitwise (c ? a : b), so a
// value computed in a discarded branch never reaches the result; min/max are used only where both
// operands are ordinary numbers and never both zero, where every ISA agrees.
//
// Algorithms (constants in math_coeffs.h):
//   exp(x)     clamp x to [-104, 89]; t = fma(x, log2 e, 1.5*2^23) rounds n = rint(x log2 e) into
//              the mantissa of t; r = fma(-n, ln2_hi, x) (exact), r = fma(-n, ln2_lo, r);
//              p = 1 + r + r^2 (e0 + ... + e4 r^4) in Horner form (p = ((((e4 r + e3) r + e2) r
//              + e1) r + e0) r + 1) r + 1 with explicit FMAs); y = (p * 2^n1) * 2^n2 with
//              n1 = n >> 1, n2 = n - n1, each power built from exponent bits. The split keeps
//              both factors normal, so underflow to subnormals and overflow to +inf happen in the
//              last multiply with IEEE rounding.
//   sigmoid(x) e = exp(-|x|); (x < 0 ? e : 1) / (1 + e).
//   silu(x)    (x' (x < 0 ? e : 1)) / (1 + e), e = exp(-|x|), x' = max(x, -FLT_MAX) so that
//              silu(-inf) = -0 rather than NaN.
//   quick_gelu x sigmoid(1.702 x): t = 1.702 x, e = exp(-|t|), (x' (t < 0 ? e : 1)) / (1 + e).
//   tanh(x)    a = |x|; a < 0.55: a + (a s) T(s), s = a^2; else 1 - 2 / (exp(2a) + 1); sign of x.
//   erf(x)     a = |x|; a < 1: fma(x, P(x^2), x); else 1 - erfc(min(a, 4)) with the sign of x,
//              erfc(a) = exp(fma(-a, a, W(a - 2.25))), W fitting log erfc(a) + a^2 on [0.5, 4].
//   gelu(x)    x Phi(x), Phi(x) = 0.5 erfc(-x / sqrt 2) evaluated so that the negative tail keeps
//              its relative accuracy: z = x / sqrt 2, a = |z|; a < 0.5: fma(erf(z), 0.5, 0.5);
//              else c = erfc(min(a, 4)) (0 for a > 4), Phi = 0.5 c for z < 0, 1 - 0.5 c
//              otherwise; x clamped to >= -FLT_MAX so that gelu(-inf) = -0.
//   rsqrt(x)   1 / sqrt(x) (correctly rounded sqrt, then a correctly rounded division).
// NaN inputs are returned unchanged (same bits) by every function.
//
// Maximum error against double precision (ulp = spacing of floats at the exact result), measured
// by tests/kernels/test_math.cpp (MathAccuracy.*): (E) over every float of the domain
// (DVR_MATH_EXHAUSTIVE=1), (D) over every 97th float of it (DVR_MATH_STRIDE=97, 2e7-4e7 points).
// The tests check the bounds in the last column.
//   function    domain                         measured                 bound
//   exp         [-87.34, 88.72] (normal)       0.90 ulp (E)             1 ulp
//               [-104, -87.34] (subnormal)     1.2e-45 abs (E)          2^-149 abs
//               above 88.7228: +inf; below -104: +0
//   sigmoid     x >= -87.3                     2.40 ulp (E)             2.5 ulp
//               x < -87.3 (subnormal)          1.2e-45 abs (E)          2^-149 abs
//   silu        x >= -87.3                     3.34 ulp (E)             3.5 ulp
//               x < -87.3                      1.4e-43 abs (E)          2e-43 abs
//   quick_gelu  x >= -2                        4.1 ulp (D)              4.5 ulp
//               [-10, -2]                      17 ulp (D)               20 ulp
//               [-51.3, -10]                   64 ulp (D)               90 ulp
//               x < -51.3                      2.3e-42 abs (D)          4e-42 abs
//   tanh        all x                          1.5 ulp (D)              2 ulp
//   erf         all x                          1.06 ulp (D)             1.5 ulp
//   gelu        x >= -1.5                      7.1 ulp (D)              8 ulp
//               [-3, -1.5]                     13 ulp (D)               16 ulp
//               [-5.65, -3]                    40 ulp (D)               48 ulp
//               x < -5.65 (result -0)          4.4e-8 abs (D)           4.5e-8 abs
//   rsqrt       [FLT_MIN, FLT_MAX]             1.49 ulp (D)             1.5 ulp
// The growth in the left tails of quick_gelu and gelu is the functions' own conditioning: the
// rounding of 1.702 x (of x / sqrt 2) is a relative input error of 2^-24, which the result
// amplifies by |1.702 x| (by ~x^2). rsqrt of a negative number gives the CPU's default NaN (whose
// bits differ between x86 and ARM); no kernel passes one.
#include <cmath>
#include <cstdint>
#include <cstring>

#include "kernels/math/math_coeffs.h"

namespace dvr::math {

namespace detail_scalar {

static inline uint32_t bits_of(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

static inline float float_of(uint32_t u) {
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

static inline float abs_bits(float x) { return float_of(bits_of(x) & 0x7fffffffu); }

// |magnitude| with the sign bit of sign_source (magnitude's sign bit must be clear).
static inline float with_sign_of(float magnitude, float sign_source) {
  return float_of(bits_of(magnitude) | (bits_of(sign_source) & 0x80000000u));
}

// p * 2^n for the integer n held in the low bits of t (t = 1.5*2^23 + n), as two exact-exponent
// multiplies.
static inline float scale_by_pow2(float p, float t) {
  const int32_t n = static_cast<int32_t>(bits_of(t) - bits_of(coef::kRoundMagic));
  const int32_t n1 = n >> 1;
  const int32_t n2 = n - n1;
  const float s1 = float_of((static_cast<uint32_t>(n1) + 127u) << 23);
  const float s2 = float_of((static_cast<uint32_t>(n2) + 127u) << 23);
  return (p * s1) * s2;
}

// exp without the NaN pass-through (callers apply it once on their own input).
static inline float exp_core(float x) {
  float xc = x < coef::kExpMin ? coef::kExpMin : x;
  xc = xc > coef::kExpMax ? coef::kExpMax : xc;
  const float t = std::fma(xc, coef::kLog2e, coef::kRoundMagic);
  const float n = t - coef::kRoundMagic;
  float r = std::fma(-n, coef::kLn2Hi, xc);
  r = std::fma(-n, coef::kLn2Lo, r);
  float p = coef::kExp4;
  p = std::fma(p, r, coef::kExp3);
  p = std::fma(p, r, coef::kExp2);
  p = std::fma(p, r, coef::kExp1);
  p = std::fma(p, r, coef::kExp0);
  p = std::fma(p, r, 1.0f);
  p = std::fma(p, r, 1.0f);
  return scale_by_pow2(p, t);
}

// x + x P(x^2) ~ erf(x) for |x| < 1.
static inline float erf_small(float x) {
  const float s = x * x;
  float p = coef::kErf6;
  p = std::fma(p, s, coef::kErf5);
  p = std::fma(p, s, coef::kErf4);
  p = std::fma(p, s, coef::kErf3);
  p = std::fma(p, s, coef::kErf2);
  p = std::fma(p, s, coef::kErf1);
  p = std::fma(p, s, coef::kErf0);
  return std::fma(x, p, x);
}

// erfc(a) for 0.5 <= a <= 4 (a is clamped to at most 4 here).
static inline float erfc_large(float a) {
  const float ac = a > coef::kErfcMax ? coef::kErfcMax : a;
  const float u = ac - coef::kErfcCentre;
  float q = coef::kErfc9;
  q = std::fma(q, u, coef::kErfc8);
  q = std::fma(q, u, coef::kErfc7);
  q = std::fma(q, u, coef::kErfc6);
  q = std::fma(q, u, coef::kErfc5);
  q = std::fma(q, u, coef::kErfc4);
  q = std::fma(q, u, coef::kErfc3);
  q = std::fma(q, u, coef::kErfc2);
  q = std::fma(q, u, coef::kErfc1);
  q = std::fma(q, u, coef::kErfc0);
  return exp_core(std::fma(-ac, ac, q));
}

static inline float nan_pass(float x, float y) { return x != x ? x : y; }

}  // namespace detail_scalar

static inline float exp_f32(float x) {
  return detail_scalar::nan_pass(x, detail_scalar::exp_core(x));
}

// sigmoid(t) = num / (1 + e) with e = exp(-|t|), num = e for t < 0 and 1 otherwise: exp never
// overflows, so the left tail keeps its relative accuracy.
static inline float sigmoid_f32(float x) {
  using namespace detail_scalar;
  const float e = exp_core(-abs_bits(x));
  const float num = x < 0.0f ? e : 1.0f;
  return nan_pass(x, num / (1.0f + e));
}

static inline float silu_f32(float x) {
  using namespace detail_scalar;
  const float e = exp_core(-abs_bits(x));
  const float num = x < 0.0f ? e : 1.0f;
  const float xc = x < -coef::kMaxFinite ? -coef::kMaxFinite : x;
  return nan_pass(x, (xc * num) / (1.0f + e));
}

static inline float quick_gelu_f32(float x) {
  using namespace detail_scalar;
  const float t = coef::kQuickGeluAlpha * x;
  const float e = exp_core(-abs_bits(t));
  const float num = t < 0.0f ? e : 1.0f;
  const float xc = x < -coef::kMaxFinite ? -coef::kMaxFinite : x;
  return nan_pass(x, (xc * num) / (1.0f + e));
}

static inline float tanh_f32(float x) {
  using namespace detail_scalar;
  const float a = abs_bits(x);
  const float s = a * a;
  float p = coef::kTanh4;
  p = std::fma(p, s, coef::kTanh3);
  p = std::fma(p, s, coef::kTanh2);
  p = std::fma(p, s, coef::kTanh1);
  p = std::fma(p, s, coef::kTanh0);
  const float small = std::fma(a * s, p, a);
  const float e = exp_core(a + a);
  const float large = 1.0f - 2.0f / (e + 1.0f);
  const float y = a < coef::kTanhSmall ? small : large;
  return nan_pass(x, with_sign_of(y, x));
}

static inline float erf_f32(float x) {
  using namespace detail_scalar;
  const float a = abs_bits(x);
  const float small = erf_small(x);
  const float large = with_sign_of(1.0f - erfc_large(a), x);
  const float y = a < coef::kErfSmall ? small : large;
  return nan_pass(x, y);
}

static inline float gelu_f32(float x) {
  using namespace detail_scalar;
  const float z = x * coef::kSqrtHalf;
  const float a = abs_bits(z);
  const float phi_small = std::fma(erf_small(z), 0.5f, 0.5f);
  float c = erfc_large(a);
  c = a > coef::kErfcMax ? 0.0f : c;
  const float half_c = 0.5f * c;
  const float phi_large = z < 0.0f ? half_c : 1.0f - half_c;
  const float phi = a < coef::kGeluSmall ? phi_small : phi_large;
  const float xc = x < -coef::kMaxFinite ? -coef::kMaxFinite : x;
  return nan_pass(x, xc * phi);
}

static inline float rsqrt_f32(float x) { return 1.0f / std::sqrt(x); }

}  // namespace dvr::math
