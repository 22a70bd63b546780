#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "kernels/msda/msda.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct Shape {
  int64_t queries;
  int32_t heads, head_dim, points;
  std::vector<std::pair<int32_t, int32_t>> hw;  // (H, W) per level
  int64_t extra_ldv, extra_ldo;                 // row padding beyond heads * head_dim
};

std::vector<Shape> shapes() {
  std::vector<Shape> s = {
      {1, 1, 8, 1, {{1, 1}}, 0, 0},
      {7, 2, 16, 3, {{5, 7}, {3, 4}}, 8, 3},
      {37, 8, 32, 8, {{13, 29}, {7, 15}, {4, 8}}, 0, 0},
      {19, 5, 64, 5, {{2, 3}, {1, 1}, {6, 5}}, 0, 5},
      // The limits: 4 levels x 16 points; 5 heads of 64 samples exceed one SIMD work item.
      {9, 5, 32, 16, {{3, 5}, {2, 2}, {7, 3}, {1, 4}}, 0, 2},
  };
#if !defined(DVR_TEST_EMULATED)
  s.push_back({100, 3, 24, 4, {{9, 11}}, 16, 0});
  s.push_back({64, 4, 40, 2, {{16, 16}, {8, 8}}, 0, 0});
  s.push_back({53, 6, 8, 7, {{31, 3}, {3, 31}, {1, 17}}, 0, 1});
  s.push_back({96, 8, 32, 8, {{32, 88}, {16, 44}, {8, 22}}, 0, 0});
#endif
  return s;
}

std::vector<MsdaLevel> make_levels(const Shape& s, int64_t* rows) {
  std::vector<MsdaLevel> lv;
  int64_t start = 0;
  for (auto [h, w] : s.hw) {
    lv.push_back({h, w, start});
    start += static_cast<int64_t>(h) * w;
  }
  *rows = start;
  return lv;
}

// Locations mostly inside the map, some on and across its borders, a few far outside and, when
// `non_finite`, a few NaN / infinite ones.
float random_coord(std::mt19937& rng, bool non_finite) {
  std::uniform_real_distribution<float> inside(-0.15f, 1.15f);
  const int kind = static_cast<int>(rng() % 40);
  if (kind == 0) return 0.0f;
  if (kind == 1) return 1.0f;
  if (kind == 2) return -3.0f;
  if (kind == 3) return 7.5f;
  if (non_finite && kind == 4) return std::numeric_limits<float>::quiet_NaN();
  if (non_finite && kind == 5) return std::numeric_limits<float>::infinity();
  if (non_finite && kind == 6) return -std::numeric_limits<float>::infinity();
  return inside(rng);
}

struct Problem {
  Shape shape;
  std::vector<MsdaLevel> levels;
  int64_t rows = 0, ldv = 0, ldo = 0;
  std::vector<float> value, locations, weights;

  Problem(const Shape& s, uint32_t seed, bool non_finite) : shape(s) {
    levels = make_levels(s, &rows);
    ldv = static_cast<int64_t>(s.heads) * s.head_dim + s.extra_ldv;
    ldo = static_cast<int64_t>(s.heads) * s.head_dim + s.extra_ldo;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> val(-1.0f, 1.0f), wt(0.0f, 0.25f);
    value.resize(rows * ldv);
    for (float& v : value) v = val(rng);
    const int64_t samples = s.queries * s.heads * static_cast<int64_t>(levels.size()) * s.points;
    locations.resize(2 * samples);
    for (float& u : locations) u = random_coord(rng, non_finite);
    weights.resize(samples);
    for (float& w : weights) w = wt(rng);
  }

  MsdaArgs args(float* out) const {
    MsdaArgs a;
    a.queries = shape.queries;
    a.heads = shape.heads;
    a.head_dim = shape.head_dim;
    a.levels = static_cast<int32_t>(levels.size());
    a.points = shape.points;
    a.level = levels.data();
    a.value = value.data();
    a.ldv = ldv;
    a.locations = locations.data();
    a.weights = weights.data();
    a.out = out;
    a.ldo = ldo;
    return a;
  }
};

template <class Fn, class Args>
void run_sequential(Fn fn, const Args& a, int nth) {
  for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
}

template <class Fn, class Args>
void run_openmp(Fn fn, const Args& a) {
#pragma omp parallel num_threads(2)
  fn(a, ThreadSlice{omp_get_thread_num(), omp_get_num_threads()});
}

// Output buffers start as a NaN pattern so that an unwritten element or a write into the row
// padding shows up in the comparison.
std::vector<float> nan_buffer(size_t n) {
  return std::vector<float>(n, std::numeric_limits<float>::quiet_NaN());
}

// torch.nn.functional.grid_sample of one channel, align_corners = false, padding zeros, in double:
// grid (gx, gy) in [-1, 1] over the map, pixel (i, j) at row start + i * W + j.
double grid_sample(const float* map, int64_t ld, int32_t H, int32_t W, int64_t start, double gx,
                   double gy) {
  const double ix = ((gx + 1.0) * W - 1.0) / 2.0;
  const double iy = ((gy + 1.0) * H - 1.0) / 2.0;
  const double x0 = std::floor(ix), y0 = std::floor(iy);
  double sum = 0.0;
  for (int dy = 0; dy < 2; ++dy) {
    for (int dx = 0; dx < 2; ++dx) {
      const double xc = x0 + dx, yc = y0 + dy;
      if (xc < 0 || xc >= W || yc < 0 || yc >= H) continue;
      const double w = (dx ? ix - x0 : 1.0 - (ix - x0)) * (dy ? iy - y0 : 1.0 - (iy - y0));
      sum += w * map[(start + static_cast<int64_t>(yc) * W + static_cast<int64_t>(xc)) * ld];
    }
  }
  return sum;
}

// Bound on |scalar - double| for one output summing n_samples weighted taps with weight sum
// sum_a over values bounded by 1: the fp32 pixel coordinate carries a rounding error of at most
// 2^-24 * (|u| W + 0.5) per axis (one fma; location sums add 2^-24 |u| W), moving the bilinear
// value by at most 2 per unit shift, plus 2^-24 for each of the ~6 weight operations and the 4
// fma of each of the n_samples taps.
double tolerance(double sum_a, int64_t n_samples, int32_t max_extent, double max_u) {
  const double eps = std::ldexp(1.0, -24);
  const double coord = eps * (2.0 * max_u * max_extent + 1.0);
  return 2.0 * sum_a * (2.0 * 2.0 * coord + 8.0 * eps) + 4.0 * n_samples * eps * sum_a;
}

TEST(Msda, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("msda");
  ASSERT_FALSE(variants.empty());
  ASSERT_EQ(variants[0].level, Level::scalar);
  uint32_t seed = 1;
  for (const Shape& s : shapes()) {
    const Problem pb(s, seed++, true);
    std::vector<float> expect = nan_buffer(s.queries * pb.ldo);
    msda_scalar(pb.args(expect.data()), {0, 1});
    for (const KernelVariant& kv : variants) {
      for (int nth : {1, 2, 3, 0}) {
        std::vector<float> got = nan_buffer(expect.size());
        if (nth == 0)
          run_openmp(kv.as<MsdaFn>(), pb.args(got.data()));
        else
          run_sequential(kv.as<MsdaFn>(), pb.args(got.data()), nth);
        EXPECT_EQ(std::memcmp(got.data(), expect.data(), got.size() * sizeof(float)), 0)
            << kv.name << " nth=" << nth << " (0 = OpenMP) queries=" << s.queries
            << " heads=" << s.heads << " head_dim=" << s.head_dim << " levels=" << s.hw.size()
            << " points=" << s.points;
      }
    }
  }
}

TEST(Msda, ScalarMatchesDoubleGridSample) {
  uint32_t seed = 100;
  for (const Shape& s : shapes()) {
    const Problem pb(s, seed++, false);
    std::vector<float> got = nan_buffer(s.queries * pb.ldo);
    msda_scalar(pb.args(got.data()), {0, 1});
    const int32_t L = static_cast<int32_t>(pb.levels.size());
    int32_t max_extent = 1;
    for (const MsdaLevel& lv : pb.levels) max_extent = std::max({max_extent, lv.width, lv.height});
    double worst = 0.0;
    for (int64_t q = 0; q < s.queries; ++q) {
      for (int32_t h = 0; h < s.heads; ++h) {
        const int64_t s0 = (q * s.heads + h) * L * s.points;
        double sum_a = 0.0, max_u = 0.0;
        for (int64_t i = 0; i < L * s.points; ++i) {
          sum_a += pb.weights[s0 + i];
          max_u = std::max({max_u, std::fabs(double(pb.locations[2 * (s0 + i)])),
                            std::fabs(double(pb.locations[2 * (s0 + i) + 1]))});
        }
        const double tol = tolerance(sum_a, L * s.points, max_extent, max_u);
        for (int32_t c = 0; c < s.head_dim; ++c) {
          double want = 0.0;
          for (int32_t l = 0; l < L; ++l) {
            for (int32_t p = 0; p < s.points; ++p) {
              const int64_t i = s0 + l * s.points + p;
              const double gx = 2.0 * pb.locations[2 * i] - 1.0;
              const double gy = 2.0 * pb.locations[2 * i + 1] - 1.0;
              want += pb.weights[i] * grid_sample(pb.value.data() + h * s.head_dim + c, pb.ldv,
                                                  pb.levels[l].height, pb.levels[l].width,
                                                  pb.levels[l].start, gx, gy);
            }
          }
          const double err = std::fabs(got[q * pb.ldo + h * s.head_dim + c] - want);
          worst = std::max(worst, err / tol);
          ASSERT_LE(err, tol) << "q=" << q << " h=" << h << " c=" << c;
        }
      }
    }
    EXPECT_LE(worst, 1.0);
  }
}

// One level, one point: every query samples pixel (row, col) at its centre.
MsdaArgs one_point_args(const std::vector<MsdaLevel>& lv, const std::vector<float>& value,
                        const std::vector<float>& loc, const std::vector<float>& w, int32_t heads,
                        int32_t head_dim, float* out) {
  MsdaArgs a;
  a.queries = static_cast<int64_t>(w.size()) / heads;
  a.heads = heads;
  a.head_dim = head_dim;
  a.levels = static_cast<int32_t>(lv.size());
  a.points = 1;
  a.level = lv.data();
  a.value = value.data();
  a.ldv = static_cast<int64_t>(heads) * head_dim;
  a.locations = loc.data();
  a.weights = w.data();
  a.out = out;
  a.ldo = a.ldv;
  return a;
}

TEST(Msda, ReferencePointAtPixelCentreReturnsThatPixel) {
  // Power-of-two sizes keep (j + 0.5) / W exact, so the tap has weight exactly 1 on one corner.
  for (auto [H, W] : {std::pair<int32_t, int32_t>{8, 16}, {32, 4}}) {
    const std::vector<MsdaLevel> lv = {{H, W, 0}};
    const int32_t heads = 2, D = 16;
    std::vector<float> value(static_cast<int64_t>(H) * W * heads * D);
    for (size_t i = 0; i < value.size(); ++i) value[i] = static_cast<float>(i % 97) - 40.0f;
    std::vector<float> loc, w;
    for (int32_t i = 0; i < H; ++i) {
      for (int32_t j = 0; j < W; ++j) {
        for (int32_t h = 0; h < heads; ++h) {
          loc.push_back((j + 0.5f) / W);
          loc.push_back((i + 0.5f) / H);
          w.push_back(1.0f);
        }
      }
    }
    for (const KernelVariant& kv : host_exact_variants("msda")) {
      std::vector<float> out = nan_buffer(value.size());
      kv.as<MsdaFn>()(one_point_args(lv, value, loc, w, heads, D, out.data()), {0, 1});
      EXPECT_EQ(std::memcmp(out.data(), value.data(), out.size() * sizeof(float)), 0) << kv.name;
    }
  }
}

TEST(Msda, ReferencePointAtOddSizedPixelCentreReturnsThatPixelClosely) {
  const int32_t H = 7, W = 11, heads = 1, D = 8;
  const std::vector<MsdaLevel> lv = {{H, W, 0}};
  std::vector<float> value(H * W * D);
  for (size_t i = 0; i < value.size(); ++i) value[i] = static_cast<float>(i % 13) + 1.0f;
  std::vector<float> loc, w;
  for (int32_t i = 0; i < H; ++i) {
    for (int32_t j = 0; j < W; ++j) {
      loc.push_back((j + 0.5f) / W);
      loc.push_back((i + 0.5f) / H);
      w.push_back(1.0f);
    }
  }
  std::vector<float> out(value.size());
  msda_scalar(one_point_args(lv, value, loc, w, heads, D, out.data()), {0, 1});
  // (j + 0.5) / W is rounded to fp32, so the tap may land 2^-24 * W off the centre.
  for (size_t i = 0; i < out.size(); ++i) EXPECT_NEAR(out[i], value[i], 1e-5 * value[i]) << i;
}

TEST(Msda, DeltaIsSampledBackAtItsCentreAndHalvedHalfWay) {
  // Level 1 of two levels (8 x 16 after a 4 x 4 level), head 1, channel 5 of D = 8.
  const std::vector<MsdaLevel> lv = {{4, 4, 0}, {8, 16, 16}};
  const int32_t heads = 2, D = 8, row = 3, col = 9;
  std::vector<float> value((16 + 8 * 16) * heads * D, 0.0f);
  value[(16 + row * 16 + col) * heads * D + 1 * D + 5] = 1.0f;
  // Two levels, one point each: weight 0 on level 0 (which holds zeros anyway), 0.75 on level 1.
  const float a = 0.75f;
  const std::vector<std::pair<float, float>> where = {
      {(col + 0.5f) / 16, (row + 0.5f) / 8},  // centre: a
      {(col + 1.0f) / 16, (row + 0.5f) / 8},  // half-way to the right neighbour: a / 2
      {(col + 0.5f) / 16, (row + 0.0f) / 8},  // half-way to the row above: a / 2
      {(col + 1.0f) / 16, (row + 1.0f) / 8},  // between four pixels: a / 4
  };
  const float expect[] = {a, a / 2, a / 2, a / 4};
  for (const KernelVariant& kv : host_exact_variants("msda")) {
    for (size_t i = 0; i < where.size(); ++i) {
      std::vector<float> loc, w;
      for (int32_t h = 0; h < heads; ++h) {
        for (int l = 0; l < 2; ++l) {
          loc.push_back(where[i].first);
          loc.push_back(where[i].second);
          w.push_back(l == 0 ? 0.0f : a);
        }
      }
      MsdaArgs args = one_point_args(lv, value, loc, w, heads, D, nullptr);
      args.queries = 1;
      args.points = 1;
      std::vector<float> out = nan_buffer(heads * D);
      args.out = out.data();
      kv.as<MsdaFn>()(args, {0, 1});
      for (int32_t c = 0; c < heads * D; ++c) {
        EXPECT_EQ(out[c], c == 1 * D + 5 ? expect[i] : 0.0f)
            << kv.name << " case " << i << " c=" << c;
      }
    }
  }
}

TEST(Msda, PointsOutsideTheMapContributeZero) {
  const int32_t H = 5, W = 6, D = 8;
  const std::vector<MsdaLevel> lv = {{H, W, 0}};
  std::vector<float> value(H * W * D, 1.0e30f);  // anything read would show
  // x = u W - 0.5 <= -1 or >= W (and likewise y) leaves every corner outside.
  const float inf = std::numeric_limits<float>::infinity();
  const std::vector<std::pair<float, float>> outside = {
      {-0.5f / W - 1e-3f, 0.5f},
      {1.0f + 0.5f / W + 1e-3f, 0.5f},
      {0.5f, -0.5f / H - 1e-3f},
      {0.5f, 1.0f + 0.5f / H + 1e-3f},
      {-4.0f, 9.0f},
      {inf, 0.5f},
      {0.5f, -inf},
      {std::nanf(""), 0.5f},
  };
  std::vector<float> loc, w;
  for (auto [u, v] : outside) {
    loc.push_back(u);
    loc.push_back(v);
    w.push_back(1.0f);
  }
  for (const KernelVariant& kv : host_exact_variants("msda")) {
    std::vector<float> out = nan_buffer(outside.size() * D);
    kv.as<MsdaFn>()(one_point_args(lv, value, loc, w, 1, D, out.data()), {0, 1});
    for (size_t i = 0; i < out.size(); ++i)
      EXPECT_EQ(out[i], 0.0f) << kv.name << " point " << i / D;
  }
}

TEST(Msda, BorderSampleSeesZeroPaddingNotTheEdgeValue) {
  // u = 0 puts x at -0.5: half the weight on column 0, half on the padding.
  const int32_t H = 4, W = 4, D = 8;
  const std::vector<MsdaLevel> lv = {{H, W, 0}};
  std::vector<float> value(H * W * D, 2.0f);
  const std::vector<float> loc = {0.0f, 0.625f, 1.0f, 1.0f};
  const std::vector<float> w = {1.0f, 1.0f};
  for (const KernelVariant& kv : host_exact_variants("msda")) {
    std::vector<float> out = nan_buffer(2 * D);
    kv.as<MsdaFn>()(one_point_args(lv, value, loc, w, 1, D, out.data()), {0, 1});
    for (int32_t c = 0; c < D; ++c) {
      EXPECT_EQ(out[c], 1.0f) << kv.name;      // left edge: 1/2 of the edge value
      EXPECT_EQ(out[D + c], 0.5f) << kv.name;  // bottom-right corner: 1/4
    }
  }
}

// ---- spatial cross-attention over several cameras ----

struct CameraProblem {
  Shape shape;
  int32_t cameras, anchors;
  std::vector<MsdaLevel> levels;
  int64_t rows = 0, ldv = 0, ldo = 0, camera_stride = 0;
  std::vector<float> value, offsets, weights;
  std::vector<uint8_t> visible;  // [cameras][queries][anchors]
  std::vector<float> ref_cam;    // [cameras][queries][anchors][2]
  std::vector<int32_t> query_begin, pair_camera;
  std::vector<float> pair_ref;

  CameraProblem(const Shape& s, int32_t cams, int32_t anch, uint32_t seed, bool non_finite)
      : shape(s), cameras(cams), anchors(anch) {
    levels = make_levels(s, &rows);
    ldv = static_cast<int64_t>(s.heads) * s.head_dim + s.extra_ldv;
    ldo = static_cast<int64_t>(s.heads) * s.head_dim + s.extra_ldo;
    camera_stride = rows * ldv + 3;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> val(-1.0f, 1.0f), wt(0.0f, 0.25f), off(-0.1f, 0.1f),
        ref(-0.1f, 1.1f);
    value.resize(cameras * camera_stride);
    for (float& v : value) v = val(rng);
    const int64_t samples = s.queries * s.heads * static_cast<int64_t>(levels.size()) * s.points;
    offsets.resize(2 * samples);
    for (float& o : offsets) o = rng() % 50 == 0 ? random_coord(rng, non_finite) : off(rng);
    weights.resize(samples);
    for (float& w : weights) w = wt(rng);
    visible.resize(cameras * s.queries * anchors);
    // About one anchor in five visible per camera: queries seen by none, one or several cameras.
    for (uint8_t& m : visible) m = rng() % 5 == 0;
    ref_cam.resize(2 * visible.size());
    for (float& r : ref_cam) r = ref(rng);
    query_begin.resize(s.queries + 1);
    const int64_t pairs = msda_camera_pairs_count(s.queries, cameras, anchors, visible.data());
    pair_camera.resize(pairs);
    pair_ref.resize(pairs * anchors * 2);
    msda_camera_pairs_build(s.queries, cameras, anchors, visible.data(), ref_cam.data(),
                            query_begin.data(), pair_camera.data(), pair_ref.data());
  }

  MsdaCameraPairs pairs() const {
    return {shape.queries,      cameras,        anchors, query_begin.data(),
            pair_camera.data(), pair_ref.data()};
  }

  MsdaCamerasArgs args(float* out) const {
    MsdaCamerasArgs a;
    a.heads = shape.heads;
    a.head_dim = shape.head_dim;
    a.levels = static_cast<int32_t>(levels.size());
    a.points = shape.points;
    a.level = levels.data();
    a.value = value.data();
    a.ldv = ldv;
    a.camera_stride = camera_stride;
    a.pairs = pairs();
    a.offsets = offsets.data();
    a.weights = weights.data();
    a.out = out;
    a.ldo = ldo;
    return a;
  }
};

TEST(MsdaCameras, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("msda_cameras");
  ASSERT_FALSE(variants.empty());
  ASSERT_EQ(variants[0].level, Level::scalar);
  uint32_t seed = 200;
  int32_t cams = 1;
  for (const Shape& s : shapes()) {
    // 8 anchors: the most one AVX-512 register holds; 9: the gather path of every variant.
    for (int32_t anchors : {1, 2, 4, 8, 9}) {
      const CameraProblem pb(s, cams, anchors, seed++, true);
      cams = cams % 5 + 1;
      std::vector<float> expect = nan_buffer(s.queries * pb.ldo);
      msda_cameras_scalar(pb.args(expect.data()), {0, 1});
      for (const KernelVariant& kv : variants) {
        for (int nth : {1, 2, 3, 0}) {
          std::vector<float> got = nan_buffer(expect.size());
          if (nth == 0)
            run_openmp(kv.as<MsdaCamerasFn>(), pb.args(got.data()));
          else
            run_sequential(kv.as<MsdaCamerasFn>(), pb.args(got.data()), nth);
          EXPECT_EQ(std::memcmp(got.data(), expect.data(), got.size() * sizeof(float)), 0)
              << kv.name << " nth=" << nth << " (0 = OpenMP) queries=" << s.queries
              << " cameras=" << pb.cameras << " anchors=" << anchors << " heads=" << s.heads
              << " head_dim=" << s.head_dim << " levels=" << s.hw.size() << " points=" << s.points;
        }
      }
    }
  }
}

TEST(MsdaCameras, ScalarMatchesDoubleGridSampleAveragedOverCameras) {
  uint32_t seed = 300;
  for (const Shape& s : shapes()) {
    const CameraProblem pb(s, 3, 2, seed++, false);
    std::vector<float> got = nan_buffer(s.queries * pb.ldo);
    msda_cameras_scalar(pb.args(got.data()), {0, 1});
    const int32_t L = static_cast<int32_t>(pb.levels.size());
    int32_t max_extent = 1;
    for (const MsdaLevel& lv : pb.levels) max_extent = std::max({max_extent, lv.width, lv.height});
    for (int64_t q = 0; q < s.queries; ++q) {
      // The cameras that see q, straight from the visibility mask.
      std::vector<int32_t> seen;
      for (int32_t n = 0; n < pb.cameras; ++n) {
        bool any = false;
        for (int32_t z = 0; z < pb.anchors; ++z)
          any |= pb.visible[(n * s.queries + q) * pb.anchors + z] != 0;
        if (any) seen.push_back(n);
      }
      for (int32_t h = 0; h < s.heads; ++h) {
        const int64_t s0 = (q * s.heads + h) * L * s.points;
        double sum_a = 0.0;
        for (int64_t i = 0; i < L * s.points; ++i) sum_a += pb.weights[s0 + i];
        const double tol = tolerance(sum_a, seen.size() * L * s.points, max_extent, 9.0);
        for (int32_t c = 0; c < s.head_dim; ++c) {
          double want = 0.0;
          for (int32_t n : seen) {
            const float* ref = pb.ref_cam.data() + (n * s.queries + q) * pb.anchors * 2;
            for (int32_t l = 0; l < L; ++l) {
              for (int32_t p = 0; p < s.points; ++p) {
                const int64_t i = s0 + l * s.points + p;
                const int32_t z = p % pb.anchors;
                const double u = double(ref[2 * z]) + pb.offsets[2 * i];
                const double v = double(ref[2 * z + 1]) + pb.offsets[2 * i + 1];
                want += pb.weights[i] *
                        grid_sample(pb.value.data() + n * pb.camera_stride + h * s.head_dim + c,
                                    pb.ldv, pb.levels[l].height, pb.levels[l].width,
                                    pb.levels[l].start, 2.0 * u - 1.0, 2.0 * v - 1.0);
              }
            }
          }
          if (!seen.empty()) want /= static_cast<double>(seen.size());
          ASSERT_NEAR(got[q * pb.ldo + h * s.head_dim + c], want, tol)
              << "q=" << q << " h=" << h << " c=" << c << " cameras seeing q: " << seen.size();
        }
      }
    }
  }
}

TEST(MsdaCameras, AverageDividesByTheCamerasThatSeeTheQueryAndUnseenQueriesGetZero) {
  // Three cameras whose maps hold the constants 1, 2 and 6; one level, one anchor, one point at a
  // pixel centre with weight 1. Query 0 is seen by cameras 0 and 2, query 1 by camera 1 only,
  // query 2 by none, query 3 by all three.
  const int32_t H = 4, W = 8, D = 8, cams = 3, Q = 4;
  const std::vector<MsdaLevel> lv = {{H, W, 0}};
  const float constant[cams] = {1.0f, 2.0f, 6.0f};
  std::vector<float> value(cams * H * W * D);
  for (int32_t n = 0; n < cams; ++n) {
    std::fill(value.begin() + n * H * W * D, value.begin() + (n + 1) * H * W * D, constant[n]);
  }
  const bool sees[cams][Q] = {{1, 0, 0, 1}, {0, 1, 0, 1}, {1, 0, 0, 1}};
  std::vector<uint8_t> visible(cams * Q);
  std::vector<float> ref_cam(cams * Q * 2);
  for (int32_t n = 0; n < cams; ++n) {
    for (int32_t q = 0; q < Q; ++q) {
      visible[n * Q + q] = sees[n][q];
      ref_cam[2 * (n * Q + q)] = 2.5f / W;
      ref_cam[2 * (n * Q + q) + 1] = 1.5f / H;
    }
  }
  const int64_t pairs = msda_camera_pairs_count(Q, cams, 1, visible.data());
  ASSERT_EQ(pairs, 6);
  std::vector<int32_t> query_begin(Q + 1), pair_camera(pairs);
  std::vector<float> pair_ref(pairs * 2);
  msda_camera_pairs_build(Q, cams, 1, visible.data(), ref_cam.data(), query_begin.data(),
                          pair_camera.data(), pair_ref.data());
  const std::vector<float> offsets(Q * 2, 0.0f), weights(Q, 1.0f);
  MsdaCamerasArgs a;
  a.heads = 1;
  a.head_dim = D;
  a.levels = 1;
  a.points = 1;
  a.level = lv.data();
  a.value = value.data();
  a.ldv = D;
  a.camera_stride = H * W * D;
  a.pairs = {Q, cams, 1, query_begin.data(), pair_camera.data(), pair_ref.data()};
  a.offsets = offsets.data();
  a.weights = weights.data();
  a.ldo = D;
  const float expect[Q] = {(1.0f + 6.0f) / 2, 2.0f, 0.0f, (1.0f + 2.0f + 6.0f) / 3};
  for (const KernelVariant& kv : host_exact_variants("msda_cameras")) {
    std::vector<float> out = nan_buffer(Q * D);
    a.out = out.data();
    kv.as<MsdaCamerasFn>()(a, {0, 1});
    for (int32_t q = 0; q < Q; ++q) {
      for (int32_t c = 0; c < D; ++c) EXPECT_EQ(out[q * D + c], expect[q]) << kv.name << " q=" << q;
    }
  }
}

TEST(MsdaCameras, PairsAreQueryMajorWithCamerasAscendingAndTakeEveryAnchor) {
  // Camera n sees query q through anchor (q + n) % 3 when (q + n) is even.
  const int32_t Q = 5, cams = 3, Z = 3;
  std::vector<uint8_t> visible(cams * Q * Z, 0);
  std::vector<float> ref_cam(cams * Q * Z * 2);
  for (size_t i = 0; i < ref_cam.size(); ++i) ref_cam[i] = static_cast<float>(i);
  for (int32_t n = 0; n < cams; ++n) {
    for (int32_t q = 0; q < Q; ++q) {
      if ((q + n) % 2 == 0) visible[(n * Q + q) * Z + (q + n) % 3] = 1;
    }
  }
  const int64_t pairs = msda_camera_pairs_count(Q, cams, Z, visible.data());
  std::vector<int32_t> query_begin(Q + 1), pair_camera(pairs);
  std::vector<float> pair_ref(pairs * Z * 2);
  msda_camera_pairs_build(Q, cams, Z, visible.data(), ref_cam.data(), query_begin.data(),
                          pair_camera.data(), pair_ref.data());
  ASSERT_EQ(query_begin[0], 0);
  ASSERT_EQ(query_begin[Q], pairs);
  for (int32_t q = 0; q < Q; ++q) {
    std::vector<int32_t> want;
    for (int32_t n = 0; n < cams; ++n) {
      if ((q + n) % 2 == 0) want.push_back(n);
    }
    const std::vector<int32_t> got(pair_camera.begin() + query_begin[q],
                                   pair_camera.begin() + query_begin[q + 1]);
    EXPECT_EQ(got, want) << "q=" << q;
    for (int32_t k = query_begin[q]; k < query_begin[q + 1]; ++k) {
      for (int32_t i = 0; i < Z * 2; ++i) {
        EXPECT_EQ(pair_ref[k * Z * 2 + i], ref_cam[(pair_camera[k] * Q + q) * Z * 2 + i]);
      }
    }
  }
}

TEST(MsdaCameras, QueryRangesCoverEveryQueryOnceAndBalancePairs) {
  const CameraProblem pb({97, 1, 8, 1, {{2, 2}}, 0, 0}, 4, 2, 7, false);
  const MsdaCameraPairs pr = pb.pairs();
  for (int nth = 1; nth <= 5; ++nth) {
    int64_t next = 0;
    for (int ith = 0; ith < nth; ++ith) {
      const Range r = msda_cameras_query_range(pr, {ith, nth});
      if (r.empty()) continue;
      EXPECT_EQ(r.begin, next) << "nth=" << nth;
      next = r.end;
      // A share exceeds its cost share by less than one query (cost 1 + 16 * 4 at most).
      const int64_t total = pr.queries + 16 * pr.query_begin[pr.queries];
      const int64_t cost = r.size() + 16 * (pr.query_begin[r.end] - pr.query_begin[r.begin]);
      EXPECT_LE(cost, total / nth + 2 + 16 * 4) << "nth=" << nth << " ith=" << ith;
    }
    EXPECT_EQ(next, pr.queries) << "nth=" << nth;
  }
}

}  // namespace
}  // namespace dvr
