// kernels/math: the scalar reference agrees with double precision within the bounds documented in
// math_scalar.h, limits and special values are what the header says, and every SIMD version
// returns the scalar reference's bits for a dense sweep over all float bit patterns.
//
// The accuracy sweeps visit every float of each domain when DVR_MATH_EXHAUSTIVE=1, every
// DVR_MATH_STRIDE-th float when that is set, and every 997th float otherwise (every 9973rd under
// emulation). The bounds in math_scalar.h were measured with DVR_MATH_EXHAUSTIVE=1 or
// DVR_MATH_STRIDE=97.
#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "kernels/core/cpu_features.h"
#include "kernels/math/math_scalar.h"
#include "tests/kernels/math_probes.h"

namespace dvr {
namespace {

using test::MathFn;

float float_of(uint32_t u) {
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

uint32_t bits_of(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

// Floats in increasing order map to increasing integers.
int64_t ordinal(float f) {
  const uint32_t u = bits_of(f);
  return (u & 0x80000000u) ? -static_cast<int64_t>(u & 0x7fffffffu) : static_cast<int64_t>(u);
}

float from_ordinal(int64_t o) {
  return o < 0 ? float_of(static_cast<uint32_t>(-o) | 0x80000000u)
               : float_of(static_cast<uint32_t>(o));
}

int64_t sweep_stride() {
  const char* e = std::getenv("DVR_MATH_EXHAUSTIVE");
  if (e && std::string(e) == "1") return 1;
  const char* s = std::getenv("DVR_MATH_STRIDE");
  if (s && std::atoll(s) > 0) return std::atoll(s);
#if defined(DVR_TEST_EMULATED)
  return 9973;
#else
  return 997;
#endif
}

float scalar_fn(MathFn f, float x) {
  switch (f) {
    case MathFn::exp:
      return math::exp_f32(x);
    case MathFn::sigmoid:
      return math::sigmoid_f32(x);
    case MathFn::silu:
      return math::silu_f32(x);
    case MathFn::quick_gelu:
      return math::quick_gelu_f32(x);
    case MathFn::tanh:
      return math::tanh_f32(x);
    case MathFn::erf:
      return math::erf_f32(x);
    case MathFn::gelu:
      return math::gelu_f32(x);
    case MathFn::rsqrt:
      return math::rsqrt_f32(x);
  }
  return x;
}

// Straightforward double-precision definitions.
double reference(MathFn f, double x) {
  switch (f) {
    case MathFn::exp:
      return std::exp(x);
    case MathFn::sigmoid:
      return 1.0 / (1.0 + std::exp(-x));
    case MathFn::silu:
      return x / (1.0 + std::exp(-x));
    case MathFn::quick_gelu:
      return x / (1.0 + std::exp(-static_cast<double>(1.702f) * x));
    case MathFn::tanh:
      return std::tanh(x);
    case MathFn::erf:
      return std::erf(x);
    case MathFn::gelu:
      return 0.5 * x * std::erfc(-x / std::sqrt(2.0));
    case MathFn::rsqrt:
      return 1.0 / std::sqrt(x);
  }
  return x;
}

// Spacing of floats at the exact value r (subnormal spacing below FLT_MIN).
double ulp_at(double r) {
  const double a = std::fabs(r);
  if (a < FLT_MIN) return std::ldexp(1.0, -149);
  int e;
  std::frexp(a, &e);
  return std::ldexp(1.0, e - 24);
}

struct ErrorStats {
  double max_ulp = 0, max_abs = 0;
  float worst_x = 0;
  int64_t count = 0;
};

// Errors of the scalar reference over the floats of [lo, hi].
ErrorStats measure(MathFn f, float lo, float hi) {
  ErrorStats s;
  const int64_t stride = sweep_stride();
  for (int64_t o = ordinal(lo); o <= ordinal(hi); o += stride) {
    const float x = from_ordinal(o);
    const double r = reference(f, x);
    const double err = std::fabs(static_cast<double>(scalar_fn(f, x)) - r);
    const double u = err / ulp_at(r);
    if (!(u <= s.max_ulp)) {
      s.max_ulp = u;
      s.worst_x = x;
    }
    if (!(err <= s.max_abs)) s.max_abs = err;
    ++s.count;
  }
  std::printf("%s on [%.9g, %.9g]: max %.3f ulp (at %.9g), max abs %.3g, %lld floats\n",
              test::math_fn_name(f), lo, hi, s.max_ulp, s.worst_x, s.max_abs,
              static_cast<long long>(s.count));
  return s;
}

void expect_ulp_within(MathFn f, float lo, float hi, double bound) {
  const ErrorStats s = measure(f, lo, hi);
  EXPECT_LE(s.max_ulp, bound) << test::math_fn_name(f) << " on [" << lo << ", " << hi
                              << "]: worst at x = " << s.worst_x << " (" << s.count << " points)";
}

void expect_abs_within(MathFn f, float lo, float hi, double bound) {
  const ErrorStats s = measure(f, lo, hi);
  EXPECT_LE(s.max_abs, bound) << test::math_fn_name(f) << " on [" << lo << ", " << hi << "]";
}

constexpr float kInf = std::numeric_limits<float>::infinity();

TEST(MathAccuracy, ExpWithinOneUlpForNormalResults) {
  expect_ulp_within(MathFn::exp, -87.33654f, 88.72283f, 1.0);
}

TEST(MathAccuracy, ExpSubnormalResultsWithinOneSubnormalStep) {
  expect_abs_within(MathFn::exp, -104.0f, -87.33655f, std::ldexp(1.0, -149));
}

TEST(MathAccuracy, SigmoidWithinBound) { expect_ulp_within(MathFn::sigmoid, -87.3f, FLT_MAX, 2.5); }

TEST(MathAccuracy, SigmoidSubnormalTailWithinOneSubnormalStep) {
  expect_abs_within(MathFn::sigmoid, -FLT_MAX, -87.3f, std::ldexp(1.0, -149));
}

TEST(MathAccuracy, SiluWithinBound) {
  expect_ulp_within(MathFn::silu, -87.3f, FLT_MAX, 3.5);
  expect_abs_within(MathFn::silu, -FLT_MAX, -87.3f, 2e-43);
}

// quick_gelu rounds 1.702 x to float first; for x < 0 that relative error of 2^-24 is multiplied
// by |1.702 x| in the result (the function's own condition number), hence the growing bound.
TEST(MathAccuracy, QuickGeluWithinBound) {
  expect_ulp_within(MathFn::quick_gelu, -2.0f, FLT_MAX, 4.5);
  expect_ulp_within(MathFn::quick_gelu, -10.0f, -2.0f, 20.0);
  expect_ulp_within(MathFn::quick_gelu, -51.3f, -10.0f, 90.0);
  expect_abs_within(MathFn::quick_gelu, -FLT_MAX, -51.3f, 4e-42);
}

TEST(MathAccuracy, TanhWithinBound) { expect_ulp_within(MathFn::tanh, -FLT_MAX, FLT_MAX, 2.0); }

TEST(MathAccuracy, ErfWithinBound) { expect_ulp_within(MathFn::erf, -FLT_MAX, FLT_MAX, 1.5); }

// gelu's condition number grows like x^2 in the left tail (|x| ~ 5.6 turns a half-ulp change of x
// into ~16 ulp of gelu); below -5.65 the result, |gelu| < 4.5e-8, is flushed to -0.
TEST(MathAccuracy, GeluWithinBound) {
  expect_ulp_within(MathFn::gelu, -1.5f, FLT_MAX, 8.0);
  expect_ulp_within(MathFn::gelu, -3.0f, -1.5f, 16.0);
  expect_ulp_within(MathFn::gelu, -5.65f, -3.0f, 48.0);
  expect_abs_within(MathFn::gelu, -FLT_MAX, -5.65f, 4.5e-8);
}

// Two correctly rounded steps: half an ulp of the square root, seen through the division, can be
// up to one ulp of the result, plus half an ulp for the division.
TEST(MathAccuracy, RsqrtWithinOneAndAHalfUlp) {
  expect_ulp_within(MathFn::rsqrt, FLT_MIN, FLT_MAX, 1.5);
}

TEST(MathLimits, ExpOverflowsToInfinityAndUnderflowsToZero) {
  EXPECT_EQ(math::exp_f32(0.0f), 1.0f);
  EXPECT_EQ(math::exp_f32(-0.0f), 1.0f);
  EXPECT_EQ(math::exp_f32(88.73f), kInf);
  EXPECT_EQ(math::exp_f32(1000.0f), kInf);
  EXPECT_EQ(math::exp_f32(kInf), kInf);
  EXPECT_TRUE(std::isfinite(math::exp_f32(88.72283f)));
  EXPECT_EQ(bits_of(math::exp_f32(-104.0f)), 0u);
  EXPECT_EQ(bits_of(math::exp_f32(-kInf)), 0u);
  EXPECT_GT(math::exp_f32(-103.0f), 0.0f);  // gradual underflow, not a flush
}

TEST(MathLimits, SaturatingFunctionsReachTheirLimitsWithoutNaN) {
  EXPECT_EQ(math::sigmoid_f32(kInf), 1.0f);
  EXPECT_EQ(bits_of(math::sigmoid_f32(-kInf)), 0u);
  EXPECT_EQ(math::tanh_f32(kInf), 1.0f);
  EXPECT_EQ(math::tanh_f32(-kInf), -1.0f);
  EXPECT_EQ(math::erf_f32(kInf), 1.0f);
  EXPECT_EQ(math::erf_f32(-kInf), -1.0f);
  EXPECT_EQ(math::silu_f32(kInf), kInf);
  EXPECT_EQ(bits_of(math::silu_f32(-kInf)), bits_of(-0.0f));
  EXPECT_EQ(math::quick_gelu_f32(kInf), kInf);
  EXPECT_EQ(bits_of(math::quick_gelu_f32(-kInf)), bits_of(-0.0f));
  EXPECT_EQ(math::gelu_f32(kInf), kInf);
  EXPECT_EQ(bits_of(math::gelu_f32(-kInf)), bits_of(-0.0f));
  EXPECT_EQ(math::rsqrt_f32(kInf), 0.0f);
  EXPECT_EQ(math::rsqrt_f32(0.0f), kInf);
}

TEST(MathLimits, OddFunctionsKeepTheSignOfZero) {
  EXPECT_EQ(bits_of(math::tanh_f32(-0.0f)), bits_of(-0.0f));
  EXPECT_EQ(bits_of(math::erf_f32(-0.0f)), bits_of(-0.0f));
  EXPECT_EQ(bits_of(math::tanh_f32(0.0f)), 0u);
  EXPECT_EQ(bits_of(math::erf_f32(0.0f)), 0u);
}

TEST(MathLimits, NaNIsReturnedUnchanged) {
  for (uint32_t nan_bits : {0x7fc00000u, 0xffc00000u, 0x7f800001u, 0x7fc12345u, 0xff812345u}) {
    for (MathFn f : test::kAllMathFns) {
      if (f == MathFn::rsqrt) continue;  // plain IEEE division: NaN quieted, not passed through
      EXPECT_EQ(bits_of(scalar_fn(f, float_of(nan_bits))), nan_bits)
          << test::math_fn_name(f) << " of NaN 0x" << std::hex << nan_bits;
    }
  }
}

// Bit patterns for the exactness sweep: every stride-th pattern of all 2^32 (NaNs, infinities and
// subnormals included) plus the thresholds of every branch and their neighbours.
std::vector<float> exactness_inputs() {
  std::vector<float> v;
#if defined(DVR_TEST_EMULATED)
  const uint64_t stride = 65537;
#else
  const uint64_t stride = 1021;
#endif
  for (uint64_t u = 0; u < (uint64_t{1} << 32); u += stride) v.push_back(float_of(uint32_t(u)));
  const float edges[] = {0.0f,      FLT_MIN, FLT_MAX, kInf,      1e-45f,      0.5f,
                         0.55f,     1.0f,    4.0f,    5.656854f, 87.33654f,   88.72283f,
                         88.7229f,  89.0f,   103.97f, 104.0f,    0.70710677f, 1.702f,
                         44.36142f, 51.3f,   9.0f,    2.0f,      3.9f};
  for (float e : edges) {
    for (float s : {e, -e}) {
      v.push_back(s);
      v.push_back(std::nextafter(s, kInf));
      v.push_back(std::nextafter(s, -kInf));
      v.push_back(s * 0.5f);
      v.push_back(s * 1.41421356f);
    }
  }
  for (uint32_t nan_bits : {0x7fc00000u, 0xffc00000u, 0x7f800001u, 0xff812345u})
    v.push_back(float_of(nan_bits));
  // Ramps through the interesting range, including non-multiple-of-width lengths at the end.
  for (int i = 0; i < 4001; ++i) v.push_back(-20.0f + 0.01f * static_cast<float>(i));
  return v;
}

struct ProbeCase {
  const char* name;
  test::MathApplyFn apply;
  bool available;
};

std::vector<ProbeCase> probes() {
  const CpuFeatures& cpu = host_cpu_features();
#if defined(__x86_64__)
  return {{"avx2", test::math_apply_avx2, supports_level(cpu, Level::avx2)},
          {"avx512", test::math_apply_avx512, supports_level(cpu, Level::avx512)}};
#else
  return {{"neon", test::math_apply_neon, supports_level(cpu, Level::neon)}};
#endif
}

TEST(MathExactness, EverySimdVersionMatchesScalarBitForBit) {
  const std::vector<float> x = exactness_inputs();
  std::vector<float> want(x.size()), got(x.size());
  int tested = 0;
  for (const ProbeCase& p : probes()) {
    if (!p.available) continue;
    ++tested;
    for (MathFn f : test::kAllMathFns) {
      for (size_t i = 0; i < x.size(); ++i) want[i] = scalar_fn(f, x[i]);
      // Odd lengths exercise the padded tail as well.
      for (int64_t n : {static_cast<int64_t>(x.size()), int64_t{13}}) {
        std::fill(got.begin(), got.end(), 0.0f);
        p.apply(f, x.data(), got.data(), n);
        for (int64_t i = 0; i < n; ++i) {
          if (bits_of(want[i]) != bits_of(got[i])) {
            ADD_FAILURE() << p.name << " " << test::math_fn_name(f) << "(" << x[i] << " = 0x"
                          << std::hex << bits_of(x[i]) << ") = 0x" << bits_of(got[i])
                          << ", scalar 0x" << bits_of(want[i]);
            break;
          }
        }
      }
    }
  }
  EXPECT_GT(tested, 0) << "no SIMD version runs on this machine";
}

}  // namespace
}  // namespace dvr
