// Order statistics and per-cycle samples of runtime/latency.h.
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "kernels/core/error.h"
#include "runtime/latency.h"

namespace dvr {
namespace {

TEST(Latency, NearestRankOnOneToTen) {
  std::vector<double> v(10);
  std::iota(v.begin(), v.end(), 1.0);  // 1 .. 10
  std::reverse(v.begin(), v.end());
  const Distribution d = distribution(v);
  EXPECT_EQ(d.samples, 10);
  EXPECT_EQ(d.min, 1.0);
  EXPECT_EQ(d.median, 5.0);  // ceil(0.5 * 10) = 5th smallest: the lower middle value
  EXPECT_EQ(d.p90, 9.0);     // ceil(0.9 * 10) = 9th
  EXPECT_EQ(d.p99, 10.0);    // ceil(9.9) = 10th
  EXPECT_EQ(d.p999, 10.0);
  EXPECT_EQ(d.max, 10.0);
}

TEST(Latency, NearestRankOnAThousandShuffled) {
  std::vector<double> v(1000);
  std::iota(v.begin(), v.end(), 1.0);  // 1 .. 1000
  std::mt19937 rng(7);
  std::shuffle(v.begin(), v.end(), rng);
  const Distribution d = distribution(v);
  EXPECT_EQ(d.median, 500.0);
  EXPECT_EQ(d.p90, 900.0);
  EXPECT_EQ(d.p99, 990.0);
  EXPECT_EQ(d.p999, 999.0);
  EXPECT_EQ(d.max, 1000.0);
}

TEST(Latency, OddCountMedianAndSingleSample) {
  EXPECT_EQ(distribution({3.0, 1.0, 2.0}).median, 2.0);
  const Distribution one = distribution({4.5});
  EXPECT_EQ(one.samples, 1);
  EXPECT_EQ(one.min, 4.5);
  EXPECT_EQ(one.p999, 4.5);
  EXPECT_EQ(distribution({}).samples, 0);
}

TEST(Latency, SamplesKeepEveryCycleAndStage) {
  LatencySamples l;
  l.add(2.0, {{"backbone", 1.5, 3}, {"scorer", 0.5, 1}});
  l.add(4.0, {{"backbone", 3.0, 3}, {"scorer", 1.0, 1}});
  l.add(3.0, {{"backbone", 2.0, 3}, {"scorer", 0.25, 1}});
  ASSERT_EQ(l.stages, (std::vector<std::string>{"backbone", "scorer"}));
  EXPECT_EQ(l.cycle().samples, 3);
  EXPECT_EQ(l.cycle().median, 3.0);
  EXPECT_EQ(l.stage(0).max, 3.0);
  EXPECT_EQ(l.stage(1).min, 0.25);
  EXPECT_EQ(l.csv(),
            "cycle,total_ms,backbone_ms,scorer_ms\n"
            "0,2.000000,1.500000,0.500000\n"
            "1,4.000000,3.000000,1.000000\n"
            "2,3.000000,2.000000,0.250000\n");
}

TEST(Latency, StagesMustNotChangeBetweenCycles) {
  LatencySamples l;
  l.add(1.0, {{"backbone", 1.0, 1}});
  EXPECT_THROW(l.add(1.0, {{"neck", 1.0, 1}}), Error);
  EXPECT_THROW(l.add(1.0, {{"backbone", 1.0, 1}, {"neck", 1.0, 1}}), Error);
  EXPECT_EQ(l.cycle().samples, 1);
}

TEST(Latency, AffinityListNamesTheUsableCpus) {
  const std::string a = affinity_list();
  ASSERT_FALSE(a.empty());
  EXPECT_NE(a, "unknown");
  EXPECT_EQ(a.find_first_not_of("0123456789,-"), std::string::npos) << a;
}

}  // namespace
}  // namespace dvr
