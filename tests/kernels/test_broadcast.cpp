// add_rows, channel_gate, sampling_locations: every exact variant equals the scalar reference bit
// for bit (any length, tail and thread count; in place or not); the scalar references compute their
// definitions.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <iterator>
#include <limits>
#include <random>
#include <vector>

#include "kernels/broadcast/broadcast.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

std::vector<float> random_values(size_t n, uint32_t seed, float spread = 4.0f,
                                 bool specials = true) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, spread);
  std::vector<float> v(n);
  for (float& x : v) x = g(rng);
  if (specials && n > 8) {
    v[1] = -0.0f;
    v[3] = std::numeric_limits<float>::quiet_NaN();
    v[6] = std::numeric_limits<float>::infinity();
  }
  return v;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

template <class Fn, class Args>
void run_sliced(Fn fn, const Args& a, int nth) {
  for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
}

const int64_t kLengths[] = {1, 3, 4, 7, 8, 9, 16, 31, 32, 33, 100};

TEST(AddRows, EveryVariantMatchesScalarBitForBitInAndOutOfPlace) {
  for (int64_t n : kLengths) {
    for (int64_t rows : {1, 5, 17}) {
      const std::vector<float> x = random_values(static_cast<size_t>(rows * n), uint32_t(n * rows));
      const std::vector<float> e = random_values(static_cast<size_t>(n), uint32_t(n + 1));
      const std::vector<float> e2 = random_values(static_cast<size_t>(n), uint32_t(n + 2));
      for (int mode = 0; mode < 4; ++mode) {
        const bool second = mode & 1, relu = mode & 2;
        std::vector<float> want(x.size());
        run_sliced(add_rows_scalar,
                   AddRowsArgs{rows, n, x.data(), e.data(), second ? e2.data() : nullptr, relu,
                               want.data()},
                   1);
        for (const KernelVariant& v : host_exact_variants("add_rows")) {
          for (int nth : {1, 2, 3}) {
            std::vector<float> got = x;  // in place
            run_sliced(v.as<AddRowsFn>(),
                       AddRowsArgs{rows, n, got.data(), e.data(), second ? e2.data() : nullptr,
                                   relu, got.data()},
                       nth);
            ASSERT_TRUE(same_bits(want, got))
                << v.name << " n=" << n << " rows=" << rows << " mode=" << mode;
          }
        }
      }
    }
  }
}

TEST(AddRows, ScalarAddsTheEmbeddingsInOrderThenRelu) {
  const int64_t rows = 3, n = 5;
  const std::vector<float> x = {1e8f, -1.0f, 0.5f, -0.0f, 2.0f, 3, 4, 5, 6, 7, -8, -9, 10, 11, 12};
  const std::vector<float> e = {1.0f, 0.25f, -3.0f, 0.0f, -2.0f};
  const std::vector<float> e2 = {-1e8f, 0.5f, 1.0f, -0.0f, 0.0f};
  std::vector<float> y(15);
  add_rows_scalar({rows, n, x.data(), e.data(), e2.data(), true, y.data()}, {0, 1});
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t j = 0; j < n; ++j) {
      const float t = (x[r * n + j] + e[j]) + e2[j];
      EXPECT_EQ(y[r * n + j], t > 0 ? t : 0.0f);
      EXPECT_FALSE(std::signbit(y[r * n + j]));
    }
  EXPECT_EQ(y[0], 0.0f);  // (1e8 + 1) - 1e8 rounds to 0 in float: the order is pinned
}

TEST(ChannelGate, EveryVariantMatchesScalarBitForBit) {
  std::vector<int64_t> channels(std::begin(kLengths), std::end(kLengths));
  channels.push_back(kGateChannelChunk + 13);  // two chunks
  for (int64_t C : channels) {
    for (int64_t pixels : {1, 6}) {
      for (int64_t batch : {1, 2}) {
        const size_t n = static_cast<size_t>(batch * pixels * C);
        const std::vector<float> x = random_values(n, uint32_t(C));
        const std::vector<float> g = random_values(static_cast<size_t>(batch * C), uint32_t(C + 7));
        const std::vector<float> r = random_values(n, uint32_t(C + 9));
        for (bool residual : {false, true}) {
          std::vector<float> want(n);
          run_sliced(channel_gate_scalar,
                     ChannelGateArgs{batch, pixels, C, x.data(), g.data(),
                                     residual ? r.data() : nullptr, want.data()},
                     1);
          for (const KernelVariant& v : host_exact_variants("channel_gate")) {
            for (int nth : {1, 2, 3}) {
              std::vector<float> got = x;
              run_sliced(v.as<ChannelGateFn>(),
                         ChannelGateArgs{batch, pixels, C, got.data(), g.data(),
                                         residual ? r.data() : nullptr, got.data()},
                         nth);
              ASSERT_TRUE(same_bits(want, got)) << v.name << " C=" << C << " residual=" << residual;
            }
          }
        }
      }
    }
  }
}

// hsigmoid(t) = relu6(t + 3) / 6: saturates to exactly 0 and 1, and is within an ulp of the
// double-precision value in between.
TEST(ChannelGate, ScalarAppliesHardSigmoidPerChannel) {
  const std::vector<float> g = {-10.0f, -3.0f, -1.0f, 0.0f, 1.5f, 3.0f, 100.0f};
  const int64_t C = static_cast<int64_t>(g.size());
  const std::vector<float> x = random_values(static_cast<size_t>(2 * C), 3, 1.0f, false);
  std::vector<float> y(x.size());
  channel_gate_scalar({1, 2, C, x.data(), g.data(), nullptr, y.data()}, {0, 1});
  for (int64_t p = 0; p < 2; ++p)
    for (int64_t c = 0; c < C; ++c) {
      const double h = std::min(std::max(static_cast<double>(g[c]) + 3.0, 0.0), 6.0) / 6.0;
      const float xv = x[p * C + c], yv = y[p * C + c];
      if (h == 0.0 || h == 1.0) {
        EXPECT_EQ(yv, static_cast<float>(xv * h)) << c;
      } else {
        EXPECT_NEAR(yv, xv * h, 2 * std::fabs(xv * h) * 0x1p-24) << c;
      }
    }
}

TEST(SamplingLocations, EveryVariantMatchesScalarBitForBit) {
  for (int64_t n : {2, 4, 6, 8, 10, 16, 18, 48, 96}) {
    const int64_t rows = 13;
    const std::vector<float> off = random_values(static_cast<size_t>(rows * n), uint32_t(n));
    std::vector<float> norm(static_cast<size_t>(n));
    for (int64_t j = 0; j < n; ++j) norm[j] = static_cast<float>(1 + (j * 7) % 13);
    const std::vector<float> ref = random_values(static_cast<size_t>(rows * 2), 4, 0.5f);
    for (bool with_ref : {false, true}) {
      std::vector<float> want(off.size());
      run_sliced(sampling_locations_scalar,
                 SamplingLocationsArgs{rows, n, off.data(), norm.data(),
                                       with_ref ? ref.data() : nullptr, want.data()},
                 1);
      for (int64_t q = 0; q < rows; ++q)
        for (int64_t j = 0; j < n; ++j) {
          const float d = off[q * n + j] / norm[j];
          const float expect = with_ref ? ref[2 * q + (j & 1)] + d : d;
          ASSERT_TRUE(std::memcmp(&expect, &want[q * n + j], 4) == 0) << q << "," << j;
        }
      for (const KernelVariant& v : host_exact_variants("sampling_locations")) {
        for (int nth : {1, 2, 3}) {
          std::vector<float> got = off;
          run_sliced(v.as<SamplingLocationsFn>(),
                     SamplingLocationsArgs{rows, n, got.data(), norm.data(),
                                           with_ref ? ref.data() : nullptr, got.data()},
                     nth);
          ASSERT_TRUE(same_bits(want, got)) << v.name << " n=" << n << " ref=" << with_ref;
        }
      }
    }
  }
}

}  // namespace
}  // namespace dvr
