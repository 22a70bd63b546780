// max_pool2d and global_avg_pool: every exact variant equals the scalar reference bit for bit (any
// shape, channel tail and thread count, NaN and signed zeros included); the scalar references
// follow their definitions; the ceil-mode output size is PyTorch's.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "kernels/pool/pool.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct Shape {
  int64_t batch, H, W, C;
};

std::vector<Shape> shapes() {
  std::vector<Shape> s = {{1, 1, 1, 1}, {1, 3, 3, 8},  {2, 8, 16, 16}, {1, 7, 5, 13},
                          {1, 4, 9, 3}, {3, 2, 2, 40}, {1, 16, 32, 48}, {2, 3, 2, 2200}};
#if !defined(DVR_TEST_EMULATED)
  s.push_back({1, 64, 176, 256});
  s.push_back({2, 33, 17, 129});
#endif
  return s;
}

std::vector<float> random_values(size_t n, uint32_t seed, bool specials) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, 2.0f);
  std::vector<float> v(n);
  for (float& x : v) x = g(rng);
  if (specials) {
    for (size_t i = 0; i < n; i += 11) v[i] = std::numeric_limits<float>::quiet_NaN();
    for (size_t i = 5; i < n; i += 13) v[i] = (i & 1) ? -0.0f : 0.0f;
    for (size_t i = 7; i < n; i += 29) v[i] = -std::numeric_limits<float>::infinity();
  }
  return v;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  // Empty vectors may have null data(), which memcmp must not be given even for 0 bytes.
  return a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

TEST(PoolOutSize, CeilModeMatchesPyTorch) {
  // max_pool2d(kernel 3, stride 2, padding 0, ceil_mode=True) output sizes, from PyTorch's rule
  // ceil((n - 3) / 2) + 1, one less when the last window would start past the input.
  const int64_t want_ceil[] = {0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5};  // n = 0 .. 10
  const int64_t want_floor[] = {0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4};
  for (int64_t n = 0; n <= 10; ++n) {
    EXPECT_EQ(pool_out_size(n, 3, 2, true), want_ceil[n]) << n;
    EXPECT_EQ(pool_out_size(n, 3, 2, false), want_floor[n]) << n;
  }
  EXPECT_EQ(pool_out_size(64, 3, 2, true), 32);
  EXPECT_EQ(pool_out_size(176, 3, 2, true), 88);
  EXPECT_EQ(pool_out_size(5, 2, 2, true), 3);
}

MaxPool2dArgs max_args(const Shape& s, const float* x, float* y) {
  MaxPool2dArgs a;
  a.batch = s.batch;
  a.H = s.H;
  a.W = s.W;
  a.C = s.C;
  a.kernel = 3;
  a.stride = 2;
  a.OH = pool_out_size(s.H, 3, 2, true);
  a.OW = pool_out_size(s.W, 3, 2, true);
  a.x = x;
  a.y = y;
  return a;
}

TEST(MaxPool2d, EveryVariantMatchesScalarBitForBit) {
  uint32_t seed = 3;
  for (const Shape& s : shapes()) {
    const std::vector<float> x =
        random_values(static_cast<size_t>(s.batch * s.H * s.W * s.C), seed++, true);
    const MaxPool2dArgs shape = max_args(s, nullptr, nullptr);
    const size_t out = static_cast<size_t>(s.batch * shape.OH * shape.OW * s.C);
    std::vector<float> want(out, -7.25f);
    max_pool2d_scalar(max_args(s, x.data(), want.data()), {0, 1});
    for (const KernelVariant& v : host_exact_variants("max_pool2d")) {
      for (int nth : {1, 2, 3}) {
        std::vector<float> got(out, -7.25f);
        for (int ith = 0; ith < nth; ++ith)
          v.as<MaxPool2dFn>()(max_args(s, x.data(), got.data()), {ith, nth});
        ASSERT_TRUE(same_bits(want, got))
            << v.name << " " << s.H << "x" << s.W << "x" << s.C << " threads=" << nth;
      }
    }
  }
}

TEST(MaxPool2d, ScalarTakesTheMaximumOfEachCutWindow) {
  const Shape s{2, 7, 8, 5};
  const std::vector<float> x = random_values(static_cast<size_t>(2 * 7 * 8 * 5), 17, false);
  const MaxPool2dArgs shape = max_args(s, nullptr, nullptr);
  ASSERT_EQ(shape.OH, 3);
  ASSERT_EQ(shape.OW, 4);
  std::vector<float> y(static_cast<size_t>(2 * 3 * 4 * 5));
  max_pool2d_scalar(max_args(s, x.data(), y.data()), {0, 1});
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t oy = 0; oy < 3; ++oy)
      for (int64_t ox = 0; ox < 4; ++ox)
        for (int64_t c = 0; c < 5; ++c) {
          float m = -std::numeric_limits<float>::infinity();
          for (int64_t iy = 2 * oy; iy < std::min<int64_t>(2 * oy + 3, 7); ++iy)
            for (int64_t ix = 2 * ox; ix < std::min<int64_t>(2 * ox + 3, 8); ++ix)
              m = std::max(m, x[static_cast<size_t>(((b * 7 + iy) * 8 + ix) * 5 + c)]);
          EXPECT_EQ(y[static_cast<size_t>(((b * 3 + oy) * 4 + ox) * 5 + c)], m);
        }
}

TEST(GlobalAvgPool, EveryVariantMatchesScalarBitForBit) {
  uint32_t seed = 40;
  for (const Shape& s : shapes()) {
    const std::vector<float> x =
        random_values(static_cast<size_t>(s.batch * s.H * s.W * s.C), seed++, true);
    const size_t out = static_cast<size_t>(s.batch * s.C);
    auto run = [&](GlobalAvgPoolFn fn, int nth) {
      std::vector<float> y(out, -7.25f);
      GlobalAvgPoolArgs a{s.batch, s.H * s.W, s.C, x.data(), y.data()};
      for (int ith = 0; ith < nth; ++ith) fn(a, {ith, nth});
      return y;
    };
    const std::vector<float> want = run(global_avg_pool_scalar, 1);
    for (const KernelVariant& v : host_exact_variants("global_avg_pool")) {
      for (int nth : {1, 2, 3}) {
        ASSERT_TRUE(same_bits(want, run(v.as<GlobalAvgPoolFn>(), nth)))
            << v.name << " " << s.H << "x" << s.W << "x" << s.C << " threads=" << nth;
      }
    }
  }
}

// A sequential float sum of P terms is within (P - 1) 2^-24 sum|x| of the exact sum; the division
// adds half an ulp.
TEST(GlobalAvgPool, ScalarIsTheMeanOverPixels) {
  const int64_t P = 99;
  const std::vector<float> x = random_values(static_cast<size_t>(2 * P * 7), 8, false);
  std::vector<float> y(14);
  global_avg_pool_scalar({2, P, 7, x.data(), y.data()}, {0, 1});
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t c = 0; c < 7; ++c) {
      double sum = 0, abs_sum = 0;
      for (int64_t p = 0; p < P; ++p) {
        sum += x[static_cast<size_t>((b * P + p) * 7 + c)];
        abs_sum += std::fabs(x[static_cast<size_t>((b * P + p) * 7 + c)]);
      }
      EXPECT_NEAR(y[static_cast<size_t>(b * 7 + c)], sum / P,
                  (P * abs_sum * 0x1p-24 + std::fabs(sum) * 0x1p-24) / P);
    }
}

}  // namespace
}  // namespace dvr
