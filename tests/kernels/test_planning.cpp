// The planning-head kernels: waypoint_pool and traj_offset variants equal the scalar reference bit
// for bit; every scalar reference follows its definition; the filter and the choice follow the
// rules of weights/E2E.md (informative points only, all-dropped rule, lowest index on ties).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "kernels/bev_sample/bev_sample.h"
#include "kernels/planning/planning.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

std::vector<float> random_values(size_t n, uint32_t seed, float spread = 1.0f) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, spread);
  std::vector<float> v(n);
  for (float& x : v) x = g(rng);
  return v;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

TEST(WaypointPool, EveryVariantMatchesScalarBitForBit) {
  for (int64_t C : {1, 5, 8, 16, 31, 32, 33, 64, 100, 256}) {
    for (int64_t K : {1, 3, 8}) {
      const int64_t rows = 11;
      const std::vector<float> w = random_values(static_cast<size_t>(rows * K), uint32_t(C + K));
      const std::vector<float> s =
          random_values(static_cast<size_t>(rows * K * C), uint32_t(C * K));
      auto run = [&](WaypointPoolFn fn, int nth) {
        std::vector<float> out(static_cast<size_t>(rows * C), -7.25f);
        for (int ith = 0; ith < nth; ++ith)
          fn({rows, K, C, w.data(), s.data(), out.data()}, {ith, nth});
        return out;
      };
      const std::vector<float> want = run(waypoint_pool_scalar, 1);
      for (int64_t i = 0; i < rows; ++i)
        for (int64_t c = 0; c < C; ++c) {
          double acc = 0, mag = 0;
          for (int64_t k = 0; k < K; ++k) {
            acc += static_cast<double>(w[i * K + k]) * s[(i * K + k) * C + c];
            mag += std::fabs(static_cast<double>(w[i * K + k]) * s[(i * K + k) * C + c]);
          }
          // K chained FMAs: at most K roundings of relative size 2^-24 of the running magnitude.
          ASSERT_NEAR(want[i * C + c], acc, K * mag * 0x1p-24);
        }
      for (const KernelVariant& v : host_exact_variants("waypoint_pool"))
        for (int nth : {1, 2, 3})
          ASSERT_TRUE(same_bits(want, run(v.as<WaypointPoolFn>(), nth)))
              << v.name << " C=" << C << " K=" << K;
    }
  }
}

// The fused pool equals bev_sample_table followed by waypoint_pool bit for bit, and every variant
// equals its scalar reference; waypoints cover the map, its border and the outside.
TEST(BevWaypointPool, EqualsSamplingThenPoolingBitForBit) {
  for (int64_t C : {1, 5, 8, 16, 32, 33, 64, 100}) {
    const int32_t H = 7, W = 9;
    const int64_t rows = 6, K = 8, points = rows * K;
    const std::vector<float> bev = random_values(static_cast<size_t>(H * W * C), uint32_t(C));
    const std::vector<float> a = random_values(static_cast<size_t>(rows * K), uint32_t(C + 1));
    std::vector<float> xy = random_values(static_cast<size_t>(2 * points), uint32_t(C + 2), 25.0f);
    std::vector<BevSampleTableEntry> table(static_cast<size_t>(points));
    bev_sample_table_build(H, W, 20.0f, points, xy.data(), table.data());
    std::vector<float> samples(static_cast<size_t>(points * C)),
        want(static_cast<size_t>(rows * C));
    bev_sample_table_scalar(
        {bev.data(), static_cast<int32_t>(C), points, table.data(), samples.data(), C}, {0, 1});
    waypoint_pool_scalar({rows, K, C, a.data(), samples.data(), want.data()}, {0, 1});
    for (const KernelVariant& v : host_exact_variants("bev_waypoint_pool")) {
      for (int nth : {1, 2, 3}) {
        std::vector<float> got(want.size(), -7.25f);
        for (int ith = 0; ith < nth; ++ith)
          v.as<BevWaypointPoolFn>()({rows, K, C, a.data(), bev.data(), table.data(), got.data()},
                                    {ith, nth});
        ASSERT_TRUE(same_bits(want, got)) << v.name << " C=" << C << " threads=" << nth;
      }
    }
  }
}

TEST(TrajOffset, EveryVariantMatchesScalarAndAppliesTanhPiToHeadingsOnly) {
  for (int64_t rows : {1, 2, 7, 33}) {
    const int64_t n = rows * 8 * 3;
    const std::vector<float> vocab = random_values(static_cast<size_t>(n), uint32_t(rows), 10.0f);
    std::vector<float> off = random_values(static_cast<size_t>(n), uint32_t(rows + 1), 2.0f);
    off[2] = std::numeric_limits<float>::infinity();
    auto run = [&](TrajOffsetFn fn, int nth) {
      std::vector<float> out(static_cast<size_t>(n), -7.25f);
      for (int ith = 0; ith < nth; ++ith) fn({n, vocab.data(), off.data(), out.data()}, {ith, nth});
      return out;
    };
    const std::vector<float> want = run(traj_offset_scalar, 1);
    for (int64_t j = 0; j < n; ++j) {
      if (j % 3 != 2) {
        ASSERT_EQ(want[j], vocab[j] + off[j]);
      } else {
        // tanh within 2 ulp (kernels/math), then a multiply and an add: a few ulp of |pi| + |v|.
        const double h = std::tanh(static_cast<double>(off[j])) * M_PI;
        ASSERT_NEAR(want[j], vocab[j] + h, 4 * (std::fabs(vocab[j]) + M_PI) * 0x1p-24) << j;
      }
    }
    for (const KernelVariant& v : host_exact_variants("traj_offset"))
      for (int nth : {1, 2, 3})
        ASSERT_TRUE(same_bits(want, run(v.as<TrajOffsetFn>(), nth))) << v.name << " rows=" << rows;
  }
}

TEST(ScorerCombine, TernaryExpectationValuesAndWeightedSum) {
  const int64_t rows = 9;
  std::vector<float> p3(static_cast<size_t>(rows * 3)), q3(p3.size()), x1(rows), y1(rows);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int64_t i = 0; i < rows; ++i) {
    float a = u(rng), b = u(rng), c = u(rng), s = a + b + c;
    p3[i * 3] = a / s, p3[i * 3 + 1] = b / s, p3[i * 3 + 2] = c / s;
    a = u(rng), b = u(rng), c = u(rng), s = a + b + c;
    q3[i * 3] = a / s, q3[i * 3 + 1] = b / s, q3[i * 3 + 2] = c / s;
    x1[i] = u(rng);
    y1[i] = 10 * u(rng) - 5;
  }
  const float w[4] = {4.0f, 0.8f, 6.0f, 0.01f};
  std::vector<float> scores(static_cast<size_t>(rows * 4)), rank(rows);
  ScorerCombineArgs a;
  a.rows = rows;
  a.metrics = 4;
  a.in[0] = p3.data(), a.ld[0] = 3, a.kind[0] = ScoreKind::ternary;
  a.in[1] = x1.data(), a.ld[1] = 1, a.kind[1] = ScoreKind::value;
  a.in[2] = q3.data(), a.ld[2] = 3, a.kind[2] = ScoreKind::ternary;
  a.in[3] = y1.data(), a.ld[3] = 1, a.kind[3] = ScoreKind::value;
  a.weights = w;
  a.scores = scores.data();
  a.rank = rank.data();
  for (int ith = 0; ith < 2; ++ith) scorer_combine_scalar(a, {ith, 2});
  for (int64_t i = 0; i < rows; ++i) {
    const double s[4] = {0.5 * p3[i * 3 + 1] + p3[i * 3 + 2], x1[i],
                         0.5 * q3[i * 3 + 1] + q3[i * 3 + 2], y1[i]};
    double r = 0, mag = 0;
    for (int m = 0; m < 4; ++m) {
      EXPECT_NEAR(scores[i * 4 + m], s[m], 2 * std::fabs(s[m]) * 0x1p-24);
      r += w[m] * s[m];
      mag += std::fabs(w[m] * s[m]);
    }
    EXPECT_NEAR(rank[i], r, 6 * mag * 0x1p-24);
  }
}

// A forward camera 1.5 m above the ground, 200 x 100 image, principal point (100, 50), f = 100 px;
// mask 10 x 20.
struct FilterFixture {
  FilterCamera cam;
  int32_t mh = 10, mw = 20;
  FilterFixture() {
    const float K[9] = {100, 0, 100, 0, 100, 50, 0, 0, 1};
    // Columns: camera right = -y, down = -z, forward = +x, in the ego frame.
    const float R[9] = {0, 0, 1, -1, 0, 0, 0, -1, 0};
    std::memcpy(cam.K, K, sizeof K);
    std::memcpy(cam.R, R, sizeof R);
    cam.t[2] = 1.5f;
    cam.width = 200;
    cam.height = 100;
  }
  // Mask pixel of ego ground point (x, y), or false when behind or outside (double precision).
  bool pixel(double x, double y, int* row, int* col) const {
    const double d[3] = {x, y, -1.5};
    const double c[3] = {-d[1], -d[2], d[0]};
    if (c[2] <= 1e-5) return false;
    const double u = (100 * c[0] + 100 * c[2]) / c[2] / 200,
                 v = (100 * c[1] + 50 * c[2]) / c[2] / 100;
    if (u < 0 || u >= 1 || v < 0 || v >= 1) return false;
    *col = static_cast<int>(std::floor(u * mw));
    *row = static_cast<int>(std::floor(v * mh));
    return true;
  }
  std::vector<uint8_t> run(const std::vector<float>& traj, const std::vector<float>& logits,
                           const std::vector<uint8_t>* bytes,
                           std::vector<uint8_t>* informative = nullptr) const {
    const int64_t V = static_cast<int64_t>(traj.size() / 24);
    std::vector<uint8_t> keep(static_cast<size_t>(V), 7), info(static_cast<size_t>(V), 7);
    ProjectionFilterArgs a;
    a.candidates = V;
    a.poses = 8;
    a.traj = traj.data();
    a.camera = cam;
    a.mask_h = mh;
    a.mask_w = mw;
    a.mask_logits = bytes ? nullptr : logits.data();
    a.mask = bytes ? bytes->data() : nullptr;
    a.keep = keep.data();
    a.informative = info.data();
    for (int ith = 0; ith < 3; ++ith) projection_filter_scalar(a, {ith, 3});
    if (informative) *informative = info;
    return keep;
  }
};

std::vector<float> straight(std::vector<float> traj, double x0, double dx, double y) {
  for (int t = 0; t < 8; ++t) {
    traj.push_back(static_cast<float>(x0 + dx * t));
    traj.push_back(static_cast<float>(y));
    traj.push_back(0.0f);
  }
  return traj;
}

TEST(ProjectionFilter, DropsCandidatesCrossingNonDrivablePixelsOnly) {
  const FilterFixture f;
  int row = 0, col = 0;
  ASSERT_TRUE(f.pixel(10, 0, &row, &col));
  EXPECT_EQ(row, 6);
  EXPECT_EQ(col, 10);
  std::vector<float> traj;
  traj = straight(traj, 3, 1, 0);     // passes x = 10 at t = 7
  traj = straight(traj, 20, 2, 0);    // far ahead, other pixels
  traj = straight(traj, -20, 1, 0);   // behind the camera: says nothing
  traj = straight(traj, 10, 0, 100);  // outside the image on the left: says nothing
  std::vector<float> logits(static_cast<size_t>(f.mh * f.mw), 1.0f);
  logits[static_cast<size_t>(row * f.mw + col)] = -1.0f;
  const std::vector<uint8_t> keep = f.run(traj, logits, nullptr);
  EXPECT_EQ(keep, (std::vector<uint8_t>{0, 1, 1, 1}));
  // Every pixel non-drivable: only the candidates without an informative point survive.
  const std::vector<float> none(logits.size(), 0.0f);
  EXPECT_EQ(f.run(traj, none, nullptr), (std::vector<uint8_t>{0, 0, 1, 1}));
  // A byte mask gives the same decisions.
  std::vector<uint8_t> bytes(logits.size(), 255);
  bytes[static_cast<size_t>(row * f.mw + col)] = 0;
  EXPECT_EQ(f.run(traj, {}, &bytes), (std::vector<uint8_t>{0, 1, 1, 1}));
}

TEST(ProjectionFilter, PixelOfEveryPointMatchesADoublePrecisionProjection) {
  const FilterFixture f;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> ux(-5.0f, 60.0f), uy(-30.0f, 30.0f);
  for (int trial = 0; trial < 300; ++trial) {
    const float x = ux(rng), y = uy(rng);
    int row = 0, col = 0;
    std::vector<float> traj;
    traj = straight(traj, x, 0, y);
    const bool informative = f.pixel(x, y, &row, &col);
    std::vector<float> logits(static_cast<size_t>(f.mh * f.mw), 1.0f);
    if (informative) logits[static_cast<size_t>(row * f.mw + col)] = -1.0f;
    const std::vector<float> none(logits.size(), -1.0f);
    // Points within float rounding of a pixel border may fall on either side; skip them.
    const double u = 0.5 - 0.5 * y / x, v = 0.5 + 1.5 / x;
    const double fu = u * f.mw, fv = v * f.mh;
    if (x > 0 && (std::fabs(fu - std::round(fu)) < 1e-3 || std::fabs(fv - std::round(fv)) < 1e-3))
      continue;
    EXPECT_EQ(f.run(traj, logits, nullptr)[0], informative ? 0 : 1) << x << "," << y;
    EXPECT_EQ(f.run(traj, none, nullptr)[0], informative ? 0 : 1) << x << "," << y;
  }
}

TEST(ProjectionFilter, ReportsWhichCandidatesHadAnInformativePoint) {
  const FilterFixture f;
  std::vector<float> traj;
  traj = straight(traj, 3, 1, 0);     // in view
  traj = straight(traj, -20, 1, 0);   // behind the camera
  traj = straight(traj, 10, 0, 100);  // outside the image
  const std::vector<float> logits(static_cast<size_t>(f.mh * f.mw), 1.0f);
  std::vector<uint8_t> informative;
  EXPECT_EQ(f.run(traj, logits, nullptr, &informative), (std::vector<uint8_t>{1, 1, 1}));
  EXPECT_EQ(informative, (std::vector<uint8_t>{1, 0, 0}));
}

TEST(ProjectionFilter, ACandidateWithANonFiniteWaypointIsDroppedNotUninformative) {
  const FilterFixture f;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> traj;
  for (int c = 0; c < 4; ++c) traj = straight(traj, -20, 1, 0);  // behind: would say nothing
  traj[0] = nan;            // x of candidate 0
  traj[24 + 7 * 3 + 1] = inf;  // y of candidate 1's last pose
  traj[48 + 2] = -inf;      // heading of candidate 2
  const std::vector<float> logits(static_cast<size_t>(f.mh * f.mw), 1.0f);
  std::vector<uint8_t> informative;
  EXPECT_EQ(f.run(traj, logits, nullptr, &informative), (std::vector<uint8_t>{0, 0, 0, 1}));
  EXPECT_EQ(informative, (std::vector<uint8_t>{0, 0, 0, 0}));
}

struct Choice {
  int32_t index = -9, counts[2] = {-9, -9}, all_dropped = -9, status[3] = {-9, -9, -9};
  float score = -9, traj[24] = {};
  std::vector<int32_t> topk;
};

constexpr int32_t kMetrics = 3;

// rank[i] and keep[i] per candidate; the trajectories count up from 0; sub-scores are 0.5 unless
// `scores` gives them; every candidate is informative unless `informative` says otherwise.
Choice choose(const std::vector<float>& rank, const std::vector<uint8_t>& keep, int32_t k,
              std::vector<float> traj = {}, std::vector<float> scores = {},
              std::vector<uint8_t> informative = {}) {
  const int64_t V = static_cast<int64_t>(rank.size());
  if (traj.empty()) {
    traj.resize(static_cast<size_t>(V * 24));
    for (size_t i = 0; i < traj.size(); ++i) traj[i] = static_cast<float>(i);
  }
  if (scores.empty()) scores.assign(static_cast<size_t>(V * kMetrics), 0.5f);
  if (informative.empty()) informative.assign(static_cast<size_t>(V), 1);
  Choice c;
  c.topk.assign(static_cast<size_t>(k), -9);
  ChooseCandidateArgs a;
  a.candidates = V;
  a.poses = 8;
  a.metrics = kMetrics;
  a.rank = rank.data();
  a.keep = keep.data();
  a.traj = traj.data();
  a.scores = scores.data();
  a.informative = informative.data();
  a.topk = k;
  a.index = &c.index;
  a.trajectory = c.traj;
  a.score = &c.score;
  a.counts = c.counts;
  a.all_dropped = &c.all_dropped;
  a.topk_index = c.topk.data();
  a.status = c.status;
  std::vector<uint8_t> scratch(static_cast<size_t>(V), 7);
  a.eligible = scratch.data();
  for (int ith = 0; ith < 2; ++ith) choose_candidate_scalar(a, {ith, 2});
  return c;
}

TEST(ChooseCandidate, BestKeptCandidateLowestIndexOnTies) {
  const std::vector<float> rank = {1.0f, 5.0f, 3.0f, 5.0f, 9.0f, 5.0f};
  const std::vector<uint8_t> keep = {1, 1, 1, 1, 0, 1};
  const Choice c = choose(rank, keep, 4);
  EXPECT_EQ(c.index, 1);
  EXPECT_EQ(c.score, 5.0f);
  EXPECT_EQ(c.traj[0], 24.0f);
  EXPECT_EQ(c.traj[23], 47.0f);
  EXPECT_EQ(c.counts[0], 5);
  EXPECT_EQ(c.counts[1], 1);
  EXPECT_EQ(c.all_dropped, 0);
  EXPECT_EQ(c.topk, (std::vector<int32_t>{1, 3, 5, 2}));
  EXPECT_EQ(c.status[0], static_cast<int32_t>(ChoiceStatus::ok));
  EXPECT_EQ(c.status[1], 6);
  EXPECT_EQ(c.status[2], 6);
}

TEST(ChooseCandidate, WhenEveryCandidateIsDroppedNoneIs) {
  const std::vector<float> rank = {1.0f, 5.0f, 7.0f};
  const Choice c = choose(rank, {0, 0, 0}, 5);
  EXPECT_EQ(c.index, 2);
  EXPECT_EQ(c.all_dropped, 1);
  EXPECT_EQ(c.counts[0], 0);
  EXPECT_EQ(c.counts[1], 3);
  EXPECT_EQ(c.topk, (std::vector<int32_t>{2, 1, 0, -1, -1}));
}

TEST(ChooseCandidate, NonFiniteCandidatesAreNeverKeptOrChosen) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  // Candidate 0: NaN rank; 1: the best rank but a NaN waypoint; 2: an inf sub-score; 3: -inf
  // rank; 4: finite and lowest; 5: finite.
  const std::vector<float> rank = {nan, 9.0f, 8.0f, -inf, 1.0f, 2.0f};
  std::vector<float> traj(6 * 24, 1.0f);
  traj[24 + 5] = nan;
  std::vector<float> scores(6 * kMetrics, 0.5f);
  scores[2 * kMetrics + 1] = inf;
  const Choice c = choose(rank, {1, 1, 1, 1, 1, 1}, 6, traj, scores);
  EXPECT_EQ(c.index, 5);
  EXPECT_EQ(c.score, 2.0f);
  EXPECT_EQ(c.topk, (std::vector<int32_t>{5, 4, -1, -1, -1, -1}));
  EXPECT_EQ(c.counts[0], 2);  // valid and kept
  EXPECT_EQ(c.counts[1], 0);  // valid and dropped
  EXPECT_EQ(c.status[0], static_cast<int32_t>(ChoiceStatus::ok));
  EXPECT_EQ(c.status[1], 2);
}

TEST(ChooseCandidate, AllDroppedConsidersOnlyTheValidCandidates) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const Choice c = choose({nan, 3.0f, 2.0f}, {0, 0, 0}, 3);
  EXPECT_EQ(c.all_dropped, 1);
  EXPECT_EQ(c.index, 1);
  EXPECT_EQ(c.topk, (std::vector<int32_t>{1, 2, -1}));
  EXPECT_EQ(c.counts[1], 2);
}

TEST(ChooseCandidate, NoValidCandidateGivesNoChoiceAndAFailedStatus) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::vector<float> traj(2 * 24, nan);
  const Choice c = choose({1.0f, 2.0f}, {1, 1}, 2, traj);
  EXPECT_EQ(c.index, -1);
  EXPECT_TRUE(std::isnan(c.score));
  for (float v : c.traj) EXPECT_TRUE(std::isnan(v));
  EXPECT_EQ(c.topk, (std::vector<int32_t>{-1, -1}));
  EXPECT_EQ(c.all_dropped, 0);
  EXPECT_EQ(c.counts[0], 0);
  EXPECT_EQ(c.counts[1], 0);
  EXPECT_EQ(c.status[0], static_cast<int32_t>(ChoiceStatus::no_valid_candidate));
  EXPECT_EQ(c.status[1], 0);
}

TEST(ChooseCandidate, CountsTheCandidatesTheFilterCouldJudge) {
  const Choice c = choose({1.0f, 2.0f, 3.0f}, {1, 1, 1}, 1, {}, {}, {0, 1, 0});
  EXPECT_EQ(c.status[2], 1);
  EXPECT_EQ(choose({1.0f, 2.0f}, {1, 1}, 1, {}, {}, {0, 0}).status[2], 0);
}

}  // namespace
}  // namespace dvr
