// layer_norm, rms_norm, softmax: every exact variant equals the scalar reference bit for bit for
// every row length 1..300 and the model's widths, any row stride and thread count; the scalar
// reference agrees with a double-precision evaluation within the error bound of its canonical
// 32-lane sums.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "kernels/norm/norm.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

constexpr double kEps = 0x1p-24;  // unit roundoff of float
constexpr float kNegInf = -std::numeric_limits<float>::infinity();

std::vector<int64_t> row_lengths() {
  std::vector<int64_t> v;
#if defined(DVR_TEST_EMULATED)
  for (int64_t n = 1; n <= 70; ++n) v.push_back(n);
  for (int64_t n : {95, 96, 97, 127, 128, 129, 255, 256, 257, 300, 1024, 4096}) v.push_back(n);
#else
  for (int64_t n = 1; n <= 300; ++n) v.push_back(n);
  for (int64_t n : {512, 1023, 1024, 1025, 4096}) v.push_back(n);
#endif
  return v;
}

struct Rows {
  int64_t rows, n, ld;
  std::vector<float> x, gamma, beta;
};

// Three rows with a non-zero mean, one of them with a few -0 and large entries; padding between
// rows is NaN so that a read beyond n would show.
Rows make_rows(int64_t n, uint32_t seed) {
  Rows r{3, n, n + 3, {}, {}, {}};
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, 1.0f);
  r.x.assign(static_cast<size_t>(r.rows * r.ld), std::numeric_limits<float>::quiet_NaN());
  for (int64_t i = 0; i < r.rows; ++i)
    for (int64_t j = 0; j < n; ++j) r.x[i * r.ld + j] = 3.0f + 2.0f * g(rng);
  for (int64_t j = 0; j < n; j += 7) r.x[2 * r.ld + j] = -0.0f;
  for (int64_t j = 3; j < n; j += 11) r.x[2 * r.ld + j] = 40.0f * g(rng);
  r.gamma.resize(static_cast<size_t>(n));
  r.beta.resize(static_cast<size_t>(n));
  for (auto& v : r.gamma) v = 1.0f + 0.5f * g(rng);
  for (auto& v : r.beta) v = 0.5f * g(rng);
  return r;
}

template <class Fn, class Args>
void run_sliced(Fn fn, const Args& a, int nth) {
  for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
}

template <class Fn, class Args, class Prepare>
void expect_variants_match(const char* op, Prepare prepare) {
  const std::vector<KernelVariant> variants = host_exact_variants(op);
  ASSERT_FALSE(variants.empty());
  ASSERT_TRUE(level_is_scalar(variants[0].level));
  for (int64_t n : row_lengths()) {
    const Rows r = make_rows(n, static_cast<uint32_t>(n));
    std::vector<float> want(r.x.size(), -7.25f), got(r.x.size());
    Args a = prepare(r, want.data());
    run_sliced(variants[0].as<Fn>(), a, 1);
    for (const KernelVariant& v : variants) {
      for (int nth : {1, 2, 3}) {
        std::fill(got.begin(), got.end(), -7.25f);
        a = prepare(r, got.data());
        run_sliced(v.as<Fn>(), a, nth);
        ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size() * sizeof(float)), 0)
            << v.name << " n=" << n << " threads=" << nth;
      }
    }
  }
}

LayerNormArgs layer_norm_args(const Rows& r, float* y) {
  LayerNormArgs a;
  a.rows = r.rows;
  a.n = r.n;
  a.x = r.x.data();
  a.ldx = r.ld;
  a.gamma = r.gamma.data();
  a.beta = r.beta.data();
  a.eps = 1e-5f;
  a.y = y;
  a.ldy = r.ld;
  return a;
}

RmsNormArgs rms_norm_args(const Rows& r, float* y) {
  RmsNormArgs a;
  a.rows = r.rows;
  a.n = r.n;
  a.x = r.x.data();
  a.ldx = r.ld;
  a.w = r.gamma.data();
  a.eps = 1e-5f;
  a.y = y;
  a.ldy = r.ld;
  return a;
}

SoftmaxArgs softmax_args(const Rows& r, float* y, float scale) {
  SoftmaxArgs a;
  a.rows = r.rows;
  a.n = r.n;
  a.x = r.x.data();
  a.ldx = r.ld;
  a.scale = scale;
  a.y = y;
  a.ldy = r.ld;
  return a;
}

TEST(LayerNorm, EveryVariantMatchesScalarBitForBit) {
  expect_variants_match<LayerNormFn, LayerNormArgs>("layer_norm", layer_norm_args);
}

TEST(RmsNorm, EveryVariantMatchesScalarBitForBit) {
  expect_variants_match<RmsNormFn, RmsNormArgs>("rms_norm", rms_norm_args);
}

TEST(Softmax, EveryVariantMatchesScalarBitForBit) {
  for (float scale : {1.0f, 0.125f}) {
    expect_variants_match<SoftmaxFn, SoftmaxArgs>(
        "softmax", [scale](const Rows& r, float* y) { return softmax_args(r, y, scale); });
  }
}

TEST(Softmax, MaskedEntriesGiveZeroAndFullyMaskedRowsGiveZeros) {
  for (const KernelVariant& v : host_exact_variants("softmax")) {
    for (int64_t n : {5, 8, 33, 100}) {
      Rows r = make_rows(n, 7);
      for (int64_t j = 0; j < n; j += 2) r.x[j] = kNegInf;      // row 0: every other entry masked
      for (int64_t j = 0; j < n; ++j) r.x[r.ld + j] = kNegInf;  // row 1: fully masked
      std::vector<float> y(r.x.size());
      run_sliced(v.as<SoftmaxFn>(), softmax_args(r, y.data(), 1.0f), 1);
      double total = 0;
      for (int64_t j = 0; j < n; ++j) {
        if (j % 2 == 0) {
          EXPECT_EQ(y[j], 0.0f) << v.name << " n=" << n << " j=" << j;
        }
        total += y[j];
        EXPECT_EQ(y[r.ld + j], 0.0f) << v.name << " n=" << n;
      }
      EXPECT_NEAR(total, 1.0, 1e-5) << v.name << " n=" << n;
    }
  }
}

// Worst-case relative error of the canonical sum: each of the 32 partial sums adds ceil(n/32)
// terms, then 5 tree levels, each step one rounding.
double sum_error_bound(int64_t n) { return static_cast<double>((n + 31) / 32 + 5) * kEps; }

TEST(LayerNorm, ScalarAgreesWithDoublePrecision) {
  for (int64_t n : row_lengths()) {
    const Rows r = make_rows(n, 100 + static_cast<uint32_t>(n));
    std::vector<float> y(r.x.size());
    run_sliced(layer_norm_scalar, layer_norm_args(r, y.data()), 1);
    for (int64_t i = 0; i < r.rows; ++i) {
      const float* x = &r.x[i * r.ld];
      double mean = 0, var = 0, abs_sum = 0;
      for (int64_t j = 0; j < n; ++j) mean += x[j], abs_sum += std::fabs(x[j]);
      mean /= n;
      for (int64_t j = 0; j < n; ++j) var += (x[j] - mean) * (x[j] - mean);
      var /= n;
      const double rstd = 1.0 / std::sqrt(var + 1e-5);
      // The mean errs by sum_error_bound * mean|x|, which moves every normalised value by that
      // much times rstd; the variance's relative error moves it by half as much, relatively;
      // a few more roundings per element.
      const double mean_err = sum_error_bound(n) * (abs_sum / n) * rstd;
      for (int64_t j = 0; j < n; ++j) {
        const double xhat = (x[j] - mean) * rstd;
        const double want = xhat * r.gamma[j] + r.beta[j];
        const double tol = std::fabs(r.gamma[j]) * (mean_err + (sum_error_bound(n) + 4 * kEps) *
                                                                   (1 + std::fabs(xhat))) +
                           4 * kEps * std::fabs(want);
        ASSERT_NEAR(y[i * r.ld + j], want, tol) << "n=" << n << " row " << i << " j=" << j;
      }
    }
  }
}

TEST(RmsNorm, ScalarAgreesWithDoublePrecision) {
  for (int64_t n : row_lengths()) {
    const Rows r = make_rows(n, 200 + static_cast<uint32_t>(n));
    std::vector<float> y(r.x.size());
    run_sliced(rms_norm_scalar, rms_norm_args(r, y.data()), 1);
    for (int64_t i = 0; i < r.rows; ++i) {
      const float* x = &r.x[i * r.ld];
      double ss = 0;
      for (int64_t j = 0; j < n; ++j) ss += static_cast<double>(x[j]) * x[j];
      const double rstd = 1.0 / std::sqrt(ss / n + 1e-5);
      // Relative: the sum of squares (all terms positive), half of it through the square root,
      // then the sqrt, division, add and the two products.
      const double rel = sum_error_bound(n) + 6 * kEps;
      for (int64_t j = 0; j < n; ++j) {
        const double want = x[j] * rstd * r.gamma[j];
        ASSERT_NEAR(y[i * r.ld + j], want, rel * std::fabs(want) + 1e-30)
            << "n=" << n << " row " << i << " j=" << j;
      }
    }
  }
}

TEST(Softmax, ScalarAgreesWithDoublePrecision) {
  for (float scale : {1.0f, 0.125f}) {
    for (int64_t n : row_lengths()) {
      const Rows r = make_rows(n, 300 + static_cast<uint32_t>(n));
      std::vector<float> y(r.x.size());
      run_sliced(softmax_scalar, softmax_args(r, y.data(), scale), 1);
      for (int64_t i = 0; i < r.rows; ++i) {
        const float* x = &r.x[i * r.ld];
        double m = -INFINITY, s = 0, zmax = 0;
        for (int64_t j = 0; j < n; ++j) m = std::max(m, static_cast<double>(x[j]) * scale);
        for (int64_t j = 0; j < n; ++j) {
          s += std::exp(static_cast<double>(x[j]) * scale - m);
          zmax = std::max(zmax, std::fabs(static_cast<double>(x[j]) * scale));
        }
        // z = x * scale and z - m are rounded (relative errors of e ~ |z| + |m| units), exp is
        // within 1 ulp, then the canonical sum (all terms positive), the reciprocal and product.
        const double rel = sum_error_bound(n) + (2 * (zmax + std::fabs(m)) + 6) * kEps;
        for (int64_t j = 0; j < n; ++j) {
          const double want = std::exp(static_cast<double>(x[j]) * scale - m) / s;
          ASSERT_NEAR(y[i * r.ld + j], want, rel * want + 1e-37)
              << "n=" << n << " scale=" << scale << " row " << i << " j=" << j;
        }
      }
    }
  }
}

TEST(Softmax, InPlaceEqualsOutOfPlace) {
  for (const KernelVariant& v : host_exact_variants("softmax")) {
    Rows r = make_rows(77, 9);
    std::vector<float> y(r.x.size());
    run_sliced(v.as<SoftmaxFn>(), softmax_args(r, y.data(), 0.5f), 1);
    SoftmaxArgs a = softmax_args(r, r.x.data(), 0.5f);
    run_sliced(v.as<SoftmaxFn>(), a, 2);
    for (int64_t i = 0; i < r.rows; ++i)
      EXPECT_EQ(std::memcmp(&y[i * r.ld], &r.x[i * r.ld], 77 * sizeof(float)), 0) << v.name;
  }
}

}  // namespace
}  // namespace dvr
