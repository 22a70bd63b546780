// The E2E branch of DiffVLA++ as one static graph, from the hyper-parameters and tensors described
// in weights/E2E.md: preprocessing, the VoVNet backbone and neck per camera, the BEV encoder with
// spatial cross-attention into every camera, the agent and segmentation heads, the planning head
// over the trajectory vocabulary, the scorer, the drivable-area network, the projection filter and
// the choice.
//
// What depends only on the file and the calibration is computed here, once, with the project's own
// kernels (exact variants: the bytes do not depend on the ISA level) and enters the graph as
// constants: the projected pillar anchors (msda_cameras pair tables), the BEV reference points, the
// agents' reference points, the BEV sampling taps of the vocabulary waypoints, and the
// vocabulary-only half of the planning head (t_i = MLP(v_i) and its share of .fuse.fc1, so that at
// run time q_i = fc2(relu(T_i + W_e e)) with T_i = W_t t_i + b).
#include <algorithm>
#include <cctype>
#include <cstring>
#include <map>

#include "graph/builders/builder.h"
#include "graph/ops.h"
#include "kernels/bev_sample/bev_sample.h"
#include "kernels/core/error.h"
#include "kernels/gemm/gemm_f32.h"
#include "kernels/layout/layout.h"
#include "kernels/msda/msda.h"
#include "kernels/registry.h"

namespace dvr {

namespace {

constexpr int64_t kPoses = 8;
constexpr int64_t kEgoStatus = 32;
constexpr int64_t kMaxDim = int64_t{1} << 20;
constexpr double kDepthEps = 1e-5;  // in front of the camera when the depth exceeds it
// (u, v) of a pillar anchor behind a camera that sees the query through another anchor: far
// outside the image, so it samples zeros (dividing by its depth would mirror it into the image).
constexpr double kBehindCameraUv = -10.0;

struct Hyper {
  std::string path;
  std::vector<std::string> cameras;  // E2E cameras, in order
  int64_t in_h = 0, in_w = 0, d = 0;
  float mean[3] = {}, stddev[3] = {};
  std::vector<int64_t> stem_channels, stem_strides;
  std::vector<int64_t> stage_channels, stage_out, stage_layers, stage_blocks, stage_down,
      out_stages;
  int64_t bev_rows = 0, bev_cols = 0;
  float extent = 0;
  int64_t enc_layers = 0, enc_heads = 0, enc_self_points = 0, enc_cross_points = 0, enc_ffn = 0;
  std::vector<float> pillar_z;
  int64_t agents = 0, agent_layers = 0, agent_heads = 0, agent_points = 0, agent_ffn = 0;
  int64_t seg_classes = 0, vocab = 0, plan_heads = 0, plan_ffn = 0;
  std::vector<std::string> metrics;
  std::vector<float> metric_weights;
  int64_t drv_h = 0, drv_w = 0;
  std::vector<int64_t> drv_channels;
  std::string drv_camera;
  float ground_z = 0;
  int64_t topk = 0;
};

[[noreturn]] void bad(const Hyper& h, const std::string& what) {
  throw Error(h.path + ": " + what);
}

void check_range(const Hyper& h, const std::string& key, int64_t v, int64_t lo, int64_t hi) {
  if (v < lo || v > hi)
    bad(h, "diffvla_pp." + key + " = " + std::to_string(v) + " is out of range [" +
               std::to_string(lo) + ", " + std::to_string(hi) + "]");
}

Hyper read_hyper(const ModelFile& m) {
  Hyper h;
  h.path = m.path();
  const std::string k = "diffvla_pp.e2e.";
  auto geti = [&](const std::string& key, int64_t lo, int64_t hi) {
    const int64_t v = m.get_int(k + key);
    check_range(h, "e2e." + key, v, lo, hi);
    return v;
  };
  auto geta = [&](const std::string& key, size_t count, int64_t lo, int64_t hi) {
    std::vector<int64_t> v = m.get_int_array(k + key);
    if (count && v.size() != count)
      bad(h, "diffvla_pp.e2e." + key + " has " + std::to_string(v.size()) + " values, expected " +
                 std::to_string(count));
    for (int64_t x : v) check_range(h, "e2e." + key + "[]", x, lo, hi);
    return v;
  };
  h.cameras = m.get_string_array(k + "cameras");
  if (h.cameras.empty()) bad(h, "diffvla_pp.e2e.cameras is empty");
  const std::vector<int64_t> in = geta("input_size", 2, 1, 1 << 14);
  h.in_h = in[0];
  h.in_w = in[1];
  // On the 0-255 pixel scale (weights/E2E.md).
  const std::vector<float> mean = hyper_floats(m, k + "image_mean", 0, 255),
                           stddev = hyper_floats(m, k + "image_std", 1e-3, 255);
  if (mean.size() != 3 || stddev.size() != 3)
    bad(h, "diffvla_pp.e2e.image_mean and image_std must hold 3 values");
  for (int c = 0; c < 3; ++c) {
    h.mean[c] = mean[c];
    h.stddev[c] = stddev[c];
  }
  h.d = geti("dim", 8, 1 << 14);
  h.stem_channels = geta("backbone.stem_channels", 0, 1, kMaxDim);
  h.stem_strides = geta("backbone.stem_strides", h.stem_channels.size(), 1, 8);
  if (h.stem_channels.empty()) bad(h, "diffvla_pp.e2e.backbone.stem_channels is empty");
  h.stage_channels = geta("backbone.stage_channels", 0, 1, kMaxDim);
  const size_t S = h.stage_channels.size();
  if (S == 0) bad(h, "diffvla_pp.e2e.backbone.stage_channels is empty");
  h.stage_out = geta("backbone.stage_out_channels", S, 1, kMaxDim);
  h.stage_layers = geta("backbone.stage_layers", S, 1, kConcatMaxParts - 1);
  h.stage_blocks = geta("backbone.stage_blocks", S, 1, 1024);
  h.stage_down = geta("backbone.stage_downsample", S, 0, 1);
  h.out_stages = geta("backbone.out_stages", 0, 0, static_cast<int64_t>(S) - 1);
  if (h.out_stages.empty() || h.out_stages.size() > static_cast<size_t>(kMsdaMaxLevels))
    bad(h, "diffvla_pp.e2e.backbone.out_stages must name 1 to " + std::to_string(kMsdaMaxLevels) +
               " stages");
  for (size_t i = 1; i < h.out_stages.size(); ++i)
    if (h.out_stages[i] <= h.out_stages[i - 1])
      bad(h, "diffvla_pp.e2e.backbone.out_stages must increase");
  if (h.cameras.size() * h.out_stages.size() > static_cast<size_t>(kConcatMaxParts))
    bad(h, std::to_string(h.cameras.size()) + " cameras x " + std::to_string(h.out_stages.size()) +
               " levels exceed the " + std::to_string(kConcatMaxParts) +
               " value maps one concatenation takes");
  const std::vector<int64_t> bev = geta("bev.size", 2, 1, 4096);
  h.bev_rows = bev[0];
  h.bev_cols = bev[1];
  h.extent = hyper_float(m, k + "bev.extent_m", 1, 1000);
  h.enc_layers = geti("encoder.layers", 1, 64);
  h.enc_heads = geti("encoder.heads", 1, 64);
  h.enc_self_points = geti("encoder.self_points", 1, kMsdaMaxSamplesPerHead);
  h.enc_cross_points = geti("encoder.cross_points", 1, kMsdaMaxSamplesPerHead);
  h.enc_ffn = geti("encoder.ffn_dim", 1, kMaxDim);
  h.pillar_z = hyper_floats(m, k + "encoder.pillar_z_m", -20, 50);
  if (h.pillar_z.empty() || h.pillar_z.size() > 64)
    bad(h, "diffvla_pp.e2e.encoder.pillar_z_m must hold 1 to 64 heights");
  h.agents = geti("agents.queries", 1, 1 << 16);
  h.agent_layers = geti("agents.layers", 1, 64);
  h.agent_heads = geti("agents.heads", 1, 64);
  h.agent_points = geti("agents.points", 1, kMsdaMaxSamplesPerHead);
  h.agent_ffn = geti("agents.ffn_dim", 1, kMaxDim);
  h.seg_classes = geti("seg.classes", 1, 4096);
  h.vocab = geti("plan.vocab_size", 1, 1 << 20);
  h.plan_heads = geti("plan.heads", 1, 64);
  h.plan_ffn = geti("plan.ffn_dim", 1, kMaxDim);
  h.metrics = m.get_string_array(k + "scorer.metrics");
  h.metric_weights = hyper_floats(m, k + "scorer.weights", -1000, 1000);
  if (h.metrics.empty() || h.metrics.size() > 16 || h.metric_weights.size() != h.metrics.size())
    bad(h,
        "diffvla_pp.e2e.scorer.metrics and scorer.weights must hold the same number (1 to 16) of "
        "entries");
  const std::vector<int64_t> drv = geta("drivable.input_size", 2, 1, 1 << 14);
  h.drv_h = drv[0];
  h.drv_w = drv[1];
  h.drv_channels = geta("drivable.channels", 0, 1, kMaxDim);
  if (h.drv_channels.empty()) bad(h, "diffvla_pp.e2e.drivable.channels is empty");
  h.drv_camera = m.get_string(k + "drivable.camera");
  h.ground_z = hyper_float(m, k + "filter.ground_z_m", -20, 20, 0.0);
  h.topk = m.get_int(k + "topk", 8);
  check_range(h, "e2e.topk", h.topk, 1, std::min<int64_t>(h.vocab, 1024));
  return h;
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

class E2eBuilder {
 public:
  E2eBuilder(const ModelFile& m, const Hyper& h, const Calibration& cal,
             const BuildOptions& options, const KernelTable& kt)
      : m_(m), h_(h), cal_(cal), options_(options), kt_(kt) {}

  Graph build();

 private:
  // Graph helpers -------------------------------------------------------------------------------
  int weight(const std::string& name, const std::vector<int64_t>& shape,
             const std::string& layout = "row_major") {
    auto it = weights_.find(name);
    if (it != weights_.end()) return it->second;
    const int id = add_checked_weight(g_, m_, name, DType::f32, shape, layout);
    weights_[name] = id;
    return id;
  }
  const float* weight_data(const std::string& name) const {
    return static_cast<const float*>(g_.tensor(weights_.at(name)).data);
  }
  // Adds a node and infers its shapes at once, so that the builder can read them.
  int node(const std::string& op, const std::string& name, std::vector<int> inputs,
           std::map<std::string, Attr> attrs = {}, int outputs = 1) {
    const int out = g_.add_node(op, name, std::move(inputs), std::move(attrs), outputs);
    op_def(op).infer(g_.nodes().back(), g_);
    return out;
  }
  const std::vector<int64_t>& shape(int t) const { return g_.tensor(t).shape; }
  static std::string at(const std::string& scope, const std::string& name) {
    return scope.empty() ? name : scope + "/" + name;
  }
  int linear(int x, const std::string& p, int64_t in, int64_t out, bool relu,
             const std::string& scope = "") {
    const int w = weight(p + ".weight", {out, in}, "gemm_f32_nr16");
    const int b = weight(p + ".bias", {out});
    return node("linear", at(scope, p), {x, w, b}, {{"act", attr_str(relu ? "relu" : "none")}});
  }
  int mlp2(int x, const std::string& p, int64_t in, int64_t hidden, int64_t out,
           const std::string& scope = "") {
    return linear(linear(x, p + ".fc1", in, hidden, true, scope), p + ".fc2", hidden, out, false,
                  scope);
  }
  int conv(int x, const std::string& p, int64_t cin, int64_t cout, int64_t k, int64_t stride,
           bool relu, const std::string& scope = "") {
    const int w = weight(p + ".weight", {cout, cin, k, k}, "conv2d_f32");
    const int b = weight(p + ".bias", {cout});
    return node("conv2d", at(scope, p), {x, w, b},
                {{"kernel", attr_int(k)},
                 {"stride", attr_int(stride)},
                 {"pad", attr_int(k / 2)},
                 {"act", attr_str(relu ? "relu" : "none")}});
  }
  int layer_norm(int x, const std::string& p) {
    return node("layer_norm", p, {x, weight(p + ".weight", {h_.d}), weight(p + ".bias", {h_.d})},
                {{"eps", attr_float(1e-5)}});
  }
  // x = LN(x + y)
  int residual_norm(int x, int y, const std::string& norm) {
    return layer_norm(node("add", norm + ".residual", {x, y}), norm);
  }
  int softmax(int x, int64_t group, const std::string& name) {
    return node("softmax", name, {x}, {{"group", attr_int(group)}});
  }

  // Plan-time computation with the session's exact kernels ---------------------------------------
  std::vector<float> gemm(const float* A, int64_t M, int64_t K, const float* W_packed, int64_t N,
                          const float* bias, bool relu) const {
    std::vector<float> C(static_cast<size_t>(M * N));
    std::vector<float> scratch(gemm_f32_scratch_bytes(M, N, K, 1) / sizeof(float) + 16);
    GemmF32Args a;
    a.M = M;
    a.N = N;
    a.K = K;
    a.A = A;
    a.lda = K;
    a.W_packed = W_packed;
    a.bias = bias;
    a.C = C.data();
    a.ldc = N;
    a.act = relu ? GemmAct::relu : GemmAct::none;
    a.scratch = scratch.data();
    kt_.gemm_f32(a, {0, 1});
    return C;
  }
  std::vector<float> linear_now(const std::vector<float>& x, int64_t M, const std::string& p,
                                int64_t in, int64_t out, bool relu) {
    weight(p + ".weight", {out, in}, "gemm_f32_nr16");
    weight(p + ".bias", {out});
    return gemm(x.data(), M, in, weight_data(p + ".weight"), out, weight_data(p + ".bias"), relu);
  }

  // Parts ---------------------------------------------------------------------------------------
  std::vector<int> backbone_and_neck(int image, size_t cam,
                                     std::vector<std::pair<int64_t, int64_t>>* levels);
  int encoder(int values, const std::vector<std::pair<int64_t, int64_t>>& levels);
  int agents(int bev);
  void planning(int bev, int agent_features, int ego_status, int* traj_pred, int* scores, int* rank);
  int drivable(int image);
  void add_camera_pairs();

  const ModelFile& m_;
  const Hyper& h_;
  const Calibration& cal_;
  const BuildOptions& options_;
  const KernelTable& kt_;
  Graph g_;
  std::map<std::string, int> weights_;
  int mean_std_ = -1;
  int pairs_begin_ = -1, pairs_camera_ = -1, pairs_ref_ = -1;
};

// Backbone (VoVNet, eSE) and neck of one camera; returns its level maps [1, H_l, W_l, d].
std::vector<int> E2eBuilder::backbone_and_neck(int image, size_t cam,
                                               std::vector<std::pair<int64_t, int64_t>>* levels) {
  const std::string scope = h_.cameras[cam];
  int x = node("resize_normalize", at(scope, "e2e.preprocess"), {image, mean_std_},
               {{"out_h", attr_int(h_.in_h)}, {"out_w", attr_int(h_.in_w)}});
  if (options_.expose_intermediates) g_.mark_output(x, "input." + scope);
  int64_t c = 3;
  for (size_t i = 0; i < h_.stem_channels.size(); ++i) {
    x = conv(x, "e2e.backbone.stem." + std::to_string(i), c, h_.stem_channels[i], 3,
             h_.stem_strides[i], true, scope);
    c = h_.stem_channels[i];
  }
  std::vector<int> stage_maps;
  for (size_t s = 0; s < h_.stage_channels.size(); ++s) {
    for (int64_t b = 0; b < h_.stage_blocks[s]; ++b) {
      const std::string p =
          "e2e.backbone.stages." + std::to_string(s) + ".blocks." + std::to_string(b);
      if (b == 0 && h_.stage_down[s])
        x = node("max_pool", at(scope, p + ".pool"), {x},
                 {{"kernel", attr_int(3)}, {"stride", attr_int(2)}, {"ceil", attr_int(1)}});
      std::vector<int> parts = {x};
      int y = x;
      int64_t cy = c;
      for (int64_t j = 0; j < h_.stage_layers[s]; ++j) {
        y = conv(y, p + ".layers." + std::to_string(j), cy, h_.stage_channels[s], 3, 1, true,
                 scope);
        cy = h_.stage_channels[s];
        parts.push_back(y);
      }
      const int cat = node("concat", at(scope, p + ".cat"), parts, {{"outer_dims", attr_int(3)}});
      const int64_t out = h_.stage_out[s];
      int z = conv(cat, p + ".concat", c + h_.stage_layers[s] * h_.stage_channels[s], out, 1, 1,
                   true, scope);
      const int pooled = node("global_avg_pool", at(scope, p + ".avgpool"), {z});
      const int gate = conv(pooled, p + ".ese", out, out, 1, 1, false, scope);
      if (b > 0 && c != out)
        bad(h_, p + ": the identity needs " + std::to_string(c) + " == " + std::to_string(out) +
                    " channels");
      std::vector<int> gate_in = {z, gate};
      if (b > 0) gate_in.push_back(x);
      x = node("channel_gate", at(scope, p + ".gate"), gate_in);
      c = out;
    }
    stage_maps.push_back(x);
  }
  std::vector<int> maps;
  levels->clear();
  for (size_t l = 0; l < h_.out_stages.size(); ++l) {
    const int64_t s = h_.out_stages[l];
    const std::string p = "e2e.neck." + std::to_string(l);
    int f = conv(stage_maps[static_cast<size_t>(s)], p + ".lateral",
                 h_.stage_out[static_cast<size_t>(s)], h_.d, 1, 1, false, scope);
    f = conv(f, p + ".smooth", h_.d, h_.d, 3, 1, false, scope);
    const int level_embed =
        weight("e2e.neck.level_embed", {static_cast<int64_t>(h_.out_stages.size()), h_.d});
    const int camera_embed =
        weight("e2e.neck.camera_embed", {static_cast<int64_t>(h_.cameras.size()), h_.d});
    f = node("add_rows", at(scope, p + ".embed"), {f, level_embed, camera_embed},
             {{"row", attr_int(static_cast<int64_t>(l))},
              {"row2", attr_int(static_cast<int64_t>(cam))}});
    levels->emplace_back(shape(f)[1], shape(f)[2]);
    maps.push_back(f);
  }
  return maps;
}

// The pair tables of spatial cross-attention: pillar anchors of every BEV query projected into
// every E2E camera (cell centres and projections in double precision from the f32 calibration,
// rounded to f32 once).
void E2eBuilder::add_camera_pairs() {
  const int64_t R = h_.bev_rows, C = h_.bev_cols, Q = R * C;
  const int32_t N = static_cast<int32_t>(h_.cameras.size()),
                Z = static_cast<int32_t>(h_.pillar_z.size());
  std::vector<uint8_t> visible(static_cast<size_t>(N * Q * Z));
  std::vector<float> ref(static_cast<size_t>(N * Q * Z * 2));
  const double e = h_.extent;
  for (int32_t n = 0; n < N; ++n) {
    const CameraCalibration& cam = *cal_.find(h_.cameras[static_cast<size_t>(n)]);
    for (int64_t r = 0; r < R; ++r) {
      for (int64_t c = 0; c < C; ++c) {
        const double p[2] = {
            -e + (2 * e / static_cast<double>(C)) * (static_cast<double>(c) + 0.5),
            -e + (2 * e / static_cast<double>(R)) * (static_cast<double>(r) + 0.5)};
        for (int32_t z = 0; z < Z; ++z) {
          const double d[3] = {p[0] - cam.t_c2e[0], p[1] - cam.t_c2e[1],
                               h_.pillar_z[static_cast<size_t>(z)] - cam.t_c2e[2]};
          double pc[3], kp[3];
          for (int j = 0; j < 3; ++j)
            pc[j] = cam.R_c2e[j] * d[0] + cam.R_c2e[3 + j] * d[1] + cam.R_c2e[6 + j] * d[2];
          for (int i = 0; i < 3; ++i)
            kp[i] = cam.K[3 * i] * pc[0] + cam.K[3 * i + 1] * pc[1] + cam.K[3 * i + 2] * pc[2];
          const bool front = pc[2] > kDepthEps;
          const double u = front ? kp[0] / kp[2] / static_cast<double>(cam.width) : kBehindCameraUv;
          const double v =
              front ? kp[1] / kp[2] / static_cast<double>(cam.height) : kBehindCameraUv;
          const size_t at = static_cast<size_t>((n * Q + r * C + c) * Z + z);
          visible[at] = front && u >= 0 && u <= 1 && v >= 0 && v <= 1;
          ref[2 * at] = static_cast<float>(u);
          ref[2 * at + 1] = static_cast<float>(v);
        }
      }
    }
  }
  const int64_t pairs = msda_camera_pairs_count(Q, N, Z, visible.data());
  std::vector<int32_t> begin(static_cast<size_t>(Q + 1)), camera(static_cast<size_t>(pairs));
  std::vector<float> pair_ref(static_cast<size_t>(pairs * Z * 2));
  msda_camera_pairs_build(Q, N, Z, visible.data(), ref.data(), begin.data(), camera.data(),
                          pair_ref.data());
  pairs_begin_ =
      g_.add_constant("e2e.encoder.pairs.query_begin", DType::i32, {Q + 1}, as_bytes(begin));
  pairs_camera_ =
      g_.add_constant("e2e.encoder.pairs.camera", DType::i32, {pairs}, as_bytes(camera));
  pairs_ref_ =
      g_.add_constant("e2e.encoder.pairs.ref", DType::f32, {pairs, Z, 2}, as_bytes(pair_ref));
}

int E2eBuilder::encoder(int values, const std::vector<std::pair<int64_t, int64_t>>& levels) {
  const int64_t R = h_.bev_rows, C = h_.bev_cols, Q = R * C, d = h_.d, H = h_.enc_heads;
  const int64_t L = static_cast<int64_t>(levels.size());
  std::vector<float> ref_self(static_cast<size_t>(Q * 2));
  for (int64_t r = 0; r < R; ++r)
    for (int64_t c = 0; c < C; ++c) {
      ref_self[static_cast<size_t>(2 * (r * C + c))] =
          (static_cast<float>(c) + 0.5f) / static_cast<float>(C);
      ref_self[static_cast<size_t>(2 * (r * C + c) + 1)] =
          (static_cast<float>(r) + 0.5f) / static_cast<float>(R);
    }
  const int ref =
      g_.add_constant("e2e.encoder.reference_points", DType::f32, {Q, 2}, as_bytes(ref_self));
  add_camera_pairs();
  std::vector<int64_t> level_attr;
  for (const auto& lv : levels) {
    level_attr.push_back(lv.first);
    level_attr.push_back(lv.second);
  }
  int x = weight("e2e.bev.queries", {Q, d});
  const int pos = weight("e2e.bev.pos", {Q, d});
  for (int64_t i = 0; i < h_.enc_layers; ++i) {
    const std::string p = "e2e.encoder.layers." + std::to_string(i);
    // Self deformable attention over the BEV.
    {
      const std::string a = p + ".self_attn";
      const int64_t P = h_.enc_self_points;
      const std::map<std::string, Attr> geo = {
          {"heads", attr_int(H)}, {"points", attr_int(P)}, {"levels", attr_ints({R, C})}};
      const int qp = node("add", a + ".query_pos", {x, pos});
      const int v = linear(x, a + ".value_proj", d, d, false);
      const int off = linear(qp, a + ".sampling_offsets", d, H * P * 2, false);
      const int w =
          softmax(linear(qp, a + ".attention_weights", d, H * P, false), P, a + ".softmax");
      const int loc = node("sampling_locations", a + ".locations", {off, ref}, geo);
      const int s = node("msda", a + ".msda", {v, loc, w}, geo);
      x = residual_norm(x, linear(s, a + ".output_proj", d, d, false), p + ".norm1");
    }
    // Spatial cross-attention into every camera.
    {
      const std::string a = p + ".cross_attn";
      const int64_t P = h_.enc_cross_points;
      const std::map<std::string, Attr> geo = {
          {"heads", attr_int(H)}, {"points", attr_int(P)}, {"levels", attr_ints(level_attr)}};
      const int qp = node("add", a + ".query_pos", {x, pos});
      const int off = node("sampling_locations", a + ".offsets",
                           {linear(qp, a + ".sampling_offsets", d, H * L * P * 2, false)}, geo);
      const int w =
          softmax(linear(qp, a + ".attention_weights", d, H * L * P, false), L * P, a + ".softmax");
      const int v = linear(values, a + ".value_proj", d, d, false);
      const int s = node("msda_cameras", a + ".msda",
                         {v, pairs_begin_, pairs_camera_, pairs_ref_, off, w}, geo);
      x = residual_norm(x, linear(s, a + ".output_proj", d, d, false), p + ".norm2");
    }
    x = residual_norm(x, mlp2(x, p + ".ffn", d, h_.enc_ffn, d), p + ".norm3");
  }
  const int bev = node("reshape", "e2e.bev", {x}, {{"shape", attr_ints({R, C, d})}});
  g_.mark_output(bev, "bev");
  return bev;
}

int E2eBuilder::agents(int bev) {
  const int64_t A = h_.agents, d = h_.d, H = h_.agent_heads, P = h_.agent_points;
  const int64_t R = h_.bev_rows, C = h_.bev_cols;
  const int query = weight("e2e.agents.query", {A, d});
  const int query_pos = weight("e2e.agents.query_pos", {A, d});
  // Reference points: sigmoid(ref_point(query_pos)), from weights alone.
  std::vector<float> ref =
      linear_now(std::vector<float>(weight_data("e2e.agents.query_pos"),
                                    weight_data("e2e.agents.query_pos") + A * d),
                 A, "e2e.agents.ref_point", d, 2, false);
  ActivationArgs sig{static_cast<int64_t>(ref.size()), ref.data(), ref.data(), Activation::sigmoid};
  kt_.activation(sig, {0, 1});
  const int ref_points =
      g_.add_constant("e2e.agents.reference_points", DType::f32, {A, 2}, as_bytes(ref));
  const std::map<std::string, Attr> geo = {
      {"heads", attr_int(H)}, {"points", attr_int(P)}, {"levels", attr_ints({R, C})}};
  int x = query;
  for (int64_t i = 0; i < h_.agent_layers; ++i) {
    const std::string p = "e2e.agents.layers." + std::to_string(i);
    {
      const std::string a = p + ".self_attn";
      const int qk = node("add", a + ".query_pos", {x, query_pos});
      const int q = linear(qk, a + ".q_proj", d, d, false);
      const int k = linear(qk, a + ".k_proj", d, d, false);
      const int v = linear(x, a + ".v_proj", d, d, false);
      const int o = node("mha", a + ".attention", {q, k, v}, {{"heads", attr_int(H)}});
      x = residual_norm(x, linear(o, a + ".out_proj", d, d, false), p + ".norm1");
    }
    {
      const std::string a = p + ".cross_attn";
      const int qp = node("add", a + ".query_pos", {x, query_pos});
      const int off = linear(qp, a + ".sampling_offsets", d, H * P * 2, false);
      const int w =
          softmax(linear(qp, a + ".attention_weights", d, H * P, false), P, a + ".softmax");
      const int loc = node("sampling_locations", a + ".locations", {off, ref_points}, geo);
      const int v = linear(bev, a + ".value_proj", d, d, false);
      const int s = node("msda", a + ".msda", {v, loc, w}, geo);
      x = residual_norm(x, linear(s, a + ".output_proj", d, d, false), p + ".norm2");
    }
    x = residual_norm(x, mlp2(x, p + ".ffn", d, h_.agent_ffn, d), p + ".norm3");
  }
  g_.mark_output(mlp2(x, "e2e.agents.box", d, d, 5), "agent_boxes");
  g_.mark_output(linear(x, "e2e.agents.validity", d, 1, false), "agent_logits");
  return x;
}

void E2eBuilder::planning(int bev, int agent_features, int ego_status, int* traj_pred, int* scores_out, int* rank) {
  const int64_t V = h_.vocab, d = h_.d, W = kPoses * 3;
  const int vocab = weight("e2e.plan.vocabulary", {V, kPoses, 3});
  const float* v = weight_data("e2e.plan.vocabulary");
  // The vocabulary-only half: t_i, then T_i = W_t t_i + b (fuse.fc1 over the t_i inputs).
  const std::vector<float> t =
      linear_now(linear_now(std::vector<float>(v, v + V * W), V, "e2e.plan.traj.fc1", W, d, true),
                 V, "e2e.plan.traj.fc2", d, d, false);
  weight("e2e.plan.fuse.fc1.weight", {d, 2 * d}, "gemm_f32_nr16");
  weight("e2e.plan.fuse.fc1.bias", {d});
  const float* fuse1 = weight_data("e2e.plan.fuse.fc1.weight");
  const std::vector<float> w_t = packed_rows(fuse1, 2 * d, d, 0, d);
  const std::vector<float> T =
      gemm(t.data(), V, d, w_t.data(), d, weight_data("e2e.plan.fuse.fc1.bias"), false);
  const int traj_term =
      g_.add_constant("e2e.plan.fuse.fc1.vocab_term", DType::f32, {V, d}, as_bytes(T));
  const int w_ego =
      g_.add_constant("e2e.plan.fuse.fc1.ego_weight", DType::f32, {d, d},
                      as_bytes(packed_rows(fuse1, 2 * d, d, d, 2 * d)), "gemm_f32_nr16");
  // The ego half at run time.
  const int e = mlp2(ego_status, "e2e.plan.ego", kEgoStatus, d, d);
  const int u = node("linear", "e2e.plan.fuse.fc1.ego", {e, w_ego});
  const int fused =
      node("add_rows", "e2e.plan.fuse.fc1", {traj_term, u}, {{"act", attr_str("relu")}});
  int q = linear(fused, "e2e.plan.fuse.fc2", d, d, false);

  // BEV features at the waypoints, pooled with query-conditioned weights.
  std::vector<float> xy(static_cast<size_t>(V * kPoses * 2));
  for (int64_t n = 0; n < V * kPoses; ++n) {
    xy[static_cast<size_t>(2 * n)] = v[3 * n];
    xy[static_cast<size_t>(2 * n + 1)] = v[3 * n + 1];
  }
  std::vector<BevSampleTableEntry> table(static_cast<size_t>(V * kPoses));
  bev_sample_table_build(static_cast<int32_t>(h_.bev_rows), static_cast<int32_t>(h_.bev_cols),
                         h_.extent, V * kPoses, xy.data(), table.data());
  const int taps = g_.add_constant("e2e.plan.bev_sample_table", DType::u8,
                                   {V * kPoses, static_cast<int64_t>(sizeof(BevSampleTableEntry))},
                                   as_bytes(table));
  const int value = conv(bev, "e2e.plan.bev_value", d, d, 3, 1, true);
  const int a =
      softmax(linear(q, "e2e.plan.pool_logits", d, kPoses, false), kPoses, "e2e.plan.pool_softmax");
  const int pooled = node("bev_waypoint_pool", "e2e.plan.pool", {a, value, taps});
  q = residual_norm(q, linear(pooled, "e2e.plan.pool_out", d, d, false), "e2e.plan.pool_norm");

  // Cross-attention to the agents, FFN.
  {
    const std::string p = "e2e.plan.cross_attn";
    const int qq = linear(q, p + ".q_proj", d, d, false);
    const int k = linear(agent_features, p + ".k_proj", d, d, false);
    const int vv = linear(agent_features, p + ".v_proj", d, d, false);
    const int o = node("mha", p + ".attention", {qq, k, vv}, {{"heads", attr_int(h_.plan_heads)}});
    q = residual_norm(q, linear(o, p + ".out_proj", d, d, false), "e2e.plan.norm1");
  }
  const int f = residual_norm(q, mlp2(q, "e2e.plan.ffn", d, h_.plan_ffn, d), "e2e.plan.norm2");
  g_.mark_output(f, "plan_features");

  const int offsets = mlp2(f, "e2e.plan.offset", d, d, W);
  *traj_pred = node("traj_offset", "e2e.plan.traj_pred", {vocab, offsets});
  g_.mark_output(*traj_pred, "traj_pred");

  // Scorer.
  std::vector<int> inputs = {g_.add_constant("e2e.scorer.weights", DType::f32,
                                             {static_cast<int64_t>(h_.metric_weights.size())},
                                             as_bytes(h_.metric_weights))};
  std::vector<int64_t> kinds;
  for (const std::string& metric : h_.metrics) {
    const std::string name = lower(metric), p = "e2e.scorer." + name;
    const bool ternary = name == "nc" || name == "ddc";
    const bool sigmoid =
        name == "dac" || name == "tlc" || name == "ttc" || name == "lk" || name == "hc";
    if (!ternary && !sigmoid && name != "ep") bad(h_, "unknown scorer metric '" + metric + "'");
    int s = mlp2(f, p, d, d, ternary ? 3 : 1);
    if (ternary) s = softmax(s, 3, p + ".softmax");
    if (sigmoid) s = node("activation", p + ".sigmoid", {s}, {{"act", attr_str("sigmoid")}});
    inputs.push_back(s);
    kinds.push_back(ternary ? 0 : 1);
  }
  const int scores = node("scorer_combine", "e2e.scorer", inputs, {{"kinds", attr_ints(kinds)}}, 2);
  g_.mark_output(scores, "scores");
  *scores_out = scores;
  *rank = g_.nodes().back().outputs[1];
  g_.mark_output(*rank, "rank_score");
}

int E2eBuilder::drivable(int image) {
  int x = node("resize_normalize", "e2e.drivable.preprocess", {image, mean_std_},
               {{"out_h", attr_int(h_.drv_h)}, {"out_w", attr_int(h_.drv_w)}});
  if (options_.expose_intermediates) g_.mark_output(x, "drivable_input");
  const std::vector<int64_t>& ch = h_.drv_channels;
  int64_t c = 3;
  for (size_t j = 0; j < ch.size(); ++j) {
    x = conv(x, "e2e.drivable.enc." + std::to_string(j), c, ch[j], 3, 2, true);
    c = ch[j];
  }
  for (size_t j = ch.size(); j-- > 0;) {
    x = node("upsample_nearest2x", "e2e.drivable.dec." + std::to_string(j) + ".up", {x});
    x = conv(x, "e2e.drivable.dec." + std::to_string(j), ch[j], j ? ch[j - 1] : ch[0], 3, 1, true);
  }
  x = conv(x, "e2e.drivable.head", ch[0], 1, 1, 1, false);
  if (shape(x)[1] != h_.drv_h || shape(x)[2] != h_.drv_w)
    bad(h_, "the drivable-area network maps " + std::to_string(h_.drv_h) + " x " +
                std::to_string(h_.drv_w) + " inputs to " + shape_str(shape(x)) +
                " (its input size must be a multiple of 2^" + std::to_string(ch.size()) + ")");
  x = node("reshape", "e2e.drivable.logits", {x}, {{"shape", attr_ints({h_.drv_h, h_.drv_w})}});
  g_.mark_output(x, "drivable_logits");
  return x;
}

Graph E2eBuilder::build() {
  const int32_t N = static_cast<int32_t>(h_.cameras.size());
  std::vector<std::string> image_cameras = h_.cameras;
  if (!options_.drivable_mask_size &&
      std::find(image_cameras.begin(), image_cameras.end(), h_.drv_camera) == image_cameras.end())
    image_cameras.push_back(h_.drv_camera);
  if (!cal_.find(h_.drv_camera))
    bad(h_, "the calibration has no camera '" + h_.drv_camera + "', the drivable-area camera");
  std::map<std::string, int> images;
  for (const std::string& name : image_cameras) {
    const CameraCalibration* cam = cal_.find(name);
    if (!cam) bad(h_, "the calibration has no camera '" + name + "', which the E2E branch uses");
    if (cam->width <= 0 || cam->height <= 0 || cam->width > (1 << 15) || cam->height > (1 << 15))
      bad(h_, "camera '" + name + "' has image size " + std::to_string(cam->width) + " x " +
                  std::to_string(cam->height));
    images[name] = g_.add_input("image." + name, DType::u8, {cam->height, cam->width, 3});
  }
  const int ego_status = g_.add_input("ego_status", DType::f32, {kEgoStatus});
  const std::vector<float> mean_std = {h_.mean[0],   h_.mean[1],   h_.mean[2],
                                       h_.stddev[0], h_.stddev[1], h_.stddev[2]};
  mean_std_ = g_.add_constant("e2e.image_mean_std", DType::f32, {2, 3}, as_bytes(mean_std));

  // Per camera: backbone and neck; then every camera's level maps as one [N, S, d] value tensor.
  std::vector<int> maps;
  std::vector<std::pair<int64_t, int64_t>> levels;
  for (int32_t n = 0; n < N; ++n) {
    std::vector<std::pair<int64_t, int64_t>> cam_levels;
    for (int f : backbone_and_neck(images[h_.cameras[static_cast<size_t>(n)]],
                                   static_cast<size_t>(n), &cam_levels))
      maps.push_back(f);
    if (n > 0 && cam_levels != levels) bad(h_, "cameras give different feature map sizes");
    levels = cam_levels;
  }
  int64_t S = 0;
  for (const auto& lv : levels) S += lv.first * lv.second;
  const int values = node("concat", "e2e.neck.values", maps,
                          {{"outer_dims", attr_int(0)}, {"shape", attr_ints({N, S, h_.d})}});
  if (options_.expose_intermediates) g_.mark_output(values, "neck_values");

  const int bev = encoder(values, levels);
  const int agent_features = agents(bev);
  if (options_.expose_intermediates) g_.mark_output(agent_features, "agent_features");
  g_.mark_output(conv(conv(bev, "e2e.seg.conv1", h_.d, h_.d, 3, 1, true), "e2e.seg.conv2", h_.d,
                      h_.seg_classes, 1, 1, false),
                 "seg_logits");
  int traj_pred = -1, scores = -1, rank = -1;
  planning(bev, agent_features, ego_status, &traj_pred, &scores, &rank);
  int mask = -1;
  if (options_.drivable_mask_size) {
    const auto [mh, mw] = *options_.drivable_mask_size;
    if (mh <= 0 || mw <= 0 || mh > (1 << 15) || mw > (1 << 15))
      bad(h_, "drivable mask size " + std::to_string(mh) + " x " + std::to_string(mw) +
                  " is out of range");
    mask = g_.add_input("drivable_mask", DType::u8, {mh, mw});
  } else {
    mask = drivable(images[h_.drv_camera]);
  }

  // Projection filter and choice.
  const CameraCalibration& dc = *cal_.find(h_.drv_camera);
  std::vector<float> camera(dc.K, dc.K + 9);
  camera.insert(camera.end(), dc.R_c2e, dc.R_c2e + 9);
  camera.insert(camera.end(), dc.t_c2e, dc.t_c2e + 3);
  camera.push_back(static_cast<float>(dc.width));
  camera.push_back(static_cast<float>(dc.height));
  const int cam = g_.add_constant("e2e.filter.camera", DType::f32,
                                  {static_cast<int64_t>(camera.size())}, as_bytes(camera));
  const int keep = node("projection_filter", "e2e.filter", {traj_pred, mask, cam},
                        {{"ground_z", attr_float(h_.ground_z)}}, 2);
  const int informative = g_.nodes().back().outputs[1];
  g_.mark_output(keep, "filter.keep");
  node("choose_candidate", "e2e.choice", {rank, keep, traj_pred, scores, informative},
       {{"topk", attr_int(h_.topk)}}, 7);
  const std::vector<int> outs = g_.nodes().back().outputs;
  const char* names[] = {"choice.index",  "choice.trajectory",  "choice.score", "filter.counts",
                         "filter.all_dropped", "choice.topk", "choice.status"};
  for (size_t i = 0; i < outs.size(); ++i) g_.mark_output(outs[i], names[i]);
  return std::move(g_);
}

}  // namespace

Calibration calibration_from_model(const ModelFile& m) {
  const std::string k = "diffvla_pp.cameras.";
  const std::vector<std::string>& names = m.get_string_array(k + "names");
  const std::vector<int64_t> size = m.get_int_array(k + "image_size");
  const std::vector<double> K = m.get_float_array(k + "intrinsics");
  const std::vector<double> R = m.get_float_array(k + "rotation_c2e");
  const std::vector<double> t = m.get_float_array(k + "translation_c2e");
  const size_t n = names.size();
  if (size.size() != 2 * n || K.size() != 9 * n || R.size() != 9 * n || t.size() != 3 * n)
    throw Error(m.path() + ": diffvla_pp.cameras.* hold " + std::to_string(size.size()) + ", " +
                std::to_string(K.size()) + ", " + std::to_string(R.size()) + ", " +
                std::to_string(t.size()) + " values for " + std::to_string(n) +
                " cameras (expected 2, 9, 9 and 3 per camera)");
  Calibration cal;
  for (size_t i = 0; i < n; ++i) {
    CameraCalibration c;
    c.name = names[i];
    c.width = size[2 * i];
    c.height = size[2 * i + 1];
    for (int j = 0; j < 9; ++j) {
      c.K[j] = static_cast<float>(K[9 * i + j]);
      c.R_c2e[j] = static_cast<float>(R[9 * i + j]);
    }
    for (int j = 0; j < 3; ++j) c.t_c2e[j] = static_cast<float>(t[3 * i + j]);
    cal.cameras.push_back(c);
  }
  validate_calibration(cal, m.path() + ": diffvla_pp.cameras");
  return cal;
}

Graph build_e2e(const ModelFile& model, const BuildOptions& options) {
  const Hyper h = read_hyper(model);
  const Calibration cal =
      options.calibration ? *options.calibration : calibration_from_model(model);
  E2eBuilder b(model, h, cal, options, kernel_table(options.level, Profile::exact));
  return b.build();
}

}  // namespace dvr
