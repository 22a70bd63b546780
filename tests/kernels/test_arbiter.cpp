// The arbiter (kernels/arbiter/arbiter.h): it compares the two branches' scores, and fails closed:
// a non-finite VLA trajectory is never offered, a non-finite E2E choice gives no trajectory at all.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "kernels/arbiter/arbiter.h"

namespace dvr {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

struct Decision {
  int32_t source = -9;
  ArbiterReason reason = ArbiterReason::tie;
  std::vector<float> trajectory;
  float score = -9;
};

Decision arbitrate(std::vector<float> e2e_traj, float e2e, std::vector<float> vla_traj, float vla,
                   int32_t available = 1) {
  Decision d;
  d.trajectory.assign(24, -9.0f);
  int32_t decision[2] = {-9, -9};
  ArbiterArgs a;
  a.poses = 8;
  a.e2e_trajectory = e2e_traj.data();
  a.e2e_score = &e2e;
  a.vla_trajectory = vla_traj.data();
  a.vla_score = &vla;
  a.vla_available = &available;
  a.decision = decision;
  a.trajectory = d.trajectory.data();
  a.score = &d.score;
  for (int ith = 0; ith < 2; ++ith) arbiter_scalar(a, {ith, 2});
  d.source = decision[0];
  d.reason = static_cast<ArbiterReason>(decision[1]);
  return d;
}

const std::vector<float> kE2E(24, 1.0f), kVLA(24, 2.0f);

TEST(Arbiter, TheHigherScoreWinsAndTiesGoToE2E) {
  Decision d = arbitrate(kE2E, 0.5f, kVLA, 0.7f);
  EXPECT_EQ(d.source, 1);
  EXPECT_EQ(d.reason, ArbiterReason::vla_scores_higher);
  EXPECT_EQ(d.trajectory, kVLA);
  EXPECT_EQ(d.score, 0.7f);
  d = arbitrate(kE2E, 0.7f, kVLA, 0.5f);
  EXPECT_EQ(d.source, 0);
  EXPECT_EQ(d.reason, ArbiterReason::e2e_scores_higher);
  EXPECT_EQ(d.trajectory, kE2E);
  d = arbitrate(kE2E, 0.5f, kVLA, 0.5f);
  EXPECT_EQ(d.source, 0);
  EXPECT_EQ(d.reason, ArbiterReason::tie);
}

TEST(Arbiter, AnUnavailableVlaTrajectoryLeavesTheE2EChoice) {
  const Decision d = arbitrate(kE2E, 0.5f, kVLA, 0.9f, 0);
  EXPECT_EQ(d.source, 0);
  EXPECT_EQ(d.reason, ArbiterReason::vla_unavailable);
  EXPECT_EQ(d.trajectory, kE2E);
  EXPECT_EQ(d.score, 0.5f);
}

TEST(Arbiter, ANonFiniteVlaTrajectoryOrScoreIsNeverOffered) {
  for (int where = 0; where < 4; ++where) {
    std::vector<float> vla = kVLA;
    float score = 0.9f;
    if (where == 0) vla[0] = kNaN;
    if (where == 1) vla[23] = kInf;
    if (where == 2) score = kNaN;
    if (where == 3) score = kInf;  // would win any comparison
    const Decision d = arbitrate(kE2E, 0.5f, vla, score);
    EXPECT_EQ(d.source, 0) << where;
    EXPECT_EQ(d.reason, ArbiterReason::vla_not_finite) << where;
    EXPECT_EQ(d.trajectory, kE2E) << where;
    EXPECT_EQ(d.score, 0.5f) << where;
  }
}

TEST(Arbiter, ANonFiniteE2EChoiceGivesNoTrajectoryWhateverTheVlaOffers) {
  std::vector<float> e2e = kE2E;
  e2e[4] = kNaN;
  for (const auto& c : {std::make_pair(e2e, 0.5f), std::make_pair(kE2E, kNaN)}) {
    const Decision d = arbitrate(c.first, c.second, kVLA, 0.9f);
    EXPECT_EQ(d.source, -1);
    EXPECT_EQ(d.reason, ArbiterReason::e2e_failed);
    for (float v : d.trajectory) EXPECT_TRUE(std::isnan(v));
    EXPECT_TRUE(std::isnan(d.score));
  }
}

}  // namespace
}  // namespace dvr
