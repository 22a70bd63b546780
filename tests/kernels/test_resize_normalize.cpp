// resize_normalize: every exact variant equals the scalar reference bit for bit (any size, scale
// and thread count); the scalar reference follows the align_corners = false bilinear definition.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "kernels/image/resize_normalize.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct Size {
  int32_t in_h, in_w, out_h, out_w;
};

std::vector<Size> sizes() {
  std::vector<Size> s = {{1, 1, 1, 1},  {5, 7, 13, 17}, {128, 256, 32, 64}, {32, 64, 32, 64},
                         {9, 3, 4, 11}, {2, 2, 3, 9},   {17, 29, 7, 5},     {64, 40, 64, 40}};
#if !defined(DVR_TEST_EMULATED)
  s.push_back({1080, 1920, 256, 704});
  s.push_back({300, 500, 128, 352});
#endif
  return s;
}

const float kMean[3] = {123.675f, 116.28f, 103.53f};
const float kStd[3] = {58.395f, 57.12f, 57.375f};

struct Problem {
  Size size;
  std::vector<uint8_t> image;
  Problem(const Size& s, uint32_t seed) : size(s) {
    std::mt19937 rng(seed);
    image.resize(static_cast<size_t>(s.in_h) * s.in_w * 3);
    for (uint8_t& v : image) v = static_cast<uint8_t>(rng() & 0xff);
  }
  std::vector<float> run(ResizeNormalizeFn fn, int nth) const {
    std::vector<float> out(static_cast<size_t>(size.out_h) * size.out_w * 3, -7.25f);
    std::vector<float> scratch(resize_normalize_scratch_bytes(size.in_w, size.out_w, nth) /
                               sizeof(float));
    ResizeNormalizeArgs a;
    a.image = image.data();
    a.in_h = size.in_h;
    a.in_w = size.in_w;
    a.out_h = size.out_h;
    a.out_w = size.out_w;
    a.mean = kMean;
    a.stddev = kStd;
    a.out = out.data();
    a.scratch = scratch.data();
    for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
    return out;
  }
};

TEST(ResizeNormalize, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("resize_normalize");
  ASSERT_TRUE(level_is_scalar(variants.at(0).level));
  uint32_t seed = 1;
  for (const Size& s : sizes()) {
    const Problem p(s, seed++);
    const std::vector<float> want = p.run(resize_normalize_scalar, 1);
    for (const KernelVariant& v : variants) {
      for (int nth : {1, 2, 3}) {
        const std::vector<float> got = p.run(v.as<ResizeNormalizeFn>(), nth);
        ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size() * sizeof(float)), 0)
            << v.name << " " << s.in_h << "x" << s.in_w << " -> " << s.out_h << "x" << s.out_w
            << " threads=" << nth;
      }
    }
  }
}

// PyTorch's source index for align_corners = false, in double precision.
struct TapD {
  int64_t i0, i1;
  double l;
};
TapD tap_double(int64_t o, int64_t in, int64_t out) {
  const double s =
      std::max((o + 0.5) * static_cast<double>(in) / static_cast<double>(out) - 0.5, 0.0);
  const int64_t i0 = std::min(static_cast<int64_t>(std::floor(s)), in - 1);
  return {i0, i0 < in - 1 ? i0 + 1 : i0, s - static_cast<double>(i0)};
}

// The float taps are the double-precision ones up to the rounding of the source coordinate
// (|s| < in, a few roundings of relative size 2^-24 each).
TEST(ResizeNormalize, TapsFollowTheAlignCornersFalseSourceIndex) {
  for (const Size& s : sizes()) {
    for (int32_t o = 0; o < s.out_w; ++o) {
      const ResizeTap t = resize_tap(o, s.in_w, s.out_w);
      const TapD d = tap_double(o, s.in_w, s.out_w);
      const double tol = 4.0 * s.in_w * 0x1p-24;
      const double sf = t.i0 + static_cast<double>(t.l), sd = d.i0 + d.l;
      ASSERT_NEAR(sf, sd, tol) << "out " << o << " of " << s.out_w << " from " << s.in_w;
      if (std::fabs(d.l) > tol && std::fabs(d.l - 1) > tol) {
        ASSERT_EQ(t.i0, d.i0);
        ASSERT_EQ(t.i1, d.i1);
      }
      ASSERT_EQ(t.h, 1.0f - t.l);
    }
  }
}

// With the kernel's taps, the interpolation and normalisation in double precision: the float result
// differs by the roundings of a few operations on values below 255 / 57 (~5 ulp of 255, divided by
// std).
TEST(ResizeNormalize, ScalarFollowsTheBilinearDefinition) {
  for (const Size& s : sizes()) {
    const Problem p(s, 77);
    const std::vector<float> got = p.run(resize_normalize_scalar, 2);
    for (int32_t oy = 0; oy < s.out_h; ++oy) {
      const ResizeTap ty = resize_tap(oy, s.in_h, s.out_h);
      for (int32_t ox = 0; ox < s.out_w; ++ox) {
        const ResizeTap tx = resize_tap(ox, s.in_w, s.out_w);
        for (int c = 0; c < 3; ++c) {
          auto px = [&](int32_t y, int32_t x) {
            return static_cast<double>(p.image[(static_cast<size_t>(y) * s.in_w + x) * 3 + c]);
          };
          const double top = tx.h * px(ty.i0, tx.i0) + tx.l * px(ty.i0, tx.i1);
          const double bottom = tx.h * px(ty.i1, tx.i0) + tx.l * px(ty.i1, tx.i1);
          const double want = ((ty.h * top + ty.l * bottom) - kMean[c]) / kStd[c];
          const float y = got[(static_cast<size_t>(oy) * s.out_w + ox) * 3 + c];
          ASSERT_NEAR(y, want, 5 * 255 * 0x1p-24 / 57 + 4 * std::fabs(want) * 0x1p-24)
              << oy << "," << ox << "," << c;
        }
      }
    }
  }
}

TEST(ResizeNormalize, SameSizeReturnsTheNormalisedPixels) {
  const Problem p({6, 10, 6, 10}, 5);
  const std::vector<float> got = p.run(resize_normalize_scalar, 1);
  for (size_t i = 0; i < got.size(); ++i) {
    const int c = static_cast<int>(i % 3);
    EXPECT_EQ(got[i], (static_cast<float>(p.image[i]) - kMean[c]) / kStd[c]) << i;
  }
}

TEST(ResizeNormalize, UpscalingReplicatesTheEdgePixels) {
  const Problem p({3, 4, 12, 16}, 9);
  const std::vector<float> got = p.run(resize_normalize_scalar, 1);
  // Output (0, 0) has a negative source coordinate on both axes (clamped to 0); the last output has
  // one past the last pixel (both taps on it).
  for (int c = 0; c < 3; ++c) {
    EXPECT_EQ(got[c], (static_cast<float>(p.image[c]) - kMean[c]) / kStd[c]);
    const size_t last_in = (3 * 4 - 1) * 3 + c, last_out = (12 * 16 - 1) * 3 + c;
    EXPECT_NEAR(got[last_out], (p.image[last_in] - kMean[c]) / kStd[c], 1e-5);
  }
}

}  // namespace
}  // namespace dvr
