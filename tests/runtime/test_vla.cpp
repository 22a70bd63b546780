// The VLA branch in the runtime, on the tiny combined model the Python tools export (path in
// DVR_VLA_MODEL, written by a ctest fixture): every output of the every-cycle plan is the same
// bytes at every ISA level and thread count; a cycle allocates nothing, in either mode; the plans
// of the asynchronous mode compute what the combined plan computes; a vocabulary entry scored as a
// VLA trajectory gets the E2E branch's scores for it; a shorter command prompt gives the bits of an
// unpadded sequence; the arbiter's fallbacks; the staleness limit and the ego-motion transform.
#include <gtest/gtest.h>

#include <limits>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "kernels/arbiter/arbiter.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "runtime/model_gen.h"
#include "runtime/planner.h"
#include "runtime/session.h"
#include "tests/support/alloc_counter.h"

namespace dvr {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kStraight = 1;

const char* model_path() { return std::getenv("DVR_VLA_MODEL"); }

#define REQUIRE_MODEL()                                                          \
  if (!model_path()) GTEST_SKIP() << "DVR_VLA_MODEL not set (run through ctest)"

// Seeded camera images and an ego status whose current command is `command`; "vla." inputs (the
// asynchronous mode's trajectory) are left to the planner.
// The values depend on the input's name, not on the plan's order of inputs.
void bind_inputs(Session& s, uint64_t seed, int command) {
  for (const std::string& name : s.input_names()) {
    SplitMix64 rng(fnv1a64(name.data(), name.size(), seed));
    TensorRef r = s.input(name);
    if (name.rfind("image.", 0) == 0) {
      uint8_t* p = static_cast<uint8_t*>(r.data);
      for (uint64_t i = 0; i < r.nbytes(); ++i) p[i] = static_cast<uint8_t>(rng.next() >> 56);
    } else if (name == "ego_status") {
      float* e = r.f32();
      for (int64_t i = 0; i < r.numel(); ++i) e[i] = i % 8 < 4 ? 0.0f : rng.uniform(-1.0f, 8.0f);
      for (int f = 0; f < 4; ++f) e[8 * f + command] = 1.0f;
    }
  }
}

std::unique_ptr<Session> compiled(Branches branches, int threads, std::optional<Level> level = {},
                                  bool expose = false) {
  auto s = Session::load(model_path());
  SessionOptions o;
  o.threads = threads;
  o.level = level;
  o.branches = branches;
  o.expose_intermediates = expose;
  s->compile(o);
  return s;
}

std::vector<unsigned char> bytes_of(const TensorRef& t) {
  const unsigned char* p = static_cast<const unsigned char*>(t.data);
  return std::vector<unsigned char>(p, p + t.nbytes());
}

bool same_bytes(const TensorRef& a, const TensorRef& b) {
  return a.nbytes() == b.nbytes() && std::memcmp(a.data, b.data, a.nbytes()) == 0;
}

std::map<std::string, std::vector<unsigned char>> all_outputs(const Session& s) {
  std::map<std::string, std::vector<unsigned char>> out;
  for (const std::string& name : s.output_names()) out[name] = bytes_of(s.output(name));
  return out;
}

TEST(VlaExactness, EveryOutputIsIdenticalAtEveryLevelAndThreadCount) {
  REQUIRE_MODEL();
  auto ref = compiled(Branches::all, 1, Level::scalar, true);
  bind_inputs(*ref, 5, kStraight);
  ref->run();
  const auto expect = all_outputs(*ref);
  ASSERT_TRUE(expect.count("vla.trajectory") && expect.count("vla.scores") &&
              expect.count("arbiter.decision") && expect.count("choice.trajectory"));
  int compared = 0;
  for (int li = 0; li < kLevelCount; ++li) {
    const Level level = static_cast<Level>(li);
    if (!supports_level(host_cpu_features(), level)) continue;
    for (int threads : {1, 2, 3}) {
      auto s = compiled(Branches::all, threads, level, true);
      bind_inputs(*s, 5, kStraight);
      s->run();
      for (const auto& kv : expect) {
        const TensorRef got = s->output(kv.first);
        ASSERT_EQ(got.nbytes(), kv.second.size()) << kv.first;
        EXPECT_EQ(std::memcmp(got.data, kv.second.data(), kv.second.size()), 0)
            << kv.first << " differs at level " << level_name(level) << ", " << threads
            << " threads";
      }
      ++compared;
    }
  }
  EXPECT_GE(compared, 3);
}

TEST(VlaSession, RepeatedRunsAllocateNothing) {
  REQUIRE_MODEL();
  auto s = compiled(Branches::all, 2);
  bind_inputs(*s, 3, kStraight);
  s->run();
  test::start_counting_allocations();
  for (int i = 0; i < 10; ++i) s->run();
  EXPECT_EQ(test::stop_counting_allocations(), 0);
}

TEST(VlaPlan, ReportsTheKeysAndValuesUnderTheirOwnBudgetCategory) {
  REQUIRE_MODEL();
  auto s = compiled(Branches::vla, 1);
  const Plan& p = s->plan();
  const ModelFile& m = s->model();
  const int64_t layers = m.get_int("diffvla_pp.vla.llm.layers");
  const int64_t D = m.get_int("diffvla_pp.vla.llm.dim");
  const int64_t kv = 2 * m.get_int("diffvla_pp.vla.llm.kv_heads") * D /
                     m.get_int("diffvla_pp.vla.llm.heads");
  const int64_t L = p.graph().tensor(p.graph().find_tensor("vla.sequence")).shape[0];
  EXPECT_EQ(p.category_bytes("kv"), static_cast<uint64_t>(layers * L * kv * 4));
  // One layer's keys and values are alive at a time (each layer's attention reads its own).
  EXPECT_EQ(p.category_peak_bytes("kv"), static_cast<uint64_t>(L * kv * 4));
  EXPECT_EQ(p.category_peak_bytes("no such category"), 0u);
}

// The arbiter of the every-cycle plan against the scores it compares.
TEST(VlaArbiter, ReturnsTheVlaTrajectoryOnlyWhenItScoresHigher) {
  REQUIRE_MODEL();
  auto s = compiled(Branches::all, 2);
  bind_inputs(*s, 8, kStraight);
  s->run();
  const float vla = *s->output("vla.rank_score").f32();
  const float e2e = *s->output("choice.score").f32();
  const int32_t* d = static_cast<const int32_t*>(s->output("arbiter.decision").data);
  EXPECT_EQ(d[0], vla > e2e ? 1 : 0);
  EXPECT_EQ(d[1], static_cast<int32_t>(vla > e2e    ? ArbiterReason::vla_scores_higher
                                       : vla < e2e  ? ArbiterReason::e2e_scores_higher
                                                    : ArbiterReason::tie));
  EXPECT_TRUE(same_bytes(s->output("arbiter.trajectory"),
                         s->output(vla > e2e ? "vla.trajectory" : "choice.trajectory")));
  EXPECT_EQ(*s->output("arbiter.score").f32(), vla > e2e ? vla : e2e);
}

// A vocabulary entry put through the VLA scoring path gets the features and scores the E2E branch
// gives it: the same arithmetic (the ego half of fuse.fc1, the BEV taps, the agents' keys and
// values) on a different route.
TEST(VlaScoring, AVocabularyEntryIsScoredAsTheE2EBranchScoresIt) {
  REQUIRE_MODEL();
  auto s = compiled(Branches::e2e_scoring, 2);
  bind_inputs(*s, 4, kStraight);
  const TensorInfo& vocab = s->model().tensor("e2e.plan.vocabulary");
  const int64_t V = vocab.shape[0];
  const float* v = static_cast<const float*>(vocab.data);
  *static_cast<int32_t*>(s->input("vla.available").data) = 1;
  for (int64_t i : {int64_t{0}, int64_t{7}, V - 1}) {
    std::memcpy(s->input("vla.trajectory").data, v + i * 24, 24 * sizeof(float));
    s->run();
    const TensorRef f = s->output("plan_features"), sc = s->output("scores");
    const int64_t d = f.desc->shape[1], M = sc.desc->shape[1];
    EXPECT_EQ(std::memcmp(s->output("vla.plan_features").data, f.f32() + i * d, d * 4), 0) << i;
    EXPECT_EQ(std::memcmp(s->output("vla.scores").data, sc.f32() + i * M, M * 4), 0) << i;
    EXPECT_EQ(*s->output("vla.rank_score").f32(), s->output("rank_score").f32()[i]) << i;
  }
}

// The asynchronous mode's two plans, given the same inputs, compute the combined plan's bits.
TEST(VlaPlans, TheTwoRatePlansComputeWhatTheCombinedPlanComputes) {
  REQUIRE_MODEL();
  auto all = compiled(Branches::all, 2);
  bind_inputs(*all, 6, kStraight);
  all->run();
  auto vla = compiled(Branches::vla, 1);
  bind_inputs(*vla, 6, kStraight);
  vla->run();
  EXPECT_TRUE(same_bytes(vla->output("vla.trajectory"), all->output("vla.trajectory")));
  EXPECT_TRUE(same_bytes(vla->output("vla.action_hidden"), all->output("vla.action_hidden")));
  auto cycle = compiled(Branches::e2e_scoring, 1);
  bind_inputs(*cycle, 6, kStraight);
  std::memcpy(cycle->input("vla.trajectory").data, vla->output("vla.trajectory").data,
              24 * sizeof(float));
  *static_cast<int32_t*>(cycle->input("vla.available").data) = 1;
  cycle->run();
  for (const char* name : {"vla.scores", "vla.rank_score", "vla.plan_features", "arbiter.decision",
                           "arbiter.trajectory", "choice.trajectory", "scores"})
    EXPECT_TRUE(same_bytes(cycle->output(name), all->output(name))) << name;
}

TEST(VlaArbiter, AnUnavailableTrajectoryLeavesTheE2EChoice) {
  REQUIRE_MODEL();
  auto s = compiled(Branches::e2e_scoring, 2);
  bind_inputs(*s, 9, kStraight);
  // A trajectory that would score (it is a vocabulary entry), marked unavailable.
  std::memcpy(s->input("vla.trajectory").data, s->model().tensor("e2e.plan.vocabulary").data,
              24 * sizeof(float));
  *static_cast<int32_t*>(s->input("vla.available").data) = 0;
  s->run();
  const int32_t* d = static_cast<const int32_t*>(s->output("arbiter.decision").data);
  EXPECT_EQ(d[0], 0);
  EXPECT_EQ(d[1], static_cast<int32_t>(ArbiterReason::vla_unavailable));
  EXPECT_TRUE(same_bytes(s->output("arbiter.trajectory"), s->output("choice.trajectory")));
  EXPECT_EQ(*s->output("arbiter.score").f32(), *s->output("choice.score").f32());
}

TEST(VlaSequence, TheCommandIsTheCurrentFramesFirstActiveOne) {
  REQUIRE_MODEL();
  auto s = compiled(Branches::vla, 1);
  bind_inputs(*s, 2, kStraight);
  float* ego = s->input("ego_status").f32();
  struct Case {
    float one_hot[4];
    int32_t command;
  };
  for (const Case& c : {Case{{1, 0, 0, 0}, 0}, Case{{0, 0, 1, 0}, 2}, Case{{0, 0, 0, 0}, 3},
                        Case{{0, 0.7f, 0.9f, 0}, 1}, Case{{0.5f, 0, 0, 0}, 3}}) {
    std::memcpy(ego, c.one_hot, sizeof c.one_hot);
    s->run();
    EXPECT_EQ(*static_cast<const int32_t*>(s->output("vla.command").data), c.command);
  }
}

// A copy of the model file with the prompt ids of one command replaced.
std::string with_command_ids(const std::string& command, const std::vector<int64_t>& ids) {
  auto m = ModelFile::open(model_path());
  ModelWriter w;
  using K = MetaValue::Kind;
  for (const auto& kv : m->metadata()) {
    const std::string& k = kv.first;
    const MetaValue& v = kv.second;
    if (k.rfind("dvr.", 0) == 0 || k == "general.architecture" || k == "general.alignment") continue;
    if (k == "diffvla_pp.vla.prompt.command_ids." + command) {
      w.set_i64_array(k, ids);
    } else if (v.kind == K::string) {
      w.set_string(k, v.s);
    } else if (v.kind == K::f32) {
      w.set_f32(k, static_cast<float>(v.f));
    } else if (v.kind == K::f64) {
      w.set_f64(k, v.f);
    } else if (v.kind == K::boolean) {
      w.set_bool(k, v.i != 0);
    } else if (v.kind == K::array && v.elem == K::string) {
      w.set_string_array(k, v.strings);
    } else if (v.kind == K::array && (v.elem == K::f32 || v.elem == K::f64)) {
      w.set_f32_array(k, std::vector<float>(v.floats.begin(), v.floats.end()));
    } else if (v.kind == K::array) {
      w.set_i64_array(k, v.ints);
    } else {
      w.set_i64(k, v.i);
    }
  }
  for (const TensorInfo& t : m->tensors())
    w.add_tensor(t.name, t.dtype, t.shape, t.data, t.nbytes, t.layout);
  const std::string path = ::testing::TempDir() + "/vla_prompt_" + std::to_string(::getpid()) +
                           "_" + command + ".dvr";
  w.write(path);
  return path;
}

// With "left" one id longer than the others the plan holds one more row; under "straight" that row
// is padding after the action queries, and the result is the bits of the original file's
// unpadded sequence.
TEST(VlaSequence, AShorterCommandPromptGivesTheUnpaddedSequencesBits) {
  REQUIRE_MODEL();
  auto original = compiled(Branches::vla, 2, {}, true);
  std::vector<int64_t> left = original->model().get_int_array("diffvla_pp.vla.prompt.command_ids.left");
  left.push_back(left.front());
  const std::string path = with_command_ids("left", left);
  auto longer = Session::load(path);
  SessionOptions o;
  o.threads = 2;
  o.branches = Branches::vla;
  o.expose_intermediates = true;
  longer->compile(o);
  std::remove(path.c_str());
  EXPECT_EQ(longer->output("vla.llm_input").desc->shape[0],
            original->output("vla.llm_input").desc->shape[0] + 1);
  bind_inputs(*original, 12, kStraight);
  bind_inputs(*longer, 12, kStraight);
  original->run();
  longer->run();
  EXPECT_TRUE(same_bytes(longer->output("vla.action_hidden"), original->output("vla.action_hidden")));
  EXPECT_TRUE(same_bytes(longer->output("vla.trajectory"), original->output("vla.trajectory")));
  // Under "left" the longer prompt fills every row, and the action queries see it.
  bind_inputs(*longer, 12, 0);
  longer->run();
  EXPECT_EQ(*static_cast<const int32_t*>(longer->output("vla.command").data), 0);
  EXPECT_FALSE(same_bytes(longer->output("vla.action_hidden"), original->output("vla.action_hidden")));
}

// SE(2) re-expression, hand-computed.
TEST(EgoMotion, ReexpressionMatchesHandComputedCases) {
  // The ego drove 10 m forward and turned left by 90 degrees: a point 20 m ahead is now 10 m to
  // the right, (10, 5) is 5 m ahead, headings turn by -90 degrees.
  const float traj[6] = {20, 0, 0, 10, 5, 0.5f};
  float out[6];
  reexpress_trajectory(traj, 2, {0, 0, 0}, {10, 0, kPi / 2}, out);
  const float expect[6] = {0, -10, static_cast<float>(-kPi / 2), 5, 0,
                           static_cast<float>(0.5 - kPi / 2)};
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(out[i], expect[i], 2e-6) << i;
  // From (2, 1) heading north to (2, 3) heading west: 1 m ahead of the first pose is the odometry
  // point (2, 2), 1 m to the left of the second: R(-pi) (0, -1) = (0, 1).
  const float p[3] = {1, 0, 0};
  reexpress_trajectory(p, 1, {2, 1, kPi / 2}, {2, 3, kPi}, out);
  EXPECT_NEAR(out[0], 0, 2e-6);
  EXPECT_NEAR(out[1], 1, 2e-6);
  EXPECT_NEAR(out[2], -kPi / 2, 2e-6);
  const EgoPose m = ego_motion({2, 1, kPi / 2}, {2, 3, kPi});
  EXPECT_NEAR(m.x, 2, 1e-12);
  EXPECT_NEAR(m.y, 0, 1e-12);
  EXPECT_NEAR(m.yaw, kPi / 2, 1e-12);
}

TEST(EgoMotion, HeadingsWrapIntoTheHalfOpenIntervalAndNoMotionChangesNothing) {
  const float h[3] = {0, 0, 3.0f};
  float out[6];
  reexpress_trajectory(h, 1, {0, 0, 0}, {0, 0, -3.0}, out);
  EXPECT_NEAR(out[2], 6.0 - 2 * kPi, 2e-6);
  const float traj[6] = {12.5f, -3.25f, -2.75f, 0.1f, 7.0f, 3.1f};
  reexpress_trajectory(traj, 2, {4, -2, 1.25}, {4, -2, 1.25}, out);
  EXPECT_EQ(std::memcmp(out, traj, sizeof traj), 0);
}

PlannerOptions async_options(int every, double staleness_ms) {
  PlannerOptions o;
  o.session.threads = 2;
  o.vla = VlaRate::asynchronous;
  o.vla_every = every;
  o.vla_threads = 1;
  o.staleness_ms = staleness_ms;
  return o;
}

TEST(Planner, AsynchronousResultsAreUsedUpToTheStalenessLimit) {
  REQUIRE_MODEL();
  auto p = Planner::create(model_path(), async_options(1000, 500));
  ASSERT_EQ(p->vla_rate(), VlaRate::asynchronous);
  bind_inputs(p->cycle(), 1, kStraight);
  auto reason = [&] {
    return static_cast<const int32_t*>(p->cycle().output("arbiter.decision").data)[1];
  };
  p->run_cycle({0, {}});  // starts pass 0; no result yet
  EXPECT_FALSE(p->last_vla_usage().available);
  EXPECT_EQ(reason(), static_cast<int32_t>(ArbiterReason::vla_unavailable));
  p->wait_vla_idle();
  p->run_cycle({500, {}});  // exactly at the limit: used
  EXPECT_TRUE(p->last_vla_usage().available);
  EXPECT_EQ(p->last_vla_usage().pass, 0);
  EXPECT_EQ(p->last_vla_usage().input_cycle, 0);
  EXPECT_EQ(p->last_vla_usage().age_ms, 500);
  EXPECT_NE(reason(), static_cast<int32_t>(ArbiterReason::vla_unavailable));
  p->run_cycle({500.5, {}});  // past it: ignored
  EXPECT_FALSE(p->last_vla_usage().available);
  EXPECT_TRUE(p->last_vla_usage().stale);
  EXPECT_EQ(reason(), static_cast<int32_t>(ArbiterReason::vla_unavailable));
  EXPECT_TRUE(same_bytes(p->cycle().output("arbiter.trajectory"),
                         p->cycle().output("choice.trajectory")));
  const PlanningResult r = p->read_result();
  EXPECT_TRUE(r.vla.stale);
  EXPECT_EQ(r.source, "e2e");
}

TEST(Planner, TheVlaTrajectoryIsReexpressedAtTheCurrentPose) {
  REQUIRE_MODEL();
  auto p = Planner::create(model_path(), async_options(1000, 1e9));
  bind_inputs(p->cycle(), 7, kStraight);
  const EgoPose at_input{3, -1, 0.2}, now{5, 0.5, 0.35};
  p->run_cycle({0, at_input});
  p->wait_vla_idle();
  p->run_cycle({100, now});
  ASSERT_TRUE(p->last_vla_usage().available);
  float expect[24];
  reexpress_trajectory(p->vla_plan()->output("vla.trajectory").f32(), 8, at_input, now, expect);
  const PlanningResult r = p->read_result();
  ASSERT_EQ(r.vla.trajectory.size(), 8u);
  EXPECT_EQ(std::memcmp(r.vla.trajectory.data(), expect, sizeof expect), 0);
  const EgoPose m = ego_motion(at_input, now);
  EXPECT_EQ(r.vla.motion[0], m.x);
  EXPECT_EQ(r.vla.motion[2], m.yaw);
  // With no motion the cycle scores the VLA plan's own bits: the combined plan's scores.
  auto q = Planner::create(model_path(), async_options(1000, 1e9));
  bind_inputs(q->cycle(), 7, kStraight);
  q->run_cycle({0, at_input});
  q->wait_vla_idle();
  q->run_cycle({100, at_input});
  auto all = compiled(Branches::all, 2);
  bind_inputs(*all, 7, kStraight);
  all->run();
  for (const char* name : {"vla.scores", "vla.rank_score", "arbiter.decision", "arbiter.trajectory"})
    EXPECT_TRUE(same_bytes(q->cycle().output(name), all->output(name))) << name;
}

TEST(Planner, AsynchronousCyclesAllocateNothing) {
  REQUIRE_MODEL();
  auto p = Planner::create(model_path(), async_options(2, 1e9));
  bind_inputs(p->cycle(), 3, kStraight);
  for (int c = 0; c < 4; ++c) {  // both threads' parallel regions exist after these
    p->run_cycle({10.0 * c, {}});
    p->wait_vla_idle();
  }
  test::start_counting_allocations();
  for (int c = 4; c < 40; ++c) p->run_cycle({10.0 * c, {0.1 * c, 0, 0.01 * c}});
  p->wait_vla_idle();
  EXPECT_EQ(test::stop_counting_allocations(), 0);
}

TEST(Planner, ABudgetCoversBothArenas) {
  REQUIRE_MODEL();
  auto p = Planner::create(model_path(), async_options(2, 1000));
  const uint64_t need = p->cycle().plan().budget_need() + p->vla_plan()->plan().budget_need();
  PlannerOptions o = async_options(2, 1000);
  o.session.budget_bytes = need - 1;
  try {
    Planner::create(model_path(), o);
    FAIL() << "expected the budget to be refused";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("asynchronous"), std::string::npos) << e.what();
  }
  o.session.budget_bytes = need;
  EXPECT_NO_THROW(Planner::create(model_path(), o));
}

TEST(Planner, WithoutTheVlaTheE2EPlanRunsAlone) {
  REQUIRE_MODEL();
  PlannerOptions o;
  o.session.threads = 1;
  o.vla = VlaRate::off;
  auto p = Planner::create(model_path(), o);
  EXPECT_EQ(p->cycle().plan().graph().find_tensor("vla.trajectory"), -1);
  bind_inputs(p->cycle(), 1, kStraight);
  p->run_cycle({});
  const PlanningResult r = p->read_result();
  EXPECT_EQ(r.source, "e2e");
  EXPECT_FALSE(r.vla.scored);
}

TEST(Planner, ACycleWithANonFiniteOrImplausibleEgoStatusFailsWithoutRunning) {
  REQUIRE_MODEL();
  for (VlaRate rate : {VlaRate::every_cycle, VlaRate::asynchronous, VlaRate::off}) {
    PlannerOptions o = rate == VlaRate::asynchronous ? async_options(1000, 500) : PlannerOptions{};
    o.session.threads = 2;
    o.vla = rate;
    auto p = Planner::create(model_path(), o);
    bind_inputs(p->cycle(), 1, kStraight);
    float* ego = p->cycle().input("ego_status").f32();
    for (const auto& bad : {std::make_pair(13, std::numeric_limits<float>::infinity()),
                            std::make_pair(4, std::numeric_limits<float>::quiet_NaN()),
                            std::make_pair(30, 1e3f),   // t-3 ax far past 50 m/s^2
                            std::make_pair(0, 1.0f)}) {  // two commands at t
      const float keep = ego[bad.first];
      ego[bad.first] = bad.second;
      p->run_cycle({0, {}});
      const PlanningResult r = p->read_result();
      EXPECT_EQ(r.status, CycleStatus::invalid_input) << vla_rate_name(rate) << " " << bad.first;
      EXPECT_NE(r.status_reason.find("ego_status"), std::string::npos) << r.status_reason;
      EXPECT_TRUE(r.trajectory.empty());
      EXPECT_EQ(r.chosen_index, -1);
      EXPECT_EQ(r.source, "none");
      EXPECT_FALSE(p->last_vla_usage().pass_running) << "a VLA pass started from refused inputs";
      ego[bad.first] = keep;
    }
    p->run_cycle({0, {}});
    const PlanningResult r = p->read_result();
    EXPECT_TRUE(r.ok()) << r.status_reason;
    EXPECT_EQ(r.trajectory.size(), 8u);
    p->wait_vla_idle();
  }
}

}  // namespace
}  // namespace dvr
