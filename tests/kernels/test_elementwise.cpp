// activation, swiglu, residual_add, rope: every exact variant equals the scalar reference bit for
// bit (any length, layout and thread count); the scalar references follow their double-precision
// definitions; rope pairs i with i + d/2 and its tables match double-precision cos/sin.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "kernels/elementwise/elementwise.h"
#include "kernels/elementwise/rope.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

constexpr double kEps = 0x1p-24;
constexpr Activation kAllActivations[] = {Activation::gelu, Activation::quick_gelu,
                                          Activation::silu, Activation::sigmoid, Activation::tanh};

template <class Fn, class Args>
void run_sliced(Fn fn, const Args& a, int nth) {
  for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
}

std::vector<float> random_values(size_t n, uint32_t seed, float spread) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, spread);
  std::vector<float> v(n);
  for (float& x : v) x = g(rng);
  return v;
}

std::vector<int64_t> lengths() {
  std::vector<int64_t> v;
  for (int64_t n = 0; n <= 70; ++n) v.push_back(n);
  for (int64_t n : {127, 128, 129, 1000, 4099}) v.push_back(n);
  return v;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  // Empty vectors may have null data(), which memcmp must not be given even for 0 bytes.
  return a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

TEST(Activation, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("activation");
  ASSERT_TRUE(level_is_scalar(variants.at(0).level));
  for (Activation act : kAllActivations) {
    for (int64_t n : lengths()) {
      std::vector<float> x = random_values(static_cast<size_t>(n) + 1, uint32_t(n), 4.0f);
      if (n > 5) {
        x[1] = -0.0f;
        x[2] = std::numeric_limits<float>::infinity();
        x[3] = -std::numeric_limits<float>::infinity();
        x[4] = std::numeric_limits<float>::quiet_NaN();
        x[5] = -90.0f;
      }
      std::vector<float> want(x.size(), -7.25f), got(x.size());
      run_sliced(activation_scalar, ActivationArgs{n, x.data(), want.data(), act}, 1);
      for (const KernelVariant& v : variants) {
        for (int nth : {1, 2, 3}) {
          std::fill(got.begin(), got.end(), -7.25f);
          run_sliced(v.as<ActivationFn>(), ActivationArgs{n, x.data(), got.data(), act}, nth);
          ASSERT_TRUE(same_bits(want, got))
              << v.name << " " << activation_name(act) << " n=" << n << " threads=" << nth;
        }
      }
    }
  }
}

double activation_reference(Activation act, double x) {
  switch (act) {
    case Activation::gelu:
      return 0.5 * x * std::erfc(-x / std::sqrt(2.0));
    case Activation::quick_gelu:
      return x / (1.0 + std::exp(-static_cast<double>(1.702f) * x));
    case Activation::silu:
      return x / (1.0 + std::exp(-x));
    case Activation::sigmoid:
      return 1.0 / (1.0 + std::exp(-x));
    case Activation::tanh:
      return std::tanh(x);
  }
  return 0;
}

// Loose: the per-function bounds are pinned by test_math; this checks that each kind applies the
// function it names (|x| <= 5, where every bound of math_scalar.h is below 40 ulp).
TEST(Activation, ScalarFollowsEachDefinition) {
  const std::vector<float> x = random_values(4096, 11, 2.0f);
  for (Activation act : kAllActivations) {
    std::vector<float> y(x.size());
    run_sliced(activation_scalar, ActivationArgs{int64_t(x.size()), x.data(), y.data(), act}, 1);
    for (size_t i = 0; i < x.size(); ++i) {
      if (std::fabs(x[i]) > 5.0f) continue;
      const double want = activation_reference(act, x[i]);
      ASSERT_NEAR(y[i], want, 40 * kEps * std::fabs(want) + 1e-30)
          << activation_name(act) << "(" << x[i] << ")";
    }
  }
}

TEST(Activation, InPlaceEqualsOutOfPlace) {
  for (const KernelVariant& v : host_exact_variants("activation")) {
    std::vector<float> x = random_values(1001, 5, 3.0f), y(x.size());
    run_sliced(v.as<ActivationFn>(), ActivationArgs{1001, x.data(), y.data(), Activation::gelu}, 1);
    run_sliced(v.as<ActivationFn>(), ActivationArgs{1001, x.data(), x.data(), Activation::gelu}, 2);
    EXPECT_TRUE(same_bits(x, y)) << v.name;
  }
}

struct GatedRows {
  int64_t rows, n;
  std::vector<float> fused;     // rows x [gate | up | 3 padding]
  std::vector<float> gate, up;  // the same values as two tensors with stride n + 1
};

GatedRows make_gated(int64_t rows, int64_t n, uint32_t seed) {
  GatedRows g{rows, n, random_values(static_cast<size_t>(rows * (2 * n + 3)), seed, 3.0f), {}, {}};
  g.gate.assign(static_cast<size_t>(rows * (n + 1)), 0.0f);
  g.up.assign(g.gate.size(), 0.0f);
  for (int64_t r = 0; r < rows; ++r) {
    for (int64_t j = 0; j < n; ++j) {
      g.gate[r * (n + 1) + j] = g.fused[r * (2 * n + 3) + j];
      g.up[r * (n + 1) + j] = g.fused[r * (2 * n + 3) + n + j];
    }
  }
  return g;
}

SwigluArgs fused_args(const GatedRows& g, float* y) {
  const int64_t ld = 2 * g.n + 3;
  return SwigluArgs{g.rows, g.n, g.fused.data(), ld, g.fused.data() + g.n, ld, y, g.n};
}

SwigluArgs separate_args(const GatedRows& g, float* y) {
  return SwigluArgs{g.rows, g.n, g.gate.data(), g.n + 1, g.up.data(), g.n + 1, y, g.n};
}

TEST(Swiglu, EveryVariantMatchesScalarInBothLayouts) {
  const std::vector<KernelVariant> variants = host_exact_variants("swiglu");
  for (int64_t n : {1, 7, 8, 9, 16, 31, 33, 64, 128, 300}) {
    const GatedRows g = make_gated(5, n, uint32_t(n));
    std::vector<float> want(static_cast<size_t>(5 * n)), got(want.size());
    run_sliced(swiglu_scalar, fused_args(g, want.data()), 1);
    for (const KernelVariant& v : variants) {
      for (int nth : {1, 2, 4}) {
        std::fill(got.begin(), got.end(), -7.25f);
        run_sliced(v.as<SwigluFn>(), fused_args(g, got.data()), nth);
        ASSERT_TRUE(same_bits(want, got)) << v.name << " fused n=" << n << " threads=" << nth;
        std::fill(got.begin(), got.end(), -7.25f);
        run_sliced(v.as<SwigluFn>(), separate_args(g, got.data()), nth);
        ASSERT_TRUE(same_bits(want, got)) << v.name << " separate n=" << n << " threads=" << nth;
      }
    }
  }
}

TEST(Swiglu, ScalarIsSiluOfGateTimesUp) {
  const GatedRows g = make_gated(3, 257, 3);
  std::vector<float> y(3 * 257);
  run_sliced(swiglu_scalar, fused_args(g, y.data()), 1);
  for (int64_t r = 0; r < 3; ++r) {
    for (int64_t j = 0; j < 257; ++j) {
      const double gate = g.gate[r * 258 + j], up = g.up[r * 258 + j];
      const double want = gate / (1.0 + std::exp(-gate)) * up;
      ASSERT_NEAR(y[r * 257 + j], want, 5 * kEps * std::fabs(want) + 1e-30) << r << "," << j;
    }
  }
}

TEST(ResidualAdd, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("residual_add");
  for (int64_t n : lengths()) {
    const std::vector<float> a = random_values(size_t(n), 1, 1.0f),
                             b = random_values(size_t(n), 2, 1.0f);
    for (float alpha : {1.0f, 0.5f, -1.25f}) {
      std::vector<float> want(a.size()), got(a.size());
      run_sliced(residual_add_scalar, ResidualAddArgs{n, a.data(), b.data(), alpha, want.data()},
                 1);
      for (const KernelVariant& v : variants) {
        for (int nth : {1, 2, 3}) {
          run_sliced(v.as<ResidualAddFn>(),
                     ResidualAddArgs{n, a.data(), b.data(), alpha, got.data()}, nth);
          ASSERT_TRUE(same_bits(want, got)) << v.name << " n=" << n << " alpha=" << alpha;
        }
      }
    }
  }
}

TEST(ResidualAdd, AlphaOneIsTheRoundedSum) {
  const std::vector<float> a = random_values(999, 3, 10.0f), b = random_values(999, 4, 0.01f);
  std::vector<float> y(a.size());
  run_sliced(residual_add_scalar, ResidualAddArgs{999, a.data(), b.data(), 1.0f, y.data()}, 1);
  for (size_t i = 0; i < a.size(); ++i) ASSERT_EQ(y[i], a[i] + b[i]) << i;
}

struct RopeCase {
  int64_t tokens, heads, dim, max_pos;
  std::vector<float> cos_t, sin_t, x;
  std::vector<int32_t> pos;
  int64_t ld() const { return heads * dim + 5; }
};

RopeCase make_rope(int64_t tokens, int64_t heads, int64_t dim, uint32_t seed) {
  RopeCase c{tokens, heads, dim, 2048, {}, {}, {}, {}};
  const size_t table = static_cast<size_t>(c.max_pos * dim / 2);
  c.cos_t.resize(table);
  c.sin_t.resize(table);
  rope_build_tables(c.max_pos, dim, 10000.0, c.cos_t.data(), c.sin_t.data());
  c.x = random_values(static_cast<size_t>(tokens * c.ld()), seed, 1.0f);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int32_t> p(0, int32_t(c.max_pos - 1));
  for (int64_t t = 0; t < tokens; ++t) c.pos.push_back(t < 3 ? int32_t(t) : p(rng));
  return c;
}

RopeArgs rope_args(const RopeCase& c, const float* x, float* y) {
  return RopeArgs{c.tokens,     c.heads,        c.dim,         x, c.ld(), y, c.ld(),
                  c.pos.data(), c.cos_t.data(), c.sin_t.data()};
}

TEST(Rope, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("rope");
  for (int64_t dim : {2, 6, 10, 16, 32, 64, 128}) {
    const RopeCase c = make_rope(7, 3, dim, uint32_t(dim));
    std::vector<float> want(c.x.size(), -7.25f), got(c.x.size());
    run_sliced(rope_scalar, rope_args(c, c.x.data(), want.data()), 1);
    for (const KernelVariant& v : variants) {
      for (int nth : {1, 2, 3}) {
        std::fill(got.begin(), got.end(), -7.25f);
        run_sliced(v.as<RopeFn>(), rope_args(c, c.x.data(), got.data()), nth);
        ASSERT_TRUE(same_bits(want, got)) << v.name << " dim=" << dim << " threads=" << nth;
      }
      // In place.
      got = c.x;
      run_sliced(v.as<RopeFn>(), rope_args(c, got.data(), got.data()), 2);
      for (int64_t t = 0; t < c.tokens; ++t)
        ASSERT_EQ(std::memcmp(&got[t * c.ld()], &want[t * c.ld()], c.heads * dim * sizeof(float)),
                  0)
            << v.name << " in place, dim=" << dim;
    }
  }
}

TEST(Rope, PairsElementIWithElementIPlusHalf) {
  // A unit vector at element i turns into (cos, sin) at elements (i, i + d/2) of the same head.
  for (const KernelVariant& v : host_exact_variants("rope")) {
    RopeCase c = make_rope(1, 2, 16, 1);
    c.pos = {37};
    for (int64_t i = 0; i < 8; ++i) {
      std::fill(c.x.begin(), c.x.end(), 0.0f);
      c.x[16 + i] = 1.0f;  // head 1
      std::vector<float> y(c.x.size(), 0.0f);
      run_sliced(v.as<RopeFn>(), rope_args(c, c.x.data(), y.data()), 1);
      for (int64_t j = 0; j < 32; ++j) {
        const float want = j == 16 + i   ? c.cos_t[37 * 8 + i]
                           : j == 24 + i ? c.sin_t[37 * 8 + i]
                                         : 0.0f;
        EXPECT_EQ(y[j], want) << v.name << " i=" << i << " j=" << j;
      }
    }
  }
}

TEST(Rope, PositionZeroIsTheIdentity) {
  RopeCase c = make_rope(4, 2, 32, 2);
  c.pos.assign(4, 0);
  std::vector<float> y(c.x.size());
  run_sliced(rope_scalar, rope_args(c, c.x.data(), y.data()), 1);
  for (int64_t t = 0; t < 4; ++t)
    EXPECT_EQ(std::memcmp(&y[t * c.ld()], &c.x[t * c.ld()], 64 * sizeof(float)), 0);
}

TEST(Rope, TablesMatchDoublePrecisionCosSin) {
  const int64_t dim = 128, max_pos = 4096;
  std::vector<float> cos_t(max_pos * dim / 2), sin_t(cos_t.size());
  rope_build_tables(max_pos, dim, 10000.0, cos_t.data(), sin_t.data());
  for (int64_t p = 0; p < max_pos; p += (p < 64 ? 1 : 37)) {
    for (int64_t i = 0; i < dim / 2; ++i) {
      const double angle = static_cast<double>(p) * std::pow(10000.0, -2.0 * i / dim);
      // One rounding to float (half a float ulp, <= 3e-8 for |v| <= 1) plus the double
      // evaluation error (~1e-12 at 4096 rad).
      ASSERT_NEAR(cos_t[p * dim / 2 + i], std::cos(angle), 3.0e-8) << "p=" << p << " i=" << i;
      ASSERT_NEAR(sin_t[p * dim / 2 + i], std::sin(angle), 3.0e-8) << "p=" << p << " i=" << i;
    }
  }
}

TEST(Rope, ScalarRotatesEachPairByTheTableAngle) {
  const RopeCase c = make_rope(9, 4, 64, 3);
  std::vector<float> y(c.x.size());
  run_sliced(rope_scalar, rope_args(c, c.x.data(), y.data()), 1);
  for (int64_t t = 0; t < c.tokens; ++t) {
    for (int64_t h = 0; h < c.heads; ++h) {
      for (int64_t i = 0; i < 32; ++i) {
        const double cs = c.cos_t[c.pos[t] * 32 + i], sn = c.sin_t[c.pos[t] * 32 + i];
        const double x1 = c.x[t * c.ld() + h * 64 + i], x2 = c.x[t * c.ld() + h * 64 + 32 + i];
        const double tol = 2 * kEps * (std::fabs(x1) + std::fabs(x2));
        ASSERT_NEAR(y[t * c.ld() + h * 64 + i], x1 * cs - x2 * sn, tol);
        ASSERT_NEAR(y[t * c.ld() + h * 64 + 32 + i], x2 * cs + x1 * sn, tol);
      }
    }
  }
}

}  // namespace
}  // namespace dvr
