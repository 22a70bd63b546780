#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <random>
#include <vector>

#include "kernels/bev_sample/bev_sample.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct Shape {
  int32_t height, width, channels;
  float half_extent_m;
  int64_t points, extra_ldo;
};

std::vector<Shape> shapes() {
  std::vector<Shape> s = {
      {1, 1, 1, 1.0f, 5, 0},
      {7, 5, 13, 3.0f, 40, 2},
      {16, 16, 64, 32.0f, 77, 0},
      {9, 12, 75, 12.5f, 23, 1},
  };
#if !defined(DVR_TEST_EMULATED)
  s.push_back({128, 128, 256, 32.0f, 300, 0});
  s.push_back({31, 17, 8, 20.0f, 101, 4});
  s.push_back({3, 40, 129, 7.0f, 64, 0});
#endif
  return s;
}

std::vector<float> nan_buffer(size_t n) {
  return std::vector<float>(n, std::numeric_limits<float>::quiet_NaN());
}

struct Problem {
  Shape shape;
  int64_t ldo = 0;
  std::vector<float> bev, xy;
  std::vector<BevSampleTableEntry> table;

  // Points mostly over the map and its border, a few far outside and, when `non_finite`, a few
  // NaN / infinite coordinates.
  Problem(const Shape& s, uint32_t seed, bool non_finite) : shape(s) {
    ldo = s.channels + s.extra_ldo;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> val(-1.0f, 1.0f);
    std::uniform_real_distribution<float> coord(-1.2f * s.half_extent_m, 1.2f * s.half_extent_m);
    bev.resize(static_cast<size_t>(s.height) * s.width * s.channels);
    for (float& v : bev) v = val(rng);
    for (int64_t n = 0; n < 2 * s.points; ++n) {
      const int kind = static_cast<int>(rng() % 30);
      float c = coord(rng);
      if (kind == 0) c = 5.0f * s.half_extent_m;
      if (kind == 1) c = s.half_extent_m;
      if (non_finite && kind == 2) c = std::numeric_limits<float>::quiet_NaN();
      if (non_finite && kind == 3) c = -std::numeric_limits<float>::infinity();
      xy.push_back(c);
    }
    table.resize(s.points);
    bev_sample_table_build(s.height, s.width, s.half_extent_m, s.points, xy.data(), table.data());
  }

  BevSampleArgs direct(float* out) const {
    BevSampleArgs a;
    a.bev = bev.data();
    a.height = shape.height;
    a.width = shape.width;
    a.channels = shape.channels;
    a.half_extent_m = shape.half_extent_m;
    a.points = shape.points;
    a.xy = xy.data();
    a.out = out;
    a.ldo = ldo;
    return a;
  }

  BevSampleTableArgs tabled(float* out) const {
    BevSampleTableArgs a;
    a.bev = bev.data();
    a.channels = shape.channels;
    a.points = shape.points;
    a.table = table.data();
    a.out = out;
    a.ldo = ldo;
    return a;
  }
};

template <class Fn, class Args>
void run(Fn fn, const Args& a, int nth) {
  if (nth == 0) {
#pragma omp parallel num_threads(2)
    fn(a, ThreadSlice{omp_get_thread_num(), omp_get_num_threads()});
  } else {
    for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
  }
}

TEST(BevSample, EveryVariantOfBothFormsMatchesScalarDirectBitForBit) {
  const std::vector<KernelVariant> direct = host_exact_variants("bev_sample");
  const std::vector<KernelVariant> tabled = host_exact_variants("bev_sample_table");
  ASSERT_FALSE(direct.empty());
  ASSERT_FALSE(tabled.empty());
  ASSERT_EQ(direct[0].level, Level::scalar);
  ASSERT_EQ(tabled[0].level, Level::scalar);
  uint32_t seed = 1;
  for (const Shape& s : shapes()) {
    const Problem pb(s, seed++, true);
    std::vector<float> expect = nan_buffer(s.points * pb.ldo);
    bev_sample_scalar(pb.direct(expect.data()), {0, 1});
    for (int nth : {1, 2, 3, 0}) {
      for (const KernelVariant& kv : direct) {
        std::vector<float> got = nan_buffer(expect.size());
        run(kv.as<BevSampleFn>(), pb.direct(got.data()), nth);
        EXPECT_EQ(std::memcmp(got.data(), expect.data(), got.size() * sizeof(float)), 0)
            << kv.name << " nth=" << nth << " (0 = OpenMP) " << s.height << "x" << s.width << "x"
            << s.channels << " points=" << s.points;
      }
      for (const KernelVariant& kv : tabled) {
        std::vector<float> got = nan_buffer(expect.size());
        run(kv.as<BevSampleTableFn>(), pb.tabled(got.data()), nth);
        EXPECT_EQ(std::memcmp(got.data(), expect.data(), got.size() * sizeof(float)), 0)
            << kv.name << " nth=" << nth << " (0 = OpenMP) " << s.height << "x" << s.width << "x"
            << s.channels << " points=" << s.points;
      }
    }
  }
}

// torch.nn.functional.grid_sample of one channel at normalised (gx, gy), align_corners = false,
// padding zeros, in double.
#if !defined(DVR_TEST_EMULATED)
// An output just over kBevSampleStreamBytes (written with non-temporal stores by the AVX2
// variants where a block is 32-byte aligned): the same bytes as the scalar reference, for an
// aligned output and for one a float off alignment.
TEST(BevSample, OutputsBeyondTheStreamingSizeGiveTheSameBytes) {
  const int32_t C = 256;
  const int64_t points = kBevSampleStreamBytes / (C * static_cast<int64_t>(sizeof(float))) + 7;
  const Problem pb({128, 128, C, 32.0f, points, 0}, 99, false);
  const size_t n = static_cast<size_t>(points) * C;
  std::vector<float> expect = nan_buffer(n);
  bev_sample_scalar(pb.direct(expect.data()), {0, 1});
  std::unique_ptr<float, decltype(&std::free)> buffer(
      static_cast<float*>(std::aligned_alloc(64, (n + 16) * sizeof(float))), &std::free);
  ASSERT_NE(buffer, nullptr);
  for (int offset : {0, 1}) {
    float* out = buffer.get() + offset;
    for (int nth : {1, 2, 0}) {
      for (const KernelVariant& kv : host_exact_variants("bev_sample")) {
        std::fill(out, out + n, std::numeric_limits<float>::quiet_NaN());
        run(kv.as<BevSampleFn>(), pb.direct(out), nth);
        EXPECT_EQ(std::memcmp(out, expect.data(), n * sizeof(float)), 0)
            << kv.name << " offset=" << offset << " nth=" << nth;
      }
      for (const KernelVariant& kv : host_exact_variants("bev_sample_table")) {
        std::fill(out, out + n, std::numeric_limits<float>::quiet_NaN());
        run(kv.as<BevSampleTableFn>(), pb.tabled(out), nth);
        EXPECT_EQ(std::memcmp(out, expect.data(), n * sizeof(float)), 0)
            << kv.name << " offset=" << offset << " nth=" << nth;
      }
    }
  }
}
#endif

double grid_sample(const std::vector<float>& bev, int32_t H, int32_t W, int32_t C, int32_t c,
                   double gx, double gy) {
  const double ix = ((gx + 1.0) * W - 1.0) / 2.0, iy = ((gy + 1.0) * H - 1.0) / 2.0;
  const double x0 = std::floor(ix), y0 = std::floor(iy);
  double sum = 0.0;
  for (int dy = 0; dy < 2; ++dy) {
    for (int dx = 0; dx < 2; ++dx) {
      const double xc = x0 + dx, yc = y0 + dy;
      if (xc < 0 || xc >= W || yc < 0 || yc >= H) continue;
      const double w = (dx ? ix - x0 : 1.0 - (ix - x0)) * (dy ? iy - y0 : 1.0 - (iy - y0));
      sum += w * bev[(static_cast<int64_t>(yc) * W + static_cast<int64_t>(xc)) * C + c];
    }
  }
  return sum;
}

TEST(BevSample, ScalarMatchesDoubleGridSample) {
  uint32_t seed = 50;
  for (const Shape& s : shapes()) {
    const Problem pb(s, seed++, false);
    std::vector<float> got = nan_buffer(s.points * pb.ldo);
    bev_sample_scalar(pb.direct(got.data()), {0, 1});
    // Values are bounded by 1. The pixel coordinate px = fma(x, W / 2R, W / 2 - 0.5) carries the
    // rounding of W / 2R (2^-24 relative, times |x| W / 2R <= 2.5 W) and of the fma (2^-24 of
    // |px| <= 3 W); bilinear values move by at most 2 per pixel of shift and axis; the 6 weight
    // operations and 4 fma add 2^-24 each. Doubled for margin.
    const double eps = std::ldexp(1.0, -24);
    const double coord = eps * 6.0 * std::max(s.width, s.height);
    const double tol = 2.0 * (2.0 * 2.0 * coord + 10.0 * eps);
    for (int64_t n = 0; n < s.points; ++n) {
      const double gx = pb.xy[2 * n] / double(s.half_extent_m);
      const double gy = pb.xy[2 * n + 1] / double(s.half_extent_m);
      for (int32_t c = 0; c < s.channels; ++c) {
        const double want = grid_sample(pb.bev, s.height, s.width, s.channels, c, gx, gy);
        ASSERT_NEAR(got[n * pb.ldo + c], want, tol) << "point " << n << " c=" << c;
      }
    }
  }
}

// The MODEL.md grid: 128 x 128 cells of 0.5 m over [-32, 32] m, row follows y, column follows x.
constexpr int32_t kCells = 128, kChannels = 24;
constexpr float kHalf = 32.0f;

float cell_centre(int32_t index) { return -kHalf + 0.5f * (index + 0.5f); }

std::vector<float> sample_all_variants(const std::vector<float>& bev, const std::vector<float>& xy,
                                       std::vector<std::string>* names) {
  std::vector<float> all;
  const int64_t points = static_cast<int64_t>(xy.size()) / 2;
  for (const KernelVariant& kv : host_exact_variants("bev_sample")) {
    std::vector<float> out = nan_buffer(points * kChannels);
    BevSampleArgs a;
    a.bev = bev.data();
    a.height = kCells;
    a.width = kCells;
    a.channels = kChannels;
    a.half_extent_m = kHalf;
    a.points = points;
    a.xy = xy.data();
    a.out = out.data();
    a.ldo = kChannels;
    kv.as<BevSampleFn>()(a, {0, 1});
    all.insert(all.end(), out.begin(), out.end());
    names->push_back(kv.name);
  }
  for (const KernelVariant& kv : host_exact_variants("bev_sample_table")) {
    std::vector<BevSampleTableEntry> table(points);
    bev_sample_table_build(kCells, kCells, kHalf, points, xy.data(), table.data());
    std::vector<float> out = nan_buffer(points * kChannels);
    BevSampleTableArgs a;
    a.bev = bev.data();
    a.channels = kChannels;
    a.points = points;
    a.table = table.data();
    a.out = out.data();
    a.ldo = kChannels;
    kv.as<BevSampleTableFn>()(a, {0, 1});
    all.insert(all.end(), out.begin(), out.end());
    names->push_back(kv.name);
  }
  return all;
}

TEST(BevSample, DeltaAtACellIsReadBackAtItsCentreAndHalvedHalfWayToItsNeighbours) {
  // Row 10 (y), column 100 (x), channel 7: distinct row and column pin which axis is which.
  const int32_t row = 10, col = 100, ch = 7;
  std::vector<float> bev(kCells * kCells * kChannels, 0.0f);
  bev[(row * kCells + col) * kChannels + ch] = 1.0f;
  const float x = cell_centre(col), y = cell_centre(row);
  const std::vector<float> xy = {
      x,         y,          // centre: 1
      x + 0.25f, y,          // half-way to column 101: 1/2
      x,         y - 0.25f,  // half-way to row 9: 1/2
      x - 0.25f, y + 0.25f,  // between four cells: 1/4
      y,         x,          // x and y swapped: the cell (100, 10), which holds 0
  };
  const float expect[] = {1.0f, 0.5f, 0.5f, 0.25f, 0.0f};
  std::vector<std::string> names;
  const std::vector<float> all = sample_all_variants(bev, xy, &names);
  const int64_t points = 5;
  for (size_t v = 0; v < names.size(); ++v) {
    for (int64_t n = 0; n < points; ++n) {
      for (int32_t c = 0; c < kChannels; ++c) {
        EXPECT_EQ(all[(v * points + n) * kChannels + c], c == ch ? expect[n] : 0.0f)
            << names[v] << " point " << n << " c=" << c;
      }
    }
  }
}

TEST(BevSample, PointsOutsideTheGridContributeZeroAndTheEdgeSeesZeroPadding) {
  std::vector<float> bev(kCells * kCells * kChannels, 3.0f);
  const float inf = std::numeric_limits<float>::infinity();
  const std::vector<float> xy = {
      32.25f,
      0.0f,  // px = 128: both columns outside
      -32.25f,
      5.0f,  // px = -1
      1.0f,
      40.0f,  // far beyond +y
      -90.0f,
      -90.0f,  // far beyond both
      inf,
      0.0f,  // non-finite coordinates fall outside
      0.0f,
      std::nanf(""),
      32.0f,
      cell_centre(3),  // the +x edge: half the edge cell, half padding
      cell_centre(5),
      -32.0f,  // the -y edge
      -32.0f,
      32.0f,  // a corner of the map: a quarter
  };
  const float expect[] = {0, 0, 0, 0, 0, 0, 1.5f, 1.5f, 0.75f};
  std::vector<std::string> names;
  const std::vector<float> all = sample_all_variants(bev, xy, &names);
  const int64_t points = 9;
  for (size_t v = 0; v < names.size(); ++v) {
    for (int64_t n = 0; n < points; ++n) {
      for (int32_t c = 0; c < kChannels; ++c) {
        EXPECT_EQ(all[(v * points + n) * kChannels + c], expect[n]) << names[v] << " point " << n;
      }
    }
  }
}

TEST(BevSample, HalfExtentSetsTheCellSize) {
  // 8 rows x 16 columns over [-4, 4] m: cells of 0.5 m across x and 1 m across y.
  const int32_t H = 8, W = 16, C = 3;
  const float R = 4.0f;
  std::vector<float> bev(H * W * C);
  for (size_t i = 0; i < bev.size(); ++i) bev[i] = static_cast<float>(i);
  std::vector<float> xy;
  for (int32_t i = 0; i < H; ++i) {
    for (int32_t j = 0; j < W; ++j) {
      xy.push_back(-R + (2 * R / W) * (j + 0.5f));
      xy.push_back(-R + (2 * R / H) * (i + 0.5f));
    }
  }
  for (const KernelVariant& kv : host_exact_variants("bev_sample")) {
    std::vector<float> out = nan_buffer(bev.size());
    BevSampleArgs a;
    a.bev = bev.data();
    a.height = H;
    a.width = W;
    a.channels = C;
    a.half_extent_m = R;
    a.points = H * W;
    a.xy = xy.data();
    a.out = out.data();
    a.ldo = C;
    kv.as<BevSampleFn>()(a, {0, 1});
    EXPECT_EQ(std::memcmp(out.data(), bev.data(), bev.size() * sizeof(float)), 0) << kv.name;
  }
}

TEST(BevSample, TableMarksOutsideCornersAndKeepsInsideOnesInCornerOrder) {
  // Point 0 half-way between columns 126 and 127 on row 4's centre line; point 1 on the +x edge of
  // the same line (only the corners at column 127 inside).
  const std::vector<float> xy = {cell_centre(126) + 0.25f, cell_centre(4), 32.0f, cell_centre(4)};
  std::vector<BevSampleTableEntry> t(2);
  bev_sample_table_build(kCells, kCells, kHalf, 2, xy.data(), t.data());
  EXPECT_EQ(t[0].index[0], 4 * kCells + 126);
  EXPECT_EQ(t[0].index[1], 4 * kCells + 127);
  EXPECT_EQ(t[0].weight[0], 0.5f);
  EXPECT_EQ(t[0].weight[1], 0.5f);
  EXPECT_EQ(t[0].weight[2] + t[0].weight[3], 0.0f);  // row 5 at weight 0, inside the map
  EXPECT_EQ(t[1].index[0], 4 * kCells + 127);
  EXPECT_EQ(t[1].index[1], -1);
  EXPECT_EQ(t[1].index[3], -1);
  EXPECT_EQ(t[1].weight[0], 0.5f);
}

}  // namespace
}  // namespace dvr
