// The C API (include/diffvla/diffvla.h) on the tiny combined model (DVR_VLA_MODEL, written by a
// ctest fixture): its results agree field for field with the C++ planner's in every mode; camera
// images bound in place (RGB with a stride, BGR, NV12) give the bits of the packed RGB image they
// convert to, in the asynchronous mode's VLA pass too; whole cycles including the reading of the
// result allocate nothing, for every mode, thread count and profiling setting; the status codes,
// the ABI checks and the fail-closed cases; the C++ wrapper.
#include <gtest/gtest.h>

#include <diffvla/diffvla.h>
#include <diffvla/diffvla.hpp>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "kernels/arbiter/arbiter.h"
#include "kernels/core/cpu_features.h"
#include "kernels/image/pixel_format.h"
#include "runtime/model_gen.h"
#include "runtime/planner.h"
#include "runtime/session.h"
#include "tests/support/alloc_counter.h"

namespace dvr {
namespace test {
dvr_status wrapper_open_status(const char* path);  // c_api_no_exceptions.cpp
}  // namespace test
namespace {

const char* model_path() { return std::getenv("DVR_VLA_MODEL"); }

#define REQUIRE_MODEL()                                                          \
  if (!model_path()) GTEST_SKIP() << "DVR_VLA_MODEL not set (run through ctest)"

constexpr int kStraight = 1;

// The caller's inputs: a packed RGB image per camera and an ego status, seeded by name.
struct Inputs {
  std::map<std::string, std::vector<uint8_t>> images;  // name -> [h][w][3]
  std::map<std::string, std::pair<int, int>> sizes;   // name -> (w, h)
  std::vector<float> ego = std::vector<float>(32, 0.0f);
};

Inputs make_inputs(dvr_planner* h, uint64_t seed) {
  Inputs in;
  size_t n = 0;
  EXPECT_EQ(dvr_tensor_count(h, 0, &n), DVR_OK);
  for (size_t i = 0; i < n; ++i) {
    dvr_tensor_info t;
    dvr_tensor_info_init(&t);
    EXPECT_EQ(dvr_tensor_at(h, 0, i, &t), DVR_OK);
    const std::string name = t.name;
    SplitMix64 rng(fnv1a64(name.data(), name.size(), seed));
    if (name.rfind("image.", 0) == 0) {
      EXPECT_EQ(t.dtype, DVR_DTYPE_U8);
      EXPECT_EQ(t.rank, 3);
      std::vector<uint8_t>& p = in.images[name];
      p.resize(t.bytes);
      for (uint8_t& b : p) b = static_cast<uint8_t>(rng.next() >> 56);
      in.sizes[name] = {static_cast<int>(t.shape[1]), static_cast<int>(t.shape[0])};
    } else if (name == "ego_status") {
      for (int j = 0; j < 32; ++j) in.ego[j] = j % 8 < 4 ? 0.0f : rng.uniform(-1.0f, 8.0f);
      for (int f = 0; f < 4; ++f) in.ego[8 * f + kStraight] = 1.0f;
    }
  }
  return in;
}

// The same inputs copied into a C++ planner's cycle plan.
void copy_inputs(Planner& p, const Inputs& in) {
  for (const auto& kv : in.images) {
    TensorRef r = p.cycle().input(kv.first);
    ASSERT_EQ(r.nbytes(), kv.second.size());
    std::memcpy(r.data, kv.second.data(), kv.second.size());
  }
  std::memcpy(p.cycle().input("ego_status").data, in.ego.data(), 128);
}

dvr_options options(dvr_vla_rate rate, int threads) {
  dvr_options o;
  dvr_options_init(&o);
  o.vla_rate = rate;
  o.threads = threads;
  if (rate == DVR_VLA_ASYNC) {
    o.vla_every = 2;
    o.vla_threads = 1;
    o.staleness_ms = 1e9;
    o.threads = threads < 2 ? 2 : threads;
  }
  return o;
}

PlannerOptions cpp_options(const dvr_options& o) {
  PlannerOptions p;
  p.session.threads = o.threads;
  p.vla = static_cast<VlaRate>(o.vla_rate);
  p.vla_every = o.vla_every;
  p.vla_threads = o.vla_threads;
  p.staleness_ms = o.staleness_ms;
  p.deadline_ms = o.deadline_ms;
  p.stop_at_deadline = o.stop_at_deadline != 0;
  return p;
}

struct Handle {
  dvr_planner* h = nullptr;
  ~Handle() { dvr_close(h); }
};

void open_and_compile(Handle& h, const dvr_options& o) {
  ASSERT_EQ(dvr_open_file(model_path(), 1, DVR_API_VERSION, &h.h), DVR_OK) << dvr_last_error();
  ASSERT_EQ(dvr_compile(h.h, &o), DVR_OK) << dvr_planner_error(h.h);
}

void bind_packed(dvr_planner* h, Inputs& in) {
  for (auto& kv : in.images) {
    dvr_image im;
    dvr_image_init(&im);
    im.width = in.sizes[kv.first].first;
    im.height = in.sizes[kv.first].second;
    im.data = kv.second.data();
    ASSERT_EQ(dvr_bind_image(h, kv.first.c_str(), &im), DVR_OK) << dvr_planner_error(h);
  }
  ASSERT_EQ(dvr_bind_input(h, "ego_status", in.ego.data(), 128), DVR_OK) << dvr_planner_error(h);
}

uint32_t bits(float v) {
  uint32_t b;
  std::memcpy(&b, &v, 4);
  return b;
}

int source_code(const std::string& s) {
  return s == "e2e" ? DVR_SOURCE_E2E : s == "vla" ? DVR_SOURCE_VLA : DVR_SOURCE_NONE;
}

// The C result against the C++ planner's for the same cycle.
void expect_same(const dvr_result& c, const PlanningResult& r, const std::string& where) {
  SCOPED_TRACE(where);
  EXPECT_EQ(c.status, static_cast<int32_t>(r.status));
  EXPECT_EQ(std::string(c.status_reason), r.status_reason.substr(0, DVR_REASON_CHARS - 1));
  EXPECT_EQ(c.source, source_code(r.source));
  EXPECT_EQ(c.chosen_index, r.chosen_index);
  EXPECT_EQ(bits(c.chosen_score), bits(r.chosen_score));
  ASSERT_EQ(c.n_poses, static_cast<int32_t>(r.trajectory.size()));
  for (int32_t p = 0; p < c.n_poses; ++p)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(bits(c.trajectory[p][k]), bits(r.trajectory[p][k]));
  if (!r.metrics.empty()) {
    EXPECT_EQ(c.n_metrics, static_cast<int32_t>(r.metrics.size()));
  }
  if (r.ok() && r.source == "e2e" && r.chosen_index >= 0) {
    const Candidate* chosen = nullptr;
    for (const Candidate& k : r.topk)
      if (k.index == r.chosen_index) chosen = &k;
    if (chosen) {
      for (size_t m = 0; m < chosen->sub_scores.size(); ++m)
        EXPECT_EQ(bits(c.sub_scores[m]), bits(chosen->sub_scores[m])) << m;
    }
  }
  if (r.ok() && r.source == "vla") {
    for (size_t m = 0; m < r.vla.sub_scores.size(); ++m)
      EXPECT_EQ(bits(c.sub_scores[m]), bits(r.vla.sub_scores[m])) << m;
  }
  if (r.status != CycleStatus::invalid_input && r.status != CycleStatus::deadline_exceeded) {
    EXPECT_EQ(bits(c.e2e_score), bits(r.e2e_score));
    EXPECT_EQ(c.kept, r.kept);
    EXPECT_EQ(c.dropped, r.dropped);
    EXPECT_EQ(c.all_dropped != 0, r.all_dropped);
    EXPECT_EQ(c.candidates, r.candidates);
    EXPECT_EQ(c.valid, r.valid);
    EXPECT_EQ(c.informative, r.informative);
  }
  EXPECT_EQ(c.vla_available != 0, r.vla_available);
  if (r.vla.scored) {
    EXPECT_EQ(std::string(arbiter_reason_name(static_cast<ArbiterReason>(c.arbiter_reason))),
              r.vla.reason);
    if (r.vla_available) {
      EXPECT_EQ(bits(c.vla_score), bits(r.vla.rank_score));
    } else {
      EXPECT_TRUE(std::isnan(c.vla_score)) << "a score was reported for no offered trajectory";
    }
  } else {
    EXPECT_EQ(c.arbiter_reason, DVR_ARBITER_NO_VLA_BRANCH);
  }
  EXPECT_EQ(c.vla_pass, r.vla.pass);
  EXPECT_EQ(c.vla_input_cycle, r.vla.input_cycle);
  EXPECT_EQ(c.vla_age_ms, r.vla.age_ms);
  EXPECT_EQ(c.vla_stale != 0, r.vla.stale);
  EXPECT_EQ(c.deadline_overrun != 0, r.deadline_overrun);
  if (r.deadline_overrun) {
    EXPECT_EQ(std::string(c.overrun_stage), r.overrun_stage);
    EXPECT_EQ(std::string(c.overrun_node), r.overrun_node.substr(0, DVR_NODE_CHARS - 1));
  }
}

void expect_same_topk(const dvr_planner* h, const PlanningResult& r) {
  std::vector<dvr_candidate> got(16);
  for (dvr_candidate& c : got) dvr_candidate_init(&c);
  size_t n = 0;
  ASSERT_EQ(dvr_read_topk(h, got.data(), got.size(), &n), DVR_OK) << dvr_planner_error(h);
  ASSERT_EQ(n, std::min(got.size(), r.topk.size()));
  for (size_t i = 0; i < n; ++i) {
    const Candidate& e = r.topk[i];
    EXPECT_EQ(got[i].index, e.index);
    EXPECT_EQ(bits(got[i].rank_score), bits(e.rank_score));
    EXPECT_EQ(got[i].kept != 0, e.kept);
    ASSERT_EQ(got[i].n_poses, static_cast<int32_t>(e.trajectory.size()));
    for (size_t p = 0; p < e.trajectory.size(); ++p)
      for (int k = 0; k < 3; ++k) EXPECT_EQ(bits(got[i].trajectory[p][k]), bits(e.trajectory[p][k]));
    ASSERT_EQ(got[i].n_metrics, static_cast<int32_t>(e.sub_scores.size()));
    for (size_t m = 0; m < e.sub_scores.size(); ++m)
      EXPECT_EQ(bits(got[i].sub_scores[m]), bits(e.sub_scores[m]));
  }
}

TEST(CApi, ResultsAgreeWithTheCppPlannerInEveryMode) {
  REQUIRE_MODEL();
  for (dvr_vla_rate rate : {DVR_VLA_OFF, DVR_VLA_EVERY_CYCLE, DVR_VLA_ASYNC}) {
    const dvr_options o = options(rate, 2);
    Handle h;
    open_and_compile(h, o);
    Inputs in = make_inputs(h.h, 11);
    bind_packed(h.h, in);
    auto cpp = Planner::create(model_path(), cpp_options(o));
    copy_inputs(*cpp, in);
    const dvr_pose poses[] = {{0, 0, 0}, {1.5, 0.25, 0.05}, {3, 0.5, 0.1}, {4.5, 0.5, 0.12}};
    for (int c = 0; c < 4; ++c) {
      // Asynchronously both planners wait for their pass, so both see the same VLA results.
      ASSERT_EQ(dvr_run_cycle(h.h, 100.0 * c, &poses[c]), DVR_OK);
      cpp->run_cycle({100.0 * c, {poses[c].x, poses[c].y, poses[c].yaw}});
      dvr_wait_vla_idle(h.h);
      cpp->wait_vla_idle();
      dvr_result got;
      dvr_result_init(&got);
      ASSERT_EQ(dvr_read_result(h.h, &got), DVR_OK);
      const PlanningResult want = cpp->read_result();
      EXPECT_EQ(got.status, DVR_CYCLE_OK) << got.status_reason;
      EXPECT_EQ(got.cycle, c);
      EXPECT_EQ(got.vla_rate, static_cast<int32_t>(cpp->vla_rate()));
      expect_same(got, want, std::string(vla_rate_name(cpp->vla_rate())) + " cycle " +
                                 std::to_string(c));
      expect_same_topk(h.h, want);
      if (rate != DVR_VLA_OFF && c >= 1) {
        EXPECT_NE(got.arbiter_reason, DVR_ARBITER_VLA_UNAVAILABLE);
      }
    }
  }
}

// NV12 planes whose conversion (the scalar reference) is the packed RGB image `rgb` is not
// generally possible, so the other way round: random planes, converted by the reference into the
// image the packed path is given.
struct Nv12 {
  std::vector<uint8_t> y, uv, rgb;
  int64_t stride = 0, uv_stride = 0;
};

Nv12 make_nv12(int w, int h, uint64_t seed) {
  Nv12 n;
  n.stride = w + 5;
  n.uv_stride = (w + 1) / 2 * 2 + 3;
  SplitMix64 rng(seed);
  n.y.resize(static_cast<size_t>(n.stride * h));
  n.uv.resize(static_cast<size_t>(n.uv_stride * ((h + 1) / 2)));
  for (uint8_t& b : n.y) b = static_cast<uint8_t>(rng.next() >> 56);
  for (uint8_t& b : n.uv) b = static_cast<uint8_t>(rng.next() >> 56);
  ImageView v;
  v.format = PixelFormat::nv12;
  v.data = n.y.data();
  v.stride = n.stride;
  v.uv = n.uv.data();
  v.uv_stride = n.uv_stride;
  n.rgb.resize(static_cast<size_t>(w) * h * 3);
  image_to_rgb_scalar(v, h, w, n.rgb.data());
  return n;
}

std::vector<unsigned char> output_bytes(const dvr_planner* h, const char* name) {
  const void* p = nullptr;
  uint64_t n = 0;
  EXPECT_EQ(dvr_output_data(h, name, &p, &n), DVR_OK) << name;
  const unsigned char* b = static_cast<const unsigned char*>(p);
  return std::vector<unsigned char>(b, b + n);
}

TEST(CApi, BoundImagesGiveTheBitsOfThePackedRgbTheyConvertTo) {
  REQUIRE_MODEL();
  // Camera k in format (k + rotation) % 3 (RGB with a stride and garbage padding, BGR with a
  // stride, NV12 with padded planes) on one handle; the packed RGB they convert to on the other.
  for (dvr_vla_rate rate : {DVR_VLA_EVERY_CYCLE, DVR_VLA_ASYNC})
    for (int rotation = 0; rotation < 3; ++rotation) {
      SCOPED_TRACE("rate " + std::to_string(rate) + ", rotation " + std::to_string(rotation));
      const dvr_options o = options(rate, 2);
      Handle packed, bound;
      open_and_compile(packed, o);
      open_and_compile(bound, o);
      Inputs in = make_inputs(packed.h, 5 + rotation);
      std::vector<std::vector<uint8_t>> keep;
      keep.reserve(in.images.size());
      std::vector<Nv12> nv12s;
      nv12s.reserve(in.images.size());
      int k = 0;
      for (auto& kv : in.images) {
        const int w = in.sizes[kv.first].first, hgt = in.sizes[kv.first].second;
        const int format = (k + rotation) % 3;
        dvr_image im;
        dvr_image_init(&im);
        im.width = w;
        im.height = hgt;
        if (format == DVR_PIXEL_NV12) {
          nv12s.push_back(make_nv12(w, hgt, 77 + k));
          const Nv12& n = nv12s.back();
          im.format = DVR_PIXEL_NV12;
          im.data = n.y.data();
          im.stride = n.stride;
          im.uv = n.uv.data();
          im.uv_stride = n.uv_stride;
          kv.second = n.rgb;
        } else {
          const int64_t stride = 3 * w + 7;
          std::vector<uint8_t> buf(static_cast<size_t>(stride * hgt), 0xA5);
          for (int y = 0; y < hgt; ++y)
            for (int x = 0; x < w; ++x)
              for (int c = 0; c < 3; ++c) {
                const uint8_t v = kv.second[(static_cast<size_t>(y) * w + x) * 3 + c];
                const int at = format == DVR_PIXEL_BGR ? 2 - c : c;
                buf[static_cast<size_t>(y * stride + x * 3 + at)] = v;
              }
          im.format = format;
          im.stride = stride;
          keep.push_back(std::move(buf));
          im.data = keep.back().data();
        }
        ASSERT_EQ(dvr_bind_image(bound.h, kv.first.c_str(), &im), DVR_OK)
            << dvr_planner_error(bound.h);
        ++k;
      }
      ASSERT_GE(k, 2) << "the model should have at least two cameras";
      ASSERT_EQ(dvr_bind_input(bound.h, "ego_status", in.ego.data(), 128), DVR_OK);
      bind_packed(packed.h, in);
      for (int c = 0; c < 3; ++c) {
        for (dvr_planner* h : {packed.h, bound.h}) {
          ASSERT_EQ(dvr_run_cycle(h, 50.0 * c, nullptr), DVR_OK);
          dvr_wait_vla_idle(h);
        }
        size_t outputs = 0;
        ASSERT_EQ(dvr_tensor_count(packed.h, 1, &outputs), DVR_OK);
        for (size_t i = 0; i < outputs; ++i) {
          dvr_tensor_info t;
          dvr_tensor_info_init(&t);
          ASSERT_EQ(dvr_tensor_at(packed.h, 1, i, &t), DVR_OK);
          EXPECT_EQ(output_bytes(packed.h, t.name), output_bytes(bound.h, t.name))
              << t.name << " cycle " << c;
        }
      }
      dvr_result r;
      dvr_result_init(&r);
      ASSERT_EQ(dvr_read_result(bound.h, &r), DVR_OK);
      EXPECT_EQ(r.status, DVR_CYCLE_OK) << r.status_reason;
      if (rate == DVR_VLA_ASYNC) {
        EXPECT_EQ(r.vla_available, 1) << "the VLA pass was not used";
      }
      // Unbound, the first camera reads its arena bytes again: zeros after compile, so the
      // planners now differ.
      const char* first = in.images.begin()->first.c_str();
      ASSERT_EQ(dvr_bind_image(bound.h, first, nullptr), DVR_OK);
      ASSERT_EQ(dvr_run_cycle(bound.h, 200, nullptr), DVR_OK);
      ASSERT_EQ(dvr_run_cycle(packed.h, 200, nullptr), DVR_OK);
      EXPECT_NE(output_bytes(packed.h, "rank_score"), output_bytes(bound.h, "rank_score"));
    }
}

TEST(CApi, ImageBindingsAreValidated) {
  REQUIRE_MODEL();
  Handle h;
  open_and_compile(h, options(DVR_VLA_OFF, 1));
  Inputs in = make_inputs(h.h, 1);
  const std::string cam = in.images.begin()->first;
  const auto size = in.sizes[cam];
  std::vector<uint8_t> px(static_cast<size_t>(size.first) * size.second * 3);
  dvr_image im;
  dvr_image_init(&im);
  im.width = size.first;
  im.height = size.second;
  im.data = px.data();
  EXPECT_EQ(dvr_bind_image(h.h, cam.c_str(), &im), DVR_OK) << dvr_planner_error(h.h);
  dvr_image bad = im;
  bad.width += 1;
  EXPECT_EQ(dvr_bind_image(h.h, cam.c_str(), &bad), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(dvr_last_error()).find("pixels"), std::string::npos) << dvr_last_error();
  bad = im;
  bad.stride = 3 * size.first - 1;
  EXPECT_EQ(dvr_bind_image(h.h, cam.c_str(), &bad), DVR_ERR_INVALID_ARGUMENT);
  bad = im;
  bad.format = DVR_PIXEL_NV12;  // no chroma plane
  EXPECT_EQ(dvr_bind_image(h.h, cam.c_str(), &bad), DVR_ERR_INVALID_ARGUMENT);
  bad = im;
  bad.format = 7;
  EXPECT_EQ(dvr_bind_image(h.h, cam.c_str(), &bad), DVR_ERR_INVALID_ARGUMENT);
  bad = im;
  bad.struct_size = 4;
  EXPECT_EQ(dvr_bind_image(h.h, cam.c_str(), &bad), DVR_ERR_ABI);
  EXPECT_EQ(dvr_bind_image(h.h, "ego_status", &im), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_bind_image(h.h, "image.nope", &im), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_bind_input(h.h, "ego_status", in.ego.data(), 127), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(dvr_planner_error(h.h)).find("128 bytes"), std::string::npos)
      << dvr_planner_error(h.h);
}

// Whole cycles through the C API, the binding copies and the reading of the result and the top-k
// included.
long allocations_over_cycles(const dvr_options& o, bool nv12) {
  Handle h;
  open_and_compile(h, o);
  Inputs in = make_inputs(h.h, 3);
  bind_packed(h.h, in);
  std::vector<Nv12> planes;
  if (nv12) {
    planes.reserve(in.images.size());
    for (auto& kv : in.images) {
      planes.push_back(make_nv12(in.sizes[kv.first].first, in.sizes[kv.first].second, 9));
      dvr_image im;
      dvr_image_init(&im);
      im.format = DVR_PIXEL_NV12;
      im.width = in.sizes[kv.first].first;
      im.height = in.sizes[kv.first].second;
      im.data = planes.back().y.data();
      im.stride = planes.back().stride;
      im.uv = planes.back().uv.data();
      im.uv_stride = planes.back().uv_stride;
      EXPECT_EQ(dvr_bind_image(h.h, kv.first.c_str(), &im), DVR_OK);
    }
  }
  dvr_result r;
  dvr_result_init(&r);
  dvr_candidate top[8];
  for (dvr_candidate& c : top) dvr_candidate_init(&c);
  size_t n = 0;
  auto cycle = [&](int c) {
    in.ego[5] = 0.5f + 0.01f * static_cast<float>(c);  // the caller rewrites its bound buffer
    const dvr_pose pose{0.1 * c, 0, 0.01 * c};
    EXPECT_EQ(dvr_run_cycle(h.h, 10.0 * c, &pose), DVR_OK);
    EXPECT_EQ(dvr_read_result(h.h, &r), DVR_OK);
    EXPECT_EQ(dvr_read_topk(h.h, top, 8, &n), DVR_OK);
    EXPECT_EQ(r.status, DVR_CYCLE_OK) << r.status_reason;
  };
  for (int c = 0; c < 4; ++c) {  // every thread's first run is behind us after these
    cycle(c);
    dvr_wait_vla_idle(h.h);
  }
  // Refused cycles too: a non-finite ego status fails the cycle with a message, which must not
  // allocate either.
  auto refused = [&](int c) {
    const float keep = in.ego[13];
    in.ego[13] = std::numeric_limits<float>::quiet_NaN();
    EXPECT_EQ(dvr_run_cycle(h.h, 10.0 * c, nullptr), DVR_OK);
    EXPECT_EQ(dvr_read_result(h.h, &r), DVR_OK);
    EXPECT_EQ(dvr_read_topk(h.h, top, 8, &n), DVR_OK);
    EXPECT_EQ(r.status, DVR_CYCLE_INVALID_INPUT);
    in.ego[13] = keep;
  };
  refused(4);
  test::start_counting_allocations();
  for (int c = 5; c < 25; ++c) {
    if (c % 5 == 0)
      refused(c);
    else
      cycle(c);
  }
  dvr_wait_vla_idle(h.h);
  return test::stop_counting_allocations();
}

// Cycles that pass their deadline, stopped or not, with the result read.
long allocations_over_late_cycles(bool stop) {
  dvr_options o = options(DVR_VLA_EVERY_CYCLE, 2);
  o.deadline_ms = 1e-6;
  o.stop_at_deadline = stop;
  Handle h;
  open_and_compile(h, o);
  Inputs in = make_inputs(h.h, 3);
  bind_packed(h.h, in);
  dvr_result r;
  dvr_result_init(&r);
  dvr_candidate top[8];
  for (dvr_candidate& c : top) dvr_candidate_init(&c);
  size_t n = 0;
  for (int c = 0; c < 3; ++c) EXPECT_EQ(dvr_run_cycle(h.h, c, nullptr), DVR_OK);
  test::start_counting_allocations();
  for (int c = 3; c < 13; ++c) {
    EXPECT_EQ(dvr_run_cycle(h.h, c, nullptr), DVR_OK);
    EXPECT_EQ(dvr_read_result(h.h, &r), DVR_OK);
    EXPECT_EQ(dvr_read_topk(h.h, top, 8, &n), DVR_OK);
    EXPECT_EQ(r.deadline_overrun, 1);
    EXPECT_EQ(r.status, stop ? DVR_CYCLE_DEADLINE_EXCEEDED : DVR_CYCLE_OK) << r.status_reason;
  }
  return test::stop_counting_allocations();
}

TEST(CApi, WholeCyclesIncludingTheResultAllocateNothing) {
  REQUIRE_MODEL();
  for (dvr_vla_rate rate : {DVR_VLA_OFF, DVR_VLA_EVERY_CYCLE, DVR_VLA_ASYNC})
    for (int threads : {1, 2})
      for (int profiling : {0, 1}) {
        dvr_options o = options(rate, threads);
        if (rate == DVR_VLA_ASYNC && threads == 1) o.threads = 2;  // one per plan
        o.profiling = profiling;
        EXPECT_EQ(allocations_over_cycles(o, rate == DVR_VLA_ASYNC), 0)
            << "rate " << rate << ", " << o.threads << " threads, profiling " << profiling;
      }
  EXPECT_EQ(allocations_over_late_cycles(false), 0) << "late cycles";
  EXPECT_EQ(allocations_over_late_cycles(true), 0) << "stopped cycles";
}

TEST(CApi, FailedCyclesReturnNoPlan) {
  REQUIRE_MODEL();
  for (dvr_vla_rate rate : {DVR_VLA_OFF, DVR_VLA_EVERY_CYCLE, DVR_VLA_ASYNC}) {
    Handle h;
    const dvr_options o = options(rate, 2);
    open_and_compile(h, o);
    Inputs in = make_inputs(h.h, 2);
    bind_packed(h.h, in);
    auto cpp = Planner::create(model_path(), cpp_options(o));
    copy_inputs(*cpp, in);
    in.ego[12] = std::numeric_limits<float>::quiet_NaN();
    cpp->cycle().input("ego_status").f32()[12] = in.ego[12];
    ASSERT_EQ(dvr_run_cycle(h.h, 0, nullptr), DVR_OK);
    cpp->run_cycle({});
    dvr_result r;
    dvr_result_init(&r);
    ASSERT_EQ(dvr_read_result(h.h, &r), DVR_OK);
    EXPECT_EQ(r.status, DVR_CYCLE_INVALID_INPUT);
    EXPECT_EQ(r.source, DVR_SOURCE_NONE);
    EXPECT_EQ(r.n_poses, 0);
    EXPECT_TRUE(std::isnan(r.chosen_score));
    EXPECT_NE(std::string(r.status_reason).find("ego_status"), std::string::npos);
    expect_same(r, cpp->read_result(), "invalid input");
    size_t n = 5;
    dvr_candidate top[2];
    for (dvr_candidate& c : top) dvr_candidate_init(&c);
    EXPECT_EQ(dvr_read_topk(h.h, top, 2, &n), DVR_OK);
    EXPECT_EQ(n, 0u);
  }
  // A deadline no cycle can meet, with stopping: no plan, the stage named.
  dvr_options o = options(DVR_VLA_EVERY_CYCLE, 1);
  o.deadline_ms = 1e-6;
  o.stop_at_deadline = 1;
  Handle h;
  open_and_compile(h, o);
  Inputs in = make_inputs(h.h, 2);
  bind_packed(h.h, in);
  ASSERT_EQ(dvr_run_cycle(h.h, 0, nullptr), DVR_OK);
  auto cpp = Planner::create(model_path(), cpp_options(o));
  copy_inputs(*cpp, in);
  cpp->run_cycle({});
  dvr_result r;
  dvr_result_init(&r);
  ASSERT_EQ(dvr_read_result(h.h, &r), DVR_OK);
  const PlanningResult want = cpp->read_result();
  ASSERT_EQ(want.status, CycleStatus::deadline_exceeded);
  expect_same(r, want, "stopped at the deadline");
  EXPECT_GT(std::strlen(r.overrun_node), 0u);
  EXPECT_EQ(r.status, DVR_CYCLE_DEADLINE_EXCEEDED);
  EXPECT_EQ(r.deadline_overrun, 1);
  EXPECT_EQ(r.n_poses, 0);
  EXPECT_GT(std::strlen(r.overrun_stage), 0u);
  EXPECT_NE(std::string(r.status_reason).find("deadline"), std::string::npos) << r.status_reason;
}

TEST(CApi, StatusCodesAndAbiChecks) {
  REQUIRE_MODEL();
  EXPECT_EQ(dvr_api_version(), static_cast<uint32_t>(DVR_API_VERSION));
  EXPECT_NE(std::strlen(dvr_version_string()), 0u);
  dvr_planner* h = nullptr;
  EXPECT_EQ(dvr_open_file("/nonexistent/model.dvr", 1, DVR_API_VERSION, &h), DVR_ERR_IO);
  EXPECT_EQ(h, nullptr);
  EXPECT_NE(std::string(dvr_last_error()).find("/nonexistent/model.dvr"), std::string::npos);
  EXPECT_EQ(dvr_open_file(model_path(), 1, (DVR_API_VERSION_MAJOR + 1) << 16, &h), DVR_ERR_ABI);
  EXPECT_EQ(dvr_open_file(nullptr, 1, DVR_API_VERSION, &h), DVR_ERR_INVALID_ARGUMENT);
  // Not a model file.
  const std::string junk = ::testing::TempDir() + "/c_api_junk.dvr";
  std::ofstream(junk) << "this is not a model file, it is text long enough to hold a header";
  EXPECT_EQ(dvr_open_file(junk.c_str(), 1, DVR_API_VERSION, &h), DVR_ERR_FORMAT);
  EXPECT_NE(std::string(dvr_last_error()).find("GGUF"), std::string::npos) << dvr_last_error();

  Handle ok;
  ASSERT_EQ(dvr_open_file(model_path(), 1, DVR_API_VERSION, &ok.h), DVR_OK);
  EXPECT_EQ(dvr_run_cycle(ok.h, 0, nullptr), DVR_ERR_STATE);
  dvr_result r;
  dvr_result_init(&r);
  EXPECT_EQ(dvr_read_result(ok.h, &r), DVR_ERR_STATE);
  dvr_options o = options(DVR_VLA_OFF, 1);
  o.struct_size -= 8;
  EXPECT_EQ(dvr_compile(ok.h, &o), DVR_ERR_ABI);
  o = options(DVR_VLA_OFF, 1);
  o.budget_bytes = 4096;
  EXPECT_EQ(dvr_compile(ok.h, &o), DVR_ERR_BUDGET);
  EXPECT_NE(std::string(dvr_planner_error(ok.h)).find("needs"), std::string::npos);
  o = options(DVR_VLA_OFF, 1);
  o.isa = 99;
  EXPECT_EQ(dvr_compile(ok.h, &o), DVR_ERR_INVALID_ARGUMENT);
  bool unsupported_tried = false;
  for (int level = 0; level < kLevelCount; ++level)
    if (!supports_level(host_cpu_features(), static_cast<Level>(level))) {
      o.isa = level;
      EXPECT_EQ(dvr_compile(ok.h, &o), DVR_ERR_UNSUPPORTED) << level;
      unsupported_tried = true;
      break;
    }
  EXPECT_TRUE(unsupported_tried);  // every host lacks the other architecture's levels
  o = options(DVR_VLA_OFF, 1);
  ASSERT_EQ(dvr_compile(ok.h, &o), DVR_OK) << dvr_planner_error(ok.h);
  EXPECT_EQ(dvr_read_result(ok.h, &r), DVR_ERR_STATE);  // no cycle yet
  r.struct_size = 12;
  EXPECT_EQ(dvr_read_result(ok.h, &r), DVR_ERR_ABI);
  dvr_tensor_info t;
  dvr_tensor_info_init(&t);
  EXPECT_EQ(dvr_tensor_find(ok.h, 0, "ego_status", &t), DVR_OK);
  EXPECT_EQ(t.dtype, DVR_DTYPE_F32);
  EXPECT_EQ(t.rank, 1);
  EXPECT_EQ(t.bytes, 128u);
  EXPECT_EQ(dvr_tensor_find(ok.h, 0, "vla.trajectory", &t), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_tensor_find(ok.h, 1, "choice.trajectory", &t), DVR_OK);
  const char* metric = nullptr;
  EXPECT_EQ(dvr_metric_name(ok.h, 0, &metric), DVR_OK);
  ASSERT_NE(metric, nullptr);
  EXPECT_GT(std::strlen(metric), 0u);
  EXPECT_EQ(dvr_run_cycle(ok.h, std::numeric_limits<double>::quiet_NaN(), nullptr),
            DVR_ERR_INVALID_ARGUMENT);
  EXPECT_STREQ(dvr_status_name(DVR_ERR_BUDGET), "budget");
  EXPECT_STREQ(dvr_cycle_status_name(DVR_CYCLE_FILTER_INACTIVE), "filter_inactive");
  dvr_close(nullptr);
}

TEST(CApi, AModelInCallerMemoryGivesTheFileBits) {
  REQUIRE_MODEL();
  std::ifstream f(model_path(), std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  void* mem = nullptr;
  ASSERT_EQ(posix_memalign(&mem, 64, bytes.size() + 64), 0);
  std::unique_ptr<void, decltype(&std::free)> hold(mem, &std::free);
  std::memcpy(mem, bytes.data(), bytes.size());
  Handle a, b;
  ASSERT_EQ(dvr_open_memory(mem, bytes.size(), 1, DVR_API_VERSION, &a.h), DVR_OK)
      << dvr_last_error();
  const dvr_options o = options(DVR_VLA_EVERY_CYCLE, 2);
  ASSERT_EQ(dvr_compile(a.h, &o), DVR_OK) << dvr_planner_error(a.h);
  open_and_compile(b, o);
  Inputs in = make_inputs(a.h, 4);
  bind_packed(a.h, in);
  bind_packed(b.h, in);
  ASSERT_EQ(dvr_run_cycle(a.h, 0, nullptr), DVR_OK);
  ASSERT_EQ(dvr_run_cycle(b.h, 0, nullptr), DVR_OK);
  EXPECT_EQ(output_bytes(a.h, "arbiter.trajectory"), output_bytes(b.h, "arbiter.trajectory"));
  EXPECT_EQ(output_bytes(a.h, "choice.topk"), output_bytes(b.h, "choice.topk"));
  // Misaligned, truncated, corrupted.
  dvr_planner* h = nullptr;
  std::memmove(static_cast<char*>(mem) + 1, bytes.data(), bytes.size());
  EXPECT_EQ(dvr_open_memory(static_cast<char*>(mem) + 1, bytes.size(), 1, DVR_API_VERSION, &h),
            DVR_ERR_FORMAT);
  EXPECT_NE(std::string(dvr_last_error()).find("aligned"), std::string::npos) << dvr_last_error();
  std::memcpy(mem, bytes.data(), bytes.size());
  EXPECT_EQ(dvr_open_memory(mem, bytes.size() / 2, 1, DVR_API_VERSION, &h), DVR_ERR_FORMAT);
  static_cast<char*>(mem)[40] ^= 0x40;  // in the metadata, which a checksum covers
  EXPECT_EQ(dvr_open_memory(mem, bytes.size(), 1, DVR_API_VERSION, &h), DVR_ERR_FORMAT);
  EXPECT_NE(std::string(dvr_last_error()).find("(model in memory)"), std::string::npos)
      << dvr_last_error();
  EXPECT_EQ(h, nullptr);
  EXPECT_EQ(dvr_open_memory(nullptr, 10, 1, DVR_API_VERSION, &h), DVR_ERR_INVALID_ARGUMENT);
}

TEST(CApi, AFailedCallLeavesNoResultAndNullArgumentsAreRefused) {
  REQUIRE_MODEL();
  Handle h;
  open_and_compile(h, options(DVR_VLA_OFF, 1));
  Inputs in = make_inputs(h.h, 6);
  bind_packed(h.h, in);
  dvr_result r;
  dvr_result_init(&r);
  dvr_candidate top[2];
  for (dvr_candidate& c : top) dvr_candidate_init(&c);
  size_t n = 0;
  ASSERT_EQ(dvr_run_cycle(h.h, 0, nullptr), DVR_OK);
  ASSERT_EQ(dvr_read_result(h.h, &r), DVR_OK);
  ASSERT_EQ(r.status, DVR_CYCLE_OK);
  // A refused call: the previous cycle's plan must not be read as this one's.
  const dvr_pose bad{std::numeric_limits<double>::infinity(), 0, 0};
  EXPECT_EQ(dvr_run_cycle(h.h, 1, &bad), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_read_result(h.h, &r), DVR_ERR_STATE);
  EXPECT_EQ(dvr_read_topk(h.h, top, 2, &n), DVR_ERR_STATE);
  ASSERT_EQ(dvr_run_cycle(h.h, 2, nullptr), DVR_OK);
  EXPECT_EQ(dvr_read_result(h.h, &r), DVR_OK);
  EXPECT_EQ(r.cycle, 1);  // the refused call was not a cycle

  dvr_options o = options(DVR_VLA_OFF, 1);
  dvr_tensor_info t;
  dvr_tensor_info_init(&t);
  size_t count = 0;
  const char* name = nullptr;
  const void* data = nullptr;
  uint64_t bytes = 0;
  EXPECT_EQ(dvr_compile(nullptr, &o), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_compile(h.h, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_read_result(h.h, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_read_topk(h.h, nullptr, 1, &n), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_read_topk(h.h, top, 2, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_tensor_at(h.h, 0, 0, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_tensor_count(h.h, 0, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_tensor_count(nullptr, 0, &count), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_tensor_find(h.h, 0, nullptr, &t), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_metric_name(h.h, 0, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_metric_name(h.h, 1000, &name), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_bind_image(h.h, nullptr, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_bind_input(h.h, nullptr, in.ego.data(), 128), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_set_input(h.h, "ego_status", nullptr, 128), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_output_data(h.h, "choice.index", nullptr, &bytes), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_output_data(h.h, "no.such.output", &data, &bytes), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_run_cycle(nullptr, 0, nullptr), DVR_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(dvr_open_memory(nullptr, 64, 1, DVR_API_VERSION, nullptr), DVR_ERR_INVALID_ARGUMENT);
  t.struct_size = 3;
  EXPECT_EQ(dvr_tensor_at(h.h, 0, 0, &t), DVR_ERR_ABI);
  top[1].struct_size = sizeof(dvr_candidate) + 4;
  EXPECT_EQ(dvr_read_topk(h.h, top, 2, &n), DVR_ERR_ABI);
  dvr_image im;
  dvr_image_init(&im);
  im.struct_size = sizeof(dvr_image) + 8;
  EXPECT_EQ(dvr_bind_image(h.h, in.images.begin()->first.c_str(), &im), DVR_ERR_ABI);

  // A recompile clears the bindings and the result: with the images and the ego status unbound
  // (zeros), the cycle is refused for its ego status.
  ASSERT_EQ(dvr_compile(h.h, &o), DVR_OK);
  EXPECT_EQ(dvr_read_result(h.h, &r), DVR_ERR_STATE);
  ASSERT_EQ(dvr_run_cycle(h.h, 0, nullptr), DVR_OK);
  ASSERT_EQ(dvr_read_result(h.h, &r), DVR_OK);
  EXPECT_EQ(r.status, DVR_CYCLE_INVALID_INPUT) << r.status_reason;
  // A failed compile leaves the handle uncompiled.
  o.budget_bytes = 4096;
  EXPECT_EQ(dvr_compile(h.h, &o), DVR_ERR_BUDGET);
  EXPECT_EQ(dvr_run_cycle(h.h, 0, nullptr), DVR_ERR_STATE);
  EXPECT_EQ(dvr_tensor_count(h.h, 0, &count), DVR_ERR_STATE);
}

TEST(CApi, TheCppWrapperThrowsWithTheStatusAndMessage) {
  REQUIRE_MODEL();
  api::Planner p;
  try {
    p.open("/nonexistent/x.dvr");
    FAIL() << "expected an exception";
  } catch (const api::Error& e) {
    EXPECT_EQ(e.status(), DVR_ERR_IO);
    EXPECT_NE(std::string(e.what()).find("/nonexistent/x.dvr"), std::string::npos) << e.what();
  }
  p.open(model_path());
  dvr_options o = api::default_options();
  o.vla_rate = DVR_VLA_OFF;
  o.threads = 1;
  p.compile(o);
  EXPECT_GT(p.input_count(), 1u);
  Inputs in = make_inputs(p.handle(), 8);
  for (auto& kv : in.images)
    p.bind_image(kv.first.c_str(),
                 api::rgb_image(kv.second.data(), in.sizes[kv.first].first,
                                in.sizes[kv.first].second));
  p.bind_input("ego_status", in.ego.data(), 128);
  p.run_cycle(0);
  dvr_result r;
  p.read_result(&r);
  EXPECT_EQ(r.status, DVR_CYCLE_OK) << r.status_reason;
  EXPECT_THROW(p.bind_input("ego_status", in.ego.data(), 4), api::Error);
  api::Planner moved = std::move(p);
  EXPECT_FALSE(p.is_open());
  EXPECT_TRUE(moved.is_open());
  // The status-code form of the wrapper (c_api_no_exceptions.cpp, built with -fno-exceptions and
  // linked into this binary beside the throwing form).
  EXPECT_EQ(test::wrapper_open_status("/nonexistent/x.dvr"), DVR_ERR_IO);
  EXPECT_EQ(test::wrapper_open_status(model_path()), DVR_OK);
}

}  // namespace
}  // namespace dvr
