// The VLA branch against the PyTorch reference (weights/python/dvr_model/reference/vla.py) on the
// sample scene: the combined model exported by `python3 -m dvr_model export --config C --branches
// e2e,vla --seed 1` (path in DVR_VLA_MODEL, written by a ctest fixture), run on the scene in
// DVR_VLA_SCENE_DIR, must reproduce the golden tensors of DVR_VLA_GOLDEN_DIR/golden.dvr
// (tests/golden/vla_tiny: every tensor in full; vla_medium: slices) within the tolerances below
// and the arbiter must decide as the reference did.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "kernels/arbiter/arbiter.h"
#include "kernels/core/error.h"
#include "runtime/session.h"
#include "tests/support/golden_compare.h"
#include "weights/model_file.h"

namespace dvr {
namespace {

using test::expect_close;
using test::expect_relative_rms;

const float* floats(const TensorInfo& t) { return static_cast<const float*>(t.data); }
int64_t count(const TensorInfo& t) { return static_cast<int64_t>(t.nbytes / 4); }

// Rows `rows` x columns `cols` (i32 index tensors) of each of `batch` [R, C] blocks.
std::vector<float> cut(const float* t, int64_t batch, int64_t R, int64_t C, int64_t row_offset,
                       const TensorInfo& rows, const TensorInfo& cols) {
  std::vector<float> out;
  const int32_t* r = static_cast<const int32_t*>(rows.data);
  const int32_t* c = static_cast<const int32_t*>(cols.data);
  for (int64_t b = 0; b < batch; ++b)
    for (uint64_t i = 0; i < rows.nbytes / 4; ++i)
      for (uint64_t j = 0; j < cols.nbytes / 4; ++j)
        out.push_back(t[(b * R + row_offset + r[i]) * C + c[j]]);
  return out;
}

// Tolerances.
// - float32 stages before the LLM (preprocessing, CLIP, adapter, projector): the reference sums in
//   PyTorch's orders (oneDNN, pairwise), the runtime in its canonical ones; each layer differs by a
//   few roundings. Measured here: preprocessing within 2e-6, the CLIP output within 1e-5 (tiny,
//   one block of width 32) and 2e-4 (medium: width 1024, 3 blocks, values of rms ~1 with outliers
//   of ~30), the adapter and projector within 1e-5 / 5e-5. The tolerances, 2e-5 + 2e-5 |x| (tiny)
//   and 1e-3 + 1e-3 |x| (medium), leave a margin of 3 or more and are still far below a semantic
//   error (a wrong tap, order, transpose or constant moves values by 1e-2 and more).
// - The LLM's outputs differ by the runtime's 8-bit activation quantisation (the golden's README:
//   emulating it moves action_hidden by 1.4 % / 1.1 % relative rms, the waypoints by 0.043 /
//   0.020 m, the sub-scores by 2.2e-4 / 7.8e-3, the ranking score by 2.5e-4 / 2.2e-3 for tiny /
//   medium). The runtime's activations differ from the emulation's by float roundings too, so the
//   limits are 5 times those figures, as the README advises; the ranking score, a weighted sum of
//   the sub-scores, is allowed sum_m w_m times the sub-score limit (its errors need not cancel as
//   they happened to in the emulation: measured 1.3e-2 on medium against the emulation's 2.2e-3).
// - With the CLIP encoder linears in 8-bit blocks (export --vision-weights q8_0, golden key
//   golden.vision.linear_weights), the CLIP tower runs on 8-bit activations as well: the stages
//   from the CLIP features to the LLM input are checked by relative rms instead, and every limit
//   is 5 times the effect of the emulated activation quantisation the golden stores
//   (golden.act_quant.*, measured by the reference: its README lists them).
struct Tolerances {
  double f32_atol, f32_rtol;
  double action_rel_rms, traj_abs, scores_abs;
  bool quantised_vision = false;
  double clip_rel_rms = 0, adapter_rel_rms = 0, visual_rel_rms = 0, llm_input_rel_rms = 0;
};

Tolerances tolerances(const ModelFile& golden) {
  const std::string config = golden.get_string("golden.config");
  Tolerances t = config == "tiny"
                     ? Tolerances{2e-5, 2e-5, 5 * 1.38e-2, 5 * 4.31e-2, 5 * 2.15e-4}
                     : Tolerances{1e-3, 1e-3, 5 * 1.08e-2, 5 * 1.97e-2, 5 * 7.81e-3};
  const MetaValue* vision = golden.find_meta("golden.vision.linear_weights");
  if (vision && vision->s.rfind("q8", 0) == 0) {
    auto emulated = [&](const char* k) {
      return 5 * golden.get_float(std::string("golden.act_quant.") + k);
    };
    t.quantised_vision = true;
    t.clip_rel_rms = emulated("clip_features_rel_rms");
    t.adapter_rel_rms = emulated("adapter_out_rel_rms");
    t.visual_rel_rms = emulated("visual_tokens_rel_rms");
    t.llm_input_rel_rms = emulated("llm_input_rel_rms");
    t.action_rel_rms = emulated("action_hidden_rel_rms");
    t.traj_abs = emulated("traj_max_abs");
    t.scores_abs = emulated("scores_max_abs");
  }
  return t;
}

class VlaGolden : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!test::golden_paths("VLA", nullptr, &p_))
      GTEST_SKIP() << "DVR_VLA_MODEL / DVR_VLA_GOLDEN_DIR / DVR_VLA_SCENE_DIR not set (run "
                      "through ctest)";
    golden_ = ModelFile::open(p_.golden + "/golden.dvr");
  }
  void bind(Session& s) {
    for (const std::string& name : s.input_names()) {
      if (!test::bind_image_or_ego(name, s.input(name), p_.scene, *golden_))
        FAIL() << "unexpected input " << name;
    }
  }
  test::GoldenPaths p_;
  std::unique_ptr<ModelFile> golden_;
};

TEST_F(VlaGolden, EveryStageTheScoresAndTheArbiterMatchTheReference) {
  auto s = Session::load(p_.model);
  SessionOptions o;
  o.threads = 2;
  o.expose_intermediates = true;
  s->compile(o);
  bind(*s);
  s->run();
  const ModelFile& m = s->model();
  const Tolerances tol = tolerances(*golden_);
  const std::vector<std::string>& cams = m.get_string_array("diffvla_pp.vla.cameras");
  const int64_t V = static_cast<int64_t>(cams.size());
  const int64_t S = m.get_int_array("diffvla_pp.vla.input_size")[0];
  const int64_t P = m.get_int("diffvla_pp.vla.vision.patch_size");
  const int64_t T = (S / P) * (S / P), d = m.get_int("diffvla_pp.vla.vision.dim");
  const int64_t t = m.get_int("diffvla_pp.vla.adapter.tokens");
  const int64_t D = m.get_int("diffvla_pp.vla.llm.dim");

  // The command and the sequence the reference built.
  const int32_t command = *static_cast<const int32_t*>(s->output("vla.command").data);
  ASSERT_GE(command, 0);
  ASSERT_LT(command, kNavigationCommands);
  EXPECT_EQ(kNavigationCommandNames[command], golden_->get_string("golden.navigation_command"));
  const TensorRef llm_input = s->output("vla.llm_input");
  ASSERT_EQ(static_cast<uint64_t>(llm_input.desc->shape[0]) * 4,
            golden_->tensor("sequence.kind").nbytes);

  // Drop the class token of every view of the CLIP output.
  const TensorRef clip = s->output("vla.clip_output");
  std::vector<float> features;
  for (int64_t v = 0; v < V; ++v)
    features.insert(features.end(), clip.f32() + (v * (1 + T) + 1) * d,
                    clip.f32() + (v * (1 + T) + 1 + T) * d);

  if (const TensorInfo* input = golden_->find_tensor("vla_input")) {
    std::vector<float> all;
    for (const std::string& c : cams) {
      const TensorRef r = s->output("vla.input." + c);
      all.insert(all.end(), r.f32(), r.f32() + r.numel());
    }
    ASSERT_EQ(static_cast<int64_t>(all.size()), count(*input));
    // The resize weights come from the source coordinate (i + 0.5) in / out - 0.5, rounded in
    // float by both sides in their own order: at the 256 / 28 squeeze of the tiny views a weight
    // differs by ~1e-6, times pixel steps of up to 255 over a std of ~68 (measured: 1.3e-5 at
    // 0.48). The tolerance leaves a margin of 2.5.
    expect_close("vla_input", all.data(), floats(*input), count(*input), 3e-5, 1e-5);
    if (tol.quantised_vision) {
      expect_relative_rms("clip_features", features.data(),
                          floats(golden_->tensor("clip_features")),
                          count(golden_->tensor("clip_features")), tol.clip_rel_rms);
    } else {
      expect_close("clip_features", features.data(), floats(golden_->tensor("clip_features")),
                   count(golden_->tensor("clip_features")), tol.f32_atol, tol.f32_rtol);
    }
    for (const char* name : {"adapter_out", "visual_tokens", "llm_input"}) {
      const TensorInfo& want = golden_->tensor(name);
      const TensorRef got = s->output(std::string("vla.") + name);
      ASSERT_EQ(got.numel(), count(want)) << name;
      if (tol.quantised_vision) {
        const std::string n = name;
        const double limit = n == "adapter_out"     ? tol.adapter_rel_rms
                             : n == "visual_tokens" ? tol.visual_rel_rms
                                                    : tol.llm_input_rel_rms;
        expect_relative_rms(name, got.f32(), floats(want), count(want), limit);
      } else {
        expect_close(name, got.f32(), floats(want), count(want), tol.f32_atol, tol.f32_rtol);
      }
    }
  } else {
    const TensorInfo& tokens = golden_->tensor("slice.clip_tokens");
    const TensorInfo& visual = golden_->tensor("slice.visual_tokens");
    const TensorInfo& ch_d = golden_->tensor("slice.vision_channels");
    const TensorInfo& ch_D = golden_->tensor("slice.llm_channels");
    const std::vector<float> f = cut(features.data(), V, T, d, 0, tokens, ch_d);
    expect_close("clip_features.slice", f.data(), floats(golden_->tensor("clip_features.slice")),
                 count(golden_->tensor("clip_features.slice")), tol.f32_atol, tol.f32_rtol);
    const std::vector<float> a = cut(s->output("vla.adapter_out").f32(), V, t, d, 0, visual, ch_d);
    expect_close("adapter_out.slice", a.data(), floats(golden_->tensor("adapter_out.slice")),
                 count(golden_->tensor("adapter_out.slice")), tol.f32_atol, tol.f32_rtol);
    const std::vector<float> vt =
        cut(s->output("vla.visual_tokens").f32(), V, t, D, 0, visual, ch_D);
    expect_close("visual_tokens.slice", vt.data(), floats(golden_->tensor("visual_tokens.slice")),
                 count(golden_->tensor("visual_tokens.slice")), tol.f32_atol, tol.f32_rtol);
  }

  // The LLM and the waypoint head: the quantised path.
  expect_relative_rms("action_hidden", s->output("vla.action_hidden").f32(),
                      floats(golden_->tensor("action_hidden")),
                      count(golden_->tensor("action_hidden")), tol.action_rel_rms);
  expect_close("traj_vla", s->output("vla.trajectory").f32(), floats(golden_->tensor("traj_vla")),
               24, tol.traj_abs, 0);
  expect_close("vla_scores", s->output("vla.scores").f32(), floats(golden_->tensor("vla_scores")),
               count(golden_->tensor("vla_scores")), tol.scores_abs, 0);
  const double rank = golden_->get_float("golden.vla_rank_score");
  const float got_rank = *s->output("vla.rank_score").f32();
  double weight_sum = 0;
  for (double w : m.get_float_array("diffvla_pp.e2e.scorer.weights")) weight_sum += std::fabs(w);
  const double rank_tol = weight_sum * tol.scores_abs;
  std::printf("  vla_rank_score           runtime %.6f, reference %.6f (tolerance %.3g)\n",
              got_rank, rank, rank_tol);
  EXPECT_NEAR(got_rank, rank, rank_tol);

  // The arbiter decides as the reference did, for the reason the scores give.
  const double e2e_score = golden_->get_float("golden.e2e_choice_score");
  EXPECT_NEAR(*s->output("choice.score").f32(), e2e_score, 1e-4 + 1e-4 * std::fabs(e2e_score));
  const int32_t* decision = static_cast<const int32_t*>(s->output("arbiter.decision").data);
  const std::string source = decision[0] == 1 ? "vla" : "e2e";
  EXPECT_EQ(source, golden_->get_string("golden.arbiter"));
  EXPECT_EQ(decision[1], static_cast<int32_t>(source == "vla" ? ArbiterReason::vla_scores_higher
                                                              : ArbiterReason::e2e_scores_higher));
  const float* chosen = s->output("arbiter.trajectory").f32();
  const float* from = s->output(source == "vla" ? "vla.trajectory" : "choice.trajectory").f32();
  EXPECT_EQ(std::memcmp(chosen, from, 24 * sizeof(float)), 0);
}

}  // namespace
}  // namespace dvr
