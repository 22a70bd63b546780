// The E2E branch graph end to end on a synthetic tiny model (random weights of the right names and
// shapes, runtime/model_gen.cpp): it builds, compiles and runs; every output is finite and the
// choice is consistent; the outputs are the same bytes at every ISA level and thread count; a run
// allocates nothing; the arena stays close to its lower bound; files inconsistent with their
// hyper-parameters and calibrations missing a camera are refused with a message naming the problem.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "graph/builders/builder.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "runtime/model_gen.h"
#include "runtime/session.h"
#include "tests/support/alloc_counter.h"

namespace dvr {
namespace {

// The synthetic tiny model, written once per process and removed at exit.
struct TinyModel {
  std::string path = ::testing::TempDir() + "/e2e_tiny_" + std::to_string(::getpid()) + ".dvr";
  TinyModel() { generate_model("e2e-tiny-synthetic", path, 11); }
  ~TinyModel() { std::remove(path.c_str()); }
};

const std::string& tiny_model() {
  static const TinyModel model;
  return model.path;
}

// Camera images: smooth gradients plus noise, so that resizing has something to interpolate; ego
// status: a straight-driving command at a few m/s.
void fill_inputs(Session& s, uint64_t seed) {
  SplitMix64 rng(seed);
  for (const std::string& name : s.input_names()) {
    TensorRef r = s.input(name);
    if (r.desc->dtype == DType::u8 && r.desc->shape.size() == 2) {
      std::memset(r.data, 1, r.nbytes());  // a supplied drivable-area mask: all drivable
    } else if (r.desc->dtype == DType::u8) {
      const int64_t h = r.desc->shape[0], w = r.desc->shape[1];
      uint8_t* p = static_cast<uint8_t*>(r.data);
      for (int64_t y = 0; y < h; ++y)
        for (int64_t x = 0; x < w; ++x)
          for (int c = 0; c < 3; ++c) {
            const int64_t v =
                (x * 255 / w + y * 255 / h * (c + 1) + static_cast<int64_t>(rng.next() % 48)) % 256;
            p[(y * w + x) * 3 + c] = static_cast<uint8_t>(v);
          }
    } else {
      float* p = r.f32();
      for (int64_t i = 0; i < r.numel(); ++i) p[i] = rng.uniform(-1.0f, 1.0f);
      if (name == "ego_status")
        for (int f = 0; f < 4; ++f) {
          for (int k = 0; k < 4; ++k) p[8 * f + k] = k == 1 ? 1.0f : 0.0f;
          p[8 * f + 4] = 5.0f + 0.1f * static_cast<float>(f);
        }
    }
  }
}

std::map<std::string, std::vector<unsigned char>> outputs_of(const Session& s) {
  std::map<std::string, std::vector<unsigned char>> out;
  for (const std::string& name : s.output_names()) {
    const TensorRef r = s.output(name);
    const unsigned char* p = static_cast<const unsigned char*>(r.data);
    out[name] = std::vector<unsigned char>(p, p + r.nbytes());
  }
  return out;
}

std::unique_ptr<Session> compiled(const std::string& path, std::optional<Level> level,
                                  int threads) {
  auto s = Session::load(path);
  SessionOptions o;
  o.level = level;
  o.threads = threads;
  s->compile(o);
  return s;
}

TEST(E2E, TinyGraphRunsWithFiniteOutputsAndAConsistentChoice) {
  auto s = compiled(tiny_model(), std::nullopt, 2);
  for (const char* name :
       {"bev", "agent_boxes", "agent_logits", "seg_logits", "plan_features", "traj_pred", "scores",
        "rank_score", "drivable_logits", "choice.index", "choice.trajectory", "choice.score",
        "choice.topk", "filter.counts", "filter.all_dropped"})
    EXPECT_NO_THROW(s->output(name)) << name;
  EXPECT_EQ(s->output("bev").desc->shape, (std::vector<int64_t>{16, 16, 32}));
  EXPECT_EQ(s->output("traj_pred").desc->shape, (std::vector<int64_t>{32, 8, 3}));
  EXPECT_EQ(s->output("scores").desc->shape, (std::vector<int64_t>{32, 8}));
  EXPECT_EQ(s->output("seg_logits").desc->shape, (std::vector<int64_t>{16, 16, 7}));
  EXPECT_EQ(s->output("drivable_logits").desc->shape, (std::vector<int64_t>{32, 64}));
  EXPECT_EQ(s->input("image.CAM_F0").desc->shape, (std::vector<int64_t>{128, 256, 3}));
  fill_inputs(*s, 1);
  s->run();
  for (const std::string& name : s->output_names()) {
    const TensorRef r = s->output(name);
    if (r.desc->dtype != DType::f32) continue;
    for (int64_t i = 0; i < r.numel(); ++i)
      ASSERT_TRUE(std::isfinite(r.f32()[i])) << name << "[" << i << "]";
  }
  const int64_t V = 32;
  const int32_t index = *static_cast<const int32_t*>(s->output("choice.index").data);
  const int32_t* counts = static_cast<const int32_t*>(s->output("filter.counts").data);
  const int32_t all_dropped = *static_cast<const int32_t*>(s->output("filter.all_dropped").data);
  const int32_t* topk = static_cast<const int32_t*>(s->output("choice.topk").data);
  ASSERT_GE(index, 0);
  ASSERT_LT(index, V);
  EXPECT_EQ(counts[0] + counts[1], V);
  EXPECT_EQ(all_dropped, counts[0] == 0 ? 1 : 0);
  EXPECT_EQ(topk[0], index);
  const float* rank = s->output("rank_score").f32();
  EXPECT_EQ(*s->output("choice.score").f32(), rank[index]);
  EXPECT_EQ(std::memcmp(s->output("choice.trajectory").data,
                        s->output("traj_pred").f32() + index * 24, 24 * 4),
            0);
  for (int k = 1; k < 8; ++k) {
    if (topk[k] < 0) break;
    EXPECT_LE(rank[topk[k]], rank[topk[k - 1]]);
  }
  // Scores lie in their ranges: NC, DAC, DDC, TLC expectations and probabilities in [0, 1].
  const float* scores = s->output("scores").f32();
  for (int64_t i = 0; i < V; ++i)
    for (int m : {0, 1, 2, 3, 5, 6, 7}) {
      EXPECT_GE(scores[i * 8 + m], 0.0f);
      EXPECT_LE(scores[i * 8 + m], 1.0f);
    }
  std::printf("tiny E2E: %zu nodes, %.4f GFLOP; choice %d, kept %d of %lld, all dropped %d\n",
              s->plan().nodes().size(), s->plan().total_flops() / 1e9, index, counts[0],
              static_cast<long long>(V), all_dropped);
}

TEST(E2E, OutputsAreIdenticalAtEveryLevelAndThreadCount) {
  auto ref = compiled(tiny_model(), Level::scalar, 1);
  fill_inputs(*ref, 2);
  ref->run();
  const auto want = outputs_of(*ref);
  for (int li = 0; li < kLevelCount; ++li) {
    const Level level = static_cast<Level>(li);
    if (!supports_level(host_cpu_features(), level)) continue;
    for (int threads : {1, 2, 3}) {
      auto s = compiled(tiny_model(), level, threads);
      fill_inputs(*s, 2);
      s->run();
      const auto got = outputs_of(*s);
      ASSERT_EQ(got.size(), want.size());
      for (const auto& [name, bytes] : want) {
        ASSERT_EQ(got.at(name).size(), bytes.size()) << name;
        EXPECT_EQ(std::memcmp(got.at(name).data(), bytes.data(), bytes.size()), 0)
            << name << " at level " << level_name(level) << ", " << threads << " threads";
      }
    }
  }
}

TEST(E2E, RepeatedRunsAllocateNothingAndGiveTheSameBytes) {
  auto s = compiled(tiny_model(), std::nullopt, 2);
  fill_inputs(*s, 3);
  s->run();
  const auto first = outputs_of(*s);
  test::start_counting_allocations();
  for (int i = 0; i < 5; ++i) s->run();
  EXPECT_EQ(test::stop_counting_allocations(), 0);
  EXPECT_EQ(outputs_of(*s), first);
}

TEST(E2E, ArenaIsCloseToItsLowerBound) {
  auto s = compiled(tiny_model(), std::nullopt, 2);
  const Plan& p = s->plan();
  const double ratio =
      static_cast<double>(p.arena_bytes()) / static_cast<double>(p.arena_lower_bound());
  std::printf(
      "tiny E2E: arena %llu B, lower bound %llu B, ratio %.4f; constants %llu B, weights %llu B\n",
      static_cast<unsigned long long>(p.arena_bytes()),
      static_cast<unsigned long long>(p.arena_lower_bound()), ratio,
      static_cast<unsigned long long>(p.constant_bytes()),
      static_cast<unsigned long long>(p.weight_bytes()));
  EXPECT_GE(p.arena_bytes(), p.arena_lower_bound());
  EXPECT_LE(ratio, 1.10);
}

TEST(E2E, TheFileRigIsTheDefaultCalibration) {
  auto plain = compiled(tiny_model(), std::nullopt, 2);
  fill_inputs(*plain, 4);
  plain->run();
  auto s = Session::load(tiny_model());
  SessionOptions o;
  o.threads = 2;
  o.calibration = calibration_from_model(s->model());
  s->compile(o);
  fill_inputs(*s, 4);
  s->run();
  EXPECT_EQ(outputs_of(*s), outputs_of(*plain));
}

TEST(E2E, ACalibrationOverrideChangesTheRigAndTheImageSizes) {
  auto s = Session::load(tiny_model());
  Calibration cal = calibration_from_model(s->model());
  // The same cameras at twice the resolution (intrinsics scaled), the rear camera moved 0.3 m.
  for (CameraCalibration& c : cal.cameras) {
    c.width *= 2;
    c.height *= 2;
    for (int i = 0; i < 6; ++i) c.K[i] *= 2;
  }
  cal.cameras.back().t_c2e[0] -= 0.3f;
  SessionOptions o;
  o.threads = 2;
  o.calibration = cal;
  s->compile(o);
  EXPECT_EQ(s->input("image.CAM_F0").desc->shape, (std::vector<int64_t>{256, 512, 3}));
  fill_inputs(*s, 5);
  s->run();
  auto plain = compiled(tiny_model(), std::nullopt, 2);
  fill_inputs(*plain, 5);
  plain->run();
  const TensorRef a = s->output("bev"), b = plain->output("bev");
  EXPECT_NE(std::memcmp(a.data, b.data, a.nbytes()), 0);
}

TEST(E2E, ADegenerateCalibrationIsRefusedAtCompileNamingTheCamera) {
  auto s = Session::load(tiny_model());
  const Calibration good = calibration_from_model(s->model());
  const std::vector<std::function<void(CameraCalibration&)>> edits = {
      [](CameraCalibration& c) { std::fill(c.K, c.K + 9, 0.0f); },
      [](CameraCalibration& c) { std::fill(c.R_c2e, c.R_c2e + 9, 0.0f); },
      [](CameraCalibration& c) { c.K[0] = -c.K[0]; },
      [](CameraCalibration& c) { c.t_c2e[1] = std::numeric_limits<float>::infinity(); },
  };
  for (size_t i = 0; i < edits.size(); ++i) {
    Calibration cal = good;
    edits[i](cal.cameras.front());
    SessionOptions o;
    o.calibration = cal;
    try {
      s->compile(o);
      ADD_FAILURE() << "edit " << i << ": expected the calibration to be refused";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(good.cameras.front().name), std::string::npos) << e.what();
    }
  }
}

TEST(E2E, ACalibrationMissingACameraIsRefusedNamingIt) {
  auto s = Session::load(tiny_model());
  Calibration cal = calibration_from_model(s->model());
  cal.cameras.pop_back();
  SessionOptions o;
  o.calibration = cal;
  try {
    s->compile(o);
    FAIL() << "expected the calibration to be refused";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("CAM_B0"), std::string::npos) << e.what();
  }
}

// With a supplied mask, the filter keeps exactly the candidates the mask allows: every one under an
// all-drivable mask; under an all-blocked mask only those without an informative waypoint, and when
// that leaves none, the all-dropped rule chooses among all of them.
TEST(E2E, ASuppliedMaskDrivesTheFilterAndTheChoice) {
  auto s = Session::load(tiny_model());
  SessionOptions o;
  o.threads = 2;
  o.drivable_mask_size = std::make_pair(int64_t{20}, int64_t{30});
  s->compile(o);
  EXPECT_THROW(s->output("drivable_logits"), Error);
  const int64_t V = 32;
  auto argmax = [&](bool kept_only) {
    const float* rank = s->output("rank_score").f32();
    const uint8_t* keep = static_cast<const uint8_t*>(s->output("filter.keep").data);
    int64_t best = -1;
    for (int64_t i = 0; i < V; ++i)
      if ((!kept_only || keep[i]) && (best < 0 || rank[i] > rank[best])) best = i;
    return best;
  };
  for (uint8_t value : {uint8_t{1}, uint8_t{0}}) {
    fill_inputs(*s, 6);
    TensorRef mask = s->input("drivable_mask");
    std::memset(mask.data, value, mask.nbytes());
    s->run();
    const int32_t* counts = static_cast<const int32_t*>(s->output("filter.counts").data);
    const uint8_t* keep = static_cast<const uint8_t*>(s->output("filter.keep").data);
    const int32_t all_dropped = *static_cast<const int32_t*>(s->output("filter.all_dropped").data);
    int32_t kept = 0;
    for (int64_t i = 0; i < V; ++i) kept += keep[i];
    EXPECT_EQ(counts[0], kept);
    if (value) {
      EXPECT_EQ(kept, V);
    }
    EXPECT_EQ(all_dropped, kept == 0 ? 1 : 0);
    EXPECT_EQ(*static_cast<const int32_t*>(s->output("choice.index").data), argmax(kept > 0))
        << int(value);
    std::printf("supplied mask of %d: kept %d of %lld\n", value, kept, static_cast<long long>(V));
  }
}

// Copies a model file, changing one integer hyper-parameter.
std::string copy_with(const ModelFile& m, const std::string& key, int64_t value) {
  ModelWriter w;
  for (const auto& [k, v] : m.metadata()) {
    if (k.rfind("general.architecture", 0) == 0 || k.rfind("general.alignment", 0) == 0 ||
        k.rfind("dvr.", 0) == 0)
      continue;
    if (k == key) {
      w.set_i64(k, value);
      continue;
    }
    switch (v.kind) {
      case MetaValue::Kind::string:
        w.set_string(k, v.s);
        break;
      case MetaValue::Kind::f32:
        w.set_f32(k, static_cast<float>(v.f));
        break;
      case MetaValue::Kind::f64:
        w.set_f64(k, v.f);
        break;
      case MetaValue::Kind::array:
        if (v.elem == MetaValue::Kind::string) {
          w.set_string_array(k, v.strings);
        } else if (v.elem == MetaValue::Kind::f32 || v.elem == MetaValue::Kind::f64) {
          std::vector<float> f(v.floats.begin(), v.floats.end());
          w.set_f32_array(k, f);
        } else {
          w.set_i64_array(k, v.ints);
        }
        break;
      default:
        w.set_i64(k, v.i);
        break;
    }
  }
  for (const TensorInfo& t : m.tensors())
    w.add_tensor(t.name, t.dtype, t.shape, t.data, t.nbytes, t.layout);
  const std::string path =
      ::testing::TempDir() + "/e2e_edit_" + std::to_string(::getpid()) + ".dvr";
  w.write(path);
  return path;
}

TEST(E2E, AFileInconsistentWithItsHyperParametersIsRefusedNamingTheTensor) {
  auto src = Session::load(tiny_model());
  const std::string path = copy_with(src->model(), "diffvla_pp.e2e.encoder.ffn_dim", 65);
  auto s = Session::load(path);
  std::remove(path.c_str());  // mapped: the file may go
  try {
    s->compile(SessionOptions{});
    FAIL() << "expected the shape mismatch to be reported";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("e2e.encoder.layers.0.ffn.fc1.weight"), std::string::npos)
        << e.what();
  }
}

TEST(E2E, AnOutOfRangeHyperParameterIsRefusedNamingTheKey) {
  auto src = Session::load(tiny_model());
  const std::string path = copy_with(src->model(), "diffvla_pp.e2e.plan.vocab_size", 0);
  auto s = Session::load(path);
  std::remove(path.c_str());  // mapped: the file may go
  try {
    s->compile(SessionOptions{});
    FAIL() << "expected the hyper-parameter to be refused";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("diffvla_pp.e2e.plan.vocab_size"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace dvr
