// The runtime against the PyTorch reference (weights/python/dvr_model/reference/e2e.py) on the
// sample scene: the model exported by `python3 -m dvr_model export-e2e --config C --seed 1` (path
// in DVR_E2E_MODEL, written by a ctest fixture) run on the scene in DVR_E2E_SCENE_DIR must
// reproduce the golden tensors of DVR_E2E_GOLDEN_DIR/golden.dvr (tests/golden/e2e_tiny: every
// tensor in full; e2e_medium: slices) within the tolerances below and make the same choice, with
// the network's mask and with the scene's supplied mask.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "kernels/core/error.h"
#include "runtime/session.h"
#include "tests/support/golden_compare.h"
#include "weights/model_file.h"

namespace dvr {
namespace {

using test::read_rgb;

struct Tolerance {
  double atol, rtol;
};

void expect_close(const std::string& name, const float* got, const float* w, int64_t n,
                  Tolerance tol) {
  test::expect_close(name, got, w, n, tol.atol, tol.rtol);
}
void expect_close(const std::string& name, const float* got, const TensorInfo& want,
                  Tolerance tol) {
  expect_close(name, got, static_cast<const float*>(want.data),
               static_cast<int64_t>(want.nbytes / 4), tol);
}

// Rows `rows` (i32 indices) of a runtime tensor of rows of `width` floats.
std::vector<float> gather_rows(const float* t, int64_t width, const TensorInfo& rows) {
  std::vector<float> out;
  const int32_t* r = static_cast<const int32_t*>(rows.data);
  for (uint64_t i = 0; i < rows.nbytes / 4; ++i)
    out.insert(out.end(), t + r[i] * width, t + (r[i] + 1) * width);
  return out;
}

// Tolerances. The reference computes in float32 with PyTorch's own orders (oneDNN convolutions,
// pairwise sums, libm transcendentals), the runtime in its canonical orders: each layer differs by
// a few roundings (relative 1e-7) of its operands. Measured (printed by the test): preprocessing
// identical; every other tensor within 5e-6 (tiny) and 1.5e-5 (medium: d 256, 5 convolutions per
// OSA block, V 8192) of values of scale ~1 after tens of layers. The tolerance, 6e-5 absolute plus
// 6e-5 relative (about 500 ulp at 1), leaves a margin of 4 over the worst case and is still far
// below any semantic error (a wrong tap, order or constant moves values by 1e-3 and more). The
// choice, every filter decision and the top-k must be the same.
constexpr Tolerance kTolerance{6e-5, 6e-5};

class E2EGolden : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!test::golden_paths("E2E", "scene", &p_))
      GTEST_SKIP() << "DVR_E2E_MODEL / DVR_E2E_GOLDEN_DIR not set (run through ctest)";
    golden_ = ModelFile::open(p_.golden + "/golden.dvr");
  }
  // Loads the scene's images (and ego status) into a compiled session and runs it.
  void run_scene(Session& s) {
    for (const std::string& name : s.input_names()) {
      TensorRef r = s.input(name);
      if (test::bind_image_or_ego(name, r, p_.scene, *golden_)) continue;
      if (name == "drivable_mask") {
        // drivable/<CAM>.png: drivable where the first channel is above 127.
        const cv::Mat rgb =
            read_rgb(p_.scene + "/drivable/" +
                     s.model().get_string("diffvla_pp.e2e.drivable.camera") + ".png");
        ASSERT_EQ(static_cast<int64_t>(rgb.rows), r.desc->shape[0]);
        uint8_t* m = static_cast<uint8_t*>(r.data);
        for (int y = 0; y < rgb.rows; ++y)
          for (int x = 0; x < rgb.cols; ++x) m[y * rgb.cols + x] = rgb.ptr(y)[3 * x] > 127 ? 1 : 0;
      } else {
        FAIL() << "unexpected input " << name;
      }
    }
    s.run();
  }
  // The choice outputs against golden `prefix` ("" or "supplied_mask.").
  void expect_choice(const Session& s, const std::string& prefix) {
    const int32_t index = *static_cast<const int32_t*>(s.output("choice.index").data);
    const int32_t* counts = static_cast<const int32_t*>(s.output("filter.counts").data);
    const int32_t all_dropped = *static_cast<const int32_t*>(s.output("filter.all_dropped").data);
    EXPECT_EQ(index, golden_->get_int("golden." + prefix + "choice_index")) << prefix;
    EXPECT_EQ(counts[0], golden_->get_int("golden." + prefix + "kept")) << prefix;
    EXPECT_EQ(all_dropped != 0, golden_->get_bool("golden." + prefix + "all_dropped")) << prefix;
    const TensorInfo& keep = golden_->tensor(prefix + "keep");
    EXPECT_EQ(std::memcmp(keep.data, s.output(keep_name_).data, keep.nbytes), 0)
        << prefix << "keep";
    const TensorInfo& topk = golden_->tensor(prefix + "topk");
    const int32_t* got = static_cast<const int32_t*>(s.output("choice.topk").data);
    const int64_t k = static_cast<int64_t>(topk.nbytes / 4);
    for (int64_t i = 0; i < s.output("choice.topk").numel(); ++i)
      EXPECT_EQ(got[i], i < k ? static_cast<const int32_t*>(topk.data)[i] : -1)
          << prefix << "topk[" << i << "]";
    expect_close(prefix + "choice_traj", s.output("choice.trajectory").f32(),
                 golden_->tensor(prefix + "choice_traj"), kTolerance);
    const double score = golden_->get_float("golden." + prefix + "choice_score");
    EXPECT_NEAR(*s.output("choice.score").f32(), score,
                kTolerance.atol + kTolerance.rtol * std::fabs(score));
  }

  test::GoldenPaths p_;
  std::unique_ptr<ModelFile> golden_;
  std::string keep_name_ = "filter.keep";
};

TEST_F(E2EGolden, EveryTensorAndTheChoiceMatchTheReference) {
  auto s = Session::load(p_.model);
  SessionOptions o;
  o.threads = 2;
  o.expose_intermediates = true;
  s->compile(o);
  run_scene(*s);
  const Tolerance tol = kTolerance;
  if (const TensorInfo* input = golden_->find_tensor("input")) {
    // Preprocessing: the same taps and arithmetic as PyTorch's interpolate up to roundings.
    std::vector<float> all_inputs;
    for (const std::string& c : s->model().get_string_array("diffvla_pp.e2e.cameras")) {
      const TensorRef r = s->output("input." + c);
      all_inputs.insert(all_inputs.end(), r.f32(), r.f32() + r.numel());
    }
    ASSERT_EQ(all_inputs.size() * 4, input->nbytes);
    expect_close("input", all_inputs.data(), *input, {1e-5, 1e-6});
    expect_close("drivable_input", s->output("drivable_input").f32(),
                 golden_->tensor("drivable_input"), {1e-5, 1e-6});
    expect_close("neck_values", s->output("neck_values").f32(), golden_->tensor("neck_values"),
                 tol);
  }
  for (const char* name :
       {"bev", "agent_features", "agent_boxes", "agent_logits", "seg_logits", "plan_features",
        "traj_pred", "scores", "rank_score", "drivable_logits"}) {
    if (const TensorInfo* full = golden_->find_tensor(name))
      expect_close(name, s->output(name).f32(), *full, tol);
  }
  // Sliced goldens: BEV cells, vocabulary entries, every 8th drivable pixel.
  if (const TensorInfo* cells = golden_->find_tensor("slice.bev_cells")) {
    for (const char* name : {"bev", "seg_logits"}) {
      const TensorRef r = s->output(name);
      const std::vector<float> got = gather_rows(r.f32(), r.desc->shape.back(), *cells);
      expect_close(std::string(name) + ".cells", got.data(),
                   golden_->tensor(std::string(name) + ".cells"), tol);
    }
    const TensorInfo& entries = golden_->tensor("slice.vocab_entries");
    for (const char* name : {"plan_features", "traj_pred", "scores"}) {
      const TensorRef r = s->output(name);
      const std::vector<float> got = gather_rows(r.f32(), r.numel() / r.desc->shape[0], entries);
      expect_close(std::string(name) + ".entries", got.data(),
                   golden_->tensor(std::string(name) + ".entries"), tol);
    }
    const TensorRef d = s->output("drivable_logits");
    std::vector<float> every8;
    for (int64_t y = 0; y < d.desc->shape[0]; y += 8)
      for (int64_t x = 0; x < d.desc->shape[1]; x += 8)
        every8.push_back(d.f32()[y * d.desc->shape[1] + x]);
    expect_close("drivable_logits.every8", every8.data(), golden_->tensor("drivable_logits.every8"),
                 tol);
  }
  expect_choice(*s, "");
}

TEST_F(E2EGolden, TheSuppliedMaskGivesTheReferencesChoice) {
  const cv::Mat mask = read_rgb(p_.scene + "/drivable/CAM_F0.png");
  auto s = Session::load(p_.model);
  SessionOptions o;
  o.threads = 3;
  o.drivable_mask_size =
      std::make_pair(static_cast<int64_t>(mask.rows), static_cast<int64_t>(mask.cols));
  s->compile(o);
  EXPECT_THROW(s->output("drivable_logits"), Error);
  run_scene(*s);
  expect_choice(*s, "supplied_mask.");
}

}  // namespace
}  // namespace dvr
