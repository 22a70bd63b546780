#pragma once
// Constants of the project's float approximations (kernels/math). Every ISA version reads them from
// here, so the scalar reference and the SIMD versions cannot drift apart.
//
// Polynomial coefficients are near-minimax fits made in double precision (least squares on
// Chebyshev nodes, reweighted towards equal ripple), then rounded to float; the errors quoted in
// math_scalar.h were measured with these rounded values.
namespace dvr::math::coef {

// exp: x = n ln2 + r, |r| <= ln2 / 2; exp(r) ~ 1 + r + r^2 (e0 + e1 r + e2 r^2 + e3 r^3 + e4 r^4).
constexpr float kLog2e = 0x1.715476p+0f;
constexpr float kLn2Hi = 0x1.62e430p-1f;    // float(ln 2)
constexpr float kLn2Lo = -0x1.05c610p-29f;  // float(ln 2 - kLn2Hi)
// 1.5 * 2^23: adding it to |v| < 2^22 rounds v to the nearest integer (ties to even) and leaves
// that integer in the low mantissa bits.
constexpr float kRoundMagic = 0x1.8p+23f;
// Inputs are clamped to [kExpMin, kExpMax]: below, the result rounds to +0; above, to +inf.
constexpr float kExpMin = -104.0f;
constexpr float kExpMax = 89.0f;
constexpr float kExp0 = 0x1.000000p-1f;
constexpr float kExp1 = 0x1.55549ap-3f;
constexpr float kExp2 = 0x1.55561ep-5f;
constexpr float kExp3 = 0x1.123660p-7f;
constexpr float kExp4 = 0x1.6c048cp-10f;

// tanh for |x| < kTanhSmall: |x| + |x|^3 (t0 + t1 s + t2 s^2 + t3 s^3 + t4 s^4), s = x^2.
// Above it: 1 - 2 / (exp(2|x|) + 1).
constexpr float kTanhSmall = 0.55f;
constexpr float kTanh0 = -0x1.55554cp-2f;
constexpr float kTanh1 = 0x1.110d5ep-3f;
constexpr float kTanh2 = -0x1.b93060p-5f;
constexpr float kTanh3 = 0x1.5978dep-6f;
constexpr float kTanh4 = -0x1.9c69eap-8f;

// erf for |x| < kErfSmall: x + x (r0 + r1 s + ... + r6 s^6), s = x^2 (r0 = 2 / sqrt(pi) - 1, so
// the large leading term is exact).
constexpr float kErfSmall = 1.0f;
constexpr float kErf0 = 0x1.06ebaap-3f;
constexpr float kErf1 = -0x1.812740p-2f;
constexpr float kErf2 = 0x1.ce2d2cp-4f;
constexpr float kErf3 = -0x1.b7fc94p-6f;
constexpr float kErf4 = 0x1.5420bap-8f;
constexpr float kErf5 = -0x1.a4b638p-11f;
constexpr float kErf6 = 0x1.4b65e4p-14f;
// erfc for kGeluSmall <= a <= kErfcMax: exp(fma(-a, a, W(u))), W(u) = q0 + q1 u + ... + q9 u^9,
// u = a - kErfcCentre (a fit of log erfc(a) + a^2 on [0.5, 4]; the a^2 term is exact in the
// FMA). Above kErfcMax erf rounds to 1 and erfc is taken as 0. gelu switches to it at
// kGeluSmall, where 0.5 + 0.5 erf(z) would start to cancel for z < 0.
constexpr float kGeluSmall = 0.5f;
constexpr float kErfcMax = 4.0f;
constexpr float kErfcCentre = 2.25f;
constexpr float kErfc0 = -0x1.77079cp+0f;
constexpr float kErfc1 = -0x1.881a74p-2f;
constexpr float kErfc2 = 0x1.0ac956p-4f;
constexpr float kErfc3 = -0x1.b44b4ap-7f;
constexpr float kErfc4 = 0x1.6ae7d4p-9f;
constexpr float kErfc5 = -0x1.215c28p-11f;
constexpr float kErfc6 = 0x1.b82662p-14f;
constexpr float kErfc7 = -0x1.328308p-16f;
constexpr float kErfc8 = 0x1.567f9cp-20f;
constexpr float kErfc9 = 0x1.5c041ap-22f;

constexpr float kSqrtHalf = 0x1.6a09e6p-1f;  // float(1 / sqrt 2)
constexpr float kQuickGeluAlpha = 1.702f;
constexpr float kMaxFinite = 0x1.fffffep+127f;

}  // namespace dvr::math::coef
