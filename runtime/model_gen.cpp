#include "runtime/model_gen.h"

#include <algorithm>
#include <cctype>
#include <cmath>

#include "kernels/conv/conv2d_f32.h"
#include "kernels/core/error.h"
#include "kernels/gemm/gemm_f32.h"
#include "weights/model_file.h"

namespace dvr {

uint64_t SplitMix64::next() {
  uint64_t z = (s_ += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

float SplitMix64::uniform(float lo, float hi) {
  const float u = static_cast<float>(next() >> 40) * (1.0f / 16777216.0f);  // 24 bits
  return lo + (hi - lo) * u;
}

namespace {

struct MlpShape {
  int64_t rows, input_dim, output_dim;
  std::vector<int64_t> hidden;
};

void write_mlp(const std::string& config, const MlpShape& s, const std::string& path, uint64_t seed) {
  ModelWriter w;
  w.set_string("general.name", config);
  w.set_string("diffvla_pp.config", config);
  w.set_string("diffvla_pp.graph", "mlp");
  w.set_i64("diffvla_pp.mlp.rows", s.rows);
  w.set_i64("diffvla_pp.mlp.input_dim", s.input_dim);
  w.set_i64("diffvla_pp.mlp.output_dim", s.output_dim);
  w.set_i64_array("diffvla_pp.mlp.hidden_dims", s.hidden);
  w.set_i64("diffvla_pp.seed", static_cast<int64_t>(seed));
  std::vector<int64_t> dims = {s.input_dim};
  dims.insert(dims.end(), s.hidden.begin(), s.hidden.end());
  dims.push_back(s.output_dim);
  SplitMix64 rng(seed);
  for (size_t i = 0; i + 1 < dims.size(); ++i) {
    const int64_t K = dims[i], N = dims[i + 1];
    // PyTorch's default Linear initialisation range.
    const float bound = 1.0f / std::sqrt(static_cast<float>(K));
    std::vector<float> weight(static_cast<size_t>(N * K)), bias(static_cast<size_t>(N));
    for (float& v : weight) v = rng.uniform(-bound, bound);
    for (float& v : bias) v = rng.uniform(-bound, bound);
    std::vector<float> packed(static_cast<size_t>(gemm_f32_packed_size(K, N)));
    gemm_f32_pack_linear(weight.data(), N, K, packed.data());
    const std::string p = "mlp.layers." + std::to_string(i);
    w.add_tensor(p + ".weight", DType::f32, {N, K}, packed.data(), packed.size() * 4, "gemm_f32_nr16");
    w.add_tensor(p + ".bias", DType::f32, {N}, bias.data(), bias.size() * 4);
  }
  w.write(path);
}

// E2E branch (weights/E2E.md) ------------------------------------------------------------------

struct RigCamera {
  const char* name;
  double yaw_deg, pitch_down_deg, position[3], focal_px;
};

// A NAVSIM-like roof ring around the rear axle, native 1920 x 1080, principal point (960, 560).
const RigCamera kRig[] = {
    {"CAM_F0", 0.0, 1.5, {1.80, 0.00, 1.75}, 1371.0},
    {"CAM_L0", 55.0, 1.0, {1.62, 0.48, 1.72}, 1371.0},
    {"CAM_L1", 90.0, 1.0, {0.95, 0.84, 1.70}, 1371.0},
    {"CAM_L2", 125.0, 1.0, {0.10, 0.76, 1.68}, 1371.0},
    {"CAM_R0", -55.0, 1.0, {1.62, -0.48, 1.72}, 1371.0},
    {"CAM_R1", -90.0, 1.0, {0.95, -0.84, 1.70}, 1371.0},
    {"CAM_R2", -125.0, 1.0, {0.10, -0.76, 1.68}, 1371.0},
    {"CAM_B0", 180.0, 2.0, {-0.92, 0.00, 1.80}, 806.0},
};

struct E2eShape {
  std::vector<std::string> cameras;
  int64_t image_w = 0, image_h = 0;  // native size of every camera
  int64_t in_h = 0, in_w = 0, dim = 0;
  std::vector<int64_t> stem_channels, stem_strides, stage_channels, stage_out, stage_layers;
  std::vector<int64_t> stage_blocks, stage_down, out_stages;
  int64_t bev = 0, enc_layers = 0, enc_heads = 0, enc_self_points = 0, enc_cross_points = 0;
  int64_t enc_ffn = 0;
  std::vector<float> pillar_z;
  int64_t agents = 0, agent_layers = 0, agent_heads = 0, agent_points = 0, agent_ffn = 0;
  int64_t classes = 0, vocab = 0, plan_heads = 0, plan_ffn = 0;
  int64_t drv_h = 0, drv_w = 0;
  std::vector<int64_t> drv_channels;
};

class E2eWriter {
 public:
  E2eWriter(ModelWriter& w, uint64_t seed) : w_(w), rng_(seed) {}
  void tensor(const std::string& name, const std::vector<int64_t>& shape, float lo, float hi) {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    std::vector<float> v(static_cast<size_t>(n));
    for (float& x : v) x = rng_.uniform(lo, hi);
    w_.add_tensor(name, DType::f32, shape, v.data(), v.size() * 4);
  }
  // PyTorch's default initialisation range for Linear and Conv2d: 1 / sqrt(fan_in).
  void linear(const std::string& p, int64_t in, int64_t out) {
    const float b = 1.0f / std::sqrt(static_cast<float>(in));
    std::vector<float> weight(static_cast<size_t>(in * out));
    for (float& x : weight) x = rng_.uniform(-b, b);
    std::vector<float> packed(static_cast<size_t>(gemm_f32_packed_size(in, out)));
    gemm_f32_pack_linear(weight.data(), out, in, packed.data());
    w_.add_tensor(p + ".weight", DType::f32, {out, in}, packed.data(), packed.size() * 4,
                  "gemm_f32_nr16");
    tensor(p + ".bias", {out}, -b, b);
  }
  void mlp2(const std::string& p, int64_t in, int64_t hidden, int64_t out) {
    linear(p + ".fc1", in, hidden);
    linear(p + ".fc2", hidden, out);
  }
  void conv(const std::string& p, int64_t cin, int64_t cout, int64_t k) {
    const float b = 1.0f / std::sqrt(static_cast<float>(cin * k * k));
    std::vector<float> weight(static_cast<size_t>(cout * cin * k * k));
    for (float& x : weight) x = rng_.uniform(-b, b);
    std::vector<float> packed(static_cast<size_t>(conv2d_f32_packed_size(cin, cout, k, k, 1)));
    conv2d_f32_pack_weights(weight.data(), cin, cout, k, k, 1, packed.data());
    w_.add_tensor(p + ".weight", DType::f32, {cout, cin, k, k}, packed.data(), packed.size() * 4,
                  "conv2d_f32");
    tensor(p + ".bias", {cout}, -b, b);
  }
  void layer_norm(const std::string& p, int64_t d) {
    tensor(p + ".weight", {d}, 0.9f, 1.1f);
    tensor(p + ".bias", {d}, -0.1f, 0.1f);
  }

 private:
  ModelWriter& w_;
  SplitMix64 rng_;
};

// A fan of constant-speed, constant-yaw-rate trajectories (speeds 1..16 m/s, yaw rates within a
// 3 m/s^2 lateral limit), poses at t = 0.5 .. 4 s.
std::vector<float> fan_vocabulary(int64_t size) {
  int64_t bits = 0;
  while ((int64_t{2} << bits) <= size) ++bits;
  const int64_t n_speed = int64_t{1} << (bits / 2);
  const int64_t n_yaw = (size + n_speed - 1) / n_speed;
  std::vector<float> v;
  for (int64_t i = 0; i < size; ++i) {
    const double speed = 1.0 + 15.0 * static_cast<double>(i / n_yaw) /
                                   static_cast<double>(std::max<int64_t>(n_speed - 1, 1));
    const double spread = -1.0 + 2.0 * static_cast<double>(i % n_yaw) /
                                     static_cast<double>(std::max<int64_t>(n_yaw - 1, 1));
    const double yaw_rate = spread * std::min(0.5, 3.0 / speed);
    for (int k = 1; k <= 8; ++k) {
      const double t = 0.5 * k, h = yaw_rate * t;
      const bool straight = std::fabs(yaw_rate) < 1e-9;
      v.push_back(static_cast<float>(straight ? speed * t : speed * std::sin(h) / yaw_rate));
      v.push_back(static_cast<float>(straight ? 0.0 : speed * (1.0 - std::cos(h)) / yaw_rate));
      v.push_back(static_cast<float>(h));
    }
  }
  return v;
}

void write_e2e(const std::string& config, const E2eShape& s, const std::string& path,
               uint64_t seed) {
  ModelWriter w;
  w.set_string("general.name", config);
  w.set_string("diffvla_pp.config", config);
  w.set_string("diffvla_pp.graph", "diffvla_pp");
  w.set_i64("diffvla_pp.seed", static_cast<int64_t>(seed));
  // The rig: the E2E cameras, intrinsics scaled to the native size.
  std::vector<int64_t> sizes;
  std::vector<float> K, R, t;
  for (const std::string& name : s.cameras) {
    const RigCamera* c = nullptr;
    for (const RigCamera& r : kRig)
      if (name == r.name) c = &r;
    if (!c) throw Error("model_gen: no rig camera '" + name + "'");
    const double sx = static_cast<double>(s.image_w) / 1920.0,
                 sy = static_cast<double>(s.image_h) / 1080.0;
    sizes.push_back(s.image_w);
    sizes.push_back(s.image_h);
    for (double k :
         {c->focal_px * sx, 0.0, 960.0 * sx, 0.0, c->focal_px * sy, 560.0 * sy, 0.0, 0.0, 1.0})
      K.push_back(static_cast<float>(k));
    const double yaw = c->yaw_deg * M_PI / 180.0, pitch = c->pitch_down_deg * M_PI / 180.0;
    const double fwd[3] = {std::cos(yaw) * std::cos(pitch), std::sin(yaw) * std::cos(pitch),
                           -std::sin(pitch)};
    const double right[3] = {std::sin(yaw), -std::cos(yaw), 0.0};
    const double down[3] = {fwd[1] * right[2] - fwd[2] * right[1],
                            fwd[2] * right[0] - fwd[0] * right[2],
                            fwd[0] * right[1] - fwd[1] * right[0]};
    for (int r = 0; r < 3; ++r)
      for (const double* col : {right, down, fwd}) R.push_back(static_cast<float>(col[r]));
    for (double p : c->position) t.push_back(static_cast<float>(p));
  }
  const std::string k = "diffvla_pp.e2e.";
  w.set_string_array("diffvla_pp.cameras.names", s.cameras);
  w.set_i64_array("diffvla_pp.cameras.image_size", sizes);
  w.set_f32_array("diffvla_pp.cameras.intrinsics", K);
  w.set_f32_array("diffvla_pp.cameras.rotation_c2e", R);
  w.set_f32_array("diffvla_pp.cameras.translation_c2e", t);
  w.set_string_array(k + "cameras", s.cameras);
  w.set_i64_array(k + "input_size", {s.in_h, s.in_w});
  w.set_f32_array(k + "image_mean", {123.675f, 116.28f, 103.53f});
  w.set_f32_array(k + "image_std", {58.395f, 57.12f, 57.375f});
  w.set_i64(k + "dim", s.dim);
  w.set_i64_array(k + "backbone.stem_channels", s.stem_channels);
  w.set_i64_array(k + "backbone.stem_strides", s.stem_strides);
  w.set_i64_array(k + "backbone.stage_channels", s.stage_channels);
  w.set_i64_array(k + "backbone.stage_out_channels", s.stage_out);
  w.set_i64_array(k + "backbone.stage_layers", s.stage_layers);
  w.set_i64_array(k + "backbone.stage_blocks", s.stage_blocks);
  w.set_i64_array(k + "backbone.stage_downsample", s.stage_down);
  w.set_i64_array(k + "backbone.out_stages", s.out_stages);
  w.set_i64_array(k + "bev.size", {s.bev, s.bev});
  w.set_f32(k + "bev.extent_m", 32.0f);
  w.set_i64(k + "encoder.layers", s.enc_layers);
  w.set_i64(k + "encoder.heads", s.enc_heads);
  w.set_i64(k + "encoder.self_points", s.enc_self_points);
  w.set_i64(k + "encoder.cross_points", s.enc_cross_points);
  w.set_f32_array(k + "encoder.pillar_z_m", s.pillar_z);
  w.set_i64(k + "encoder.ffn_dim", s.enc_ffn);
  w.set_i64(k + "agents.queries", s.agents);
  w.set_i64(k + "agents.layers", s.agent_layers);
  w.set_i64(k + "agents.heads", s.agent_heads);
  w.set_i64(k + "agents.points", s.agent_points);
  w.set_i64(k + "agents.ffn_dim", s.agent_ffn);
  w.set_i64(k + "seg.classes", s.classes);
  w.set_i64(k + "plan.vocab_size", s.vocab);
  w.set_i64(k + "plan.heads", s.plan_heads);
  w.set_i64(k + "plan.ffn_dim", s.plan_ffn);
  w.set_string(k + "plan.vocab_source", "generated");
  const std::vector<std::string> metrics = {"NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC"};
  w.set_string_array(k + "scorer.metrics", metrics);
  w.set_f32_array(k + "scorer.weights", {4.0f, 0.8f, 6.0f, 0.0f, 0.01f, 0.1f, 0.04f, 0.0f});
  w.set_i64_array(k + "drivable.input_size", {s.drv_h, s.drv_w});
  w.set_i64_array(k + "drivable.channels", s.drv_channels);
  w.set_string(k + "drivable.camera", s.cameras.front());
  w.set_f32(k + "filter.ground_z_m", 0.0f);
  w.set_i64(k + "topk", 8);

  E2eWriter g(w, seed);
  const int64_t d = s.dim;
  int64_t c = 3;
  for (size_t i = 0; i < s.stem_channels.size(); ++i) {
    g.conv("e2e.backbone.stem." + std::to_string(i), c, s.stem_channels[i], 3);
    c = s.stem_channels[i];
  }
  for (size_t st = 0; st < s.stage_channels.size(); ++st) {
    for (int64_t b = 0; b < s.stage_blocks[st]; ++b) {
      const std::string p =
          "e2e.backbone.stages." + std::to_string(st) + ".blocks." + std::to_string(b);
      int64_t cy = c;
      for (int64_t j = 0; j < s.stage_layers[st]; ++j) {
        g.conv(p + ".layers." + std::to_string(j), cy, s.stage_channels[st], 3);
        cy = s.stage_channels[st];
      }
      g.conv(p + ".concat", c + s.stage_layers[st] * s.stage_channels[st], s.stage_out[st], 1);
      g.conv(p + ".ese", s.stage_out[st], s.stage_out[st], 1);
      c = s.stage_out[st];
    }
  }
  const int64_t L = static_cast<int64_t>(s.out_stages.size()),
                N = static_cast<int64_t>(s.cameras.size());
  for (int64_t l = 0; l < L; ++l) {
    g.conv("e2e.neck." + std::to_string(l) + ".lateral",
           s.stage_out[static_cast<size_t>(s.out_stages[static_cast<size_t>(l)])], d, 1);
    g.conv("e2e.neck." + std::to_string(l) + ".smooth", d, d, 3);
  }
  g.tensor("e2e.neck.level_embed", {L, d}, -0.5f, 0.5f);
  g.tensor("e2e.neck.camera_embed", {N, d}, -0.5f, 0.5f);
  const int64_t Q = s.bev * s.bev;
  g.tensor("e2e.bev.queries", {Q, d}, -1.0f, 1.0f);
  g.tensor("e2e.bev.pos", {Q, d}, -0.5f, 0.5f);
  for (int64_t i = 0; i < s.enc_layers; ++i) {
    const std::string p = "e2e.encoder.layers." + std::to_string(i);
    const int64_t H = s.enc_heads;
    g.linear(p + ".self_attn.sampling_offsets", d, H * s.enc_self_points * 2);
    g.linear(p + ".self_attn.attention_weights", d, H * s.enc_self_points);
    g.linear(p + ".self_attn.value_proj", d, d);
    g.linear(p + ".self_attn.output_proj", d, d);
    g.layer_norm(p + ".norm1", d);
    g.linear(p + ".cross_attn.sampling_offsets", d, H * L * s.enc_cross_points * 2);
    g.linear(p + ".cross_attn.attention_weights", d, H * L * s.enc_cross_points);
    g.linear(p + ".cross_attn.value_proj", d, d);
    g.linear(p + ".cross_attn.output_proj", d, d);
    g.layer_norm(p + ".norm2", d);
    g.mlp2(p + ".ffn", d, s.enc_ffn, d);
    g.layer_norm(p + ".norm3", d);
  }
  g.tensor("e2e.agents.query", {s.agents, d}, -1.0f, 1.0f);
  g.tensor("e2e.agents.query_pos", {s.agents, d}, -1.0f, 1.0f);
  g.linear("e2e.agents.ref_point", d, 2);
  for (int64_t i = 0; i < s.agent_layers; ++i) {
    const std::string p = "e2e.agents.layers." + std::to_string(i);
    for (const char* proj : {"q_proj", "k_proj", "v_proj", "out_proj"})
      g.linear(p + ".self_attn." + proj, d, d);
    g.layer_norm(p + ".norm1", d);
    g.linear(p + ".cross_attn.sampling_offsets", d, s.agent_heads * s.agent_points * 2);
    g.linear(p + ".cross_attn.attention_weights", d, s.agent_heads * s.agent_points);
    g.linear(p + ".cross_attn.value_proj", d, d);
    g.linear(p + ".cross_attn.output_proj", d, d);
    g.layer_norm(p + ".norm2", d);
    g.mlp2(p + ".ffn", d, s.agent_ffn, d);
    g.layer_norm(p + ".norm3", d);
  }
  g.mlp2("e2e.agents.box", d, d, 5);
  g.linear("e2e.agents.validity", d, 1);
  g.conv("e2e.seg.conv1", d, d, 3);
  g.conv("e2e.seg.conv2", d, s.classes, 1);
  const std::vector<float> vocab = fan_vocabulary(s.vocab);
  w.add_tensor("e2e.plan.vocabulary", DType::f32, {s.vocab, 8, 3}, vocab.data(), vocab.size() * 4);
  g.mlp2("e2e.plan.traj", 24, d, d);
  g.mlp2("e2e.plan.ego", 32, d, d);
  g.mlp2("e2e.plan.fuse", 2 * d, d, d);
  g.conv("e2e.plan.bev_value", d, d, 3);
  g.linear("e2e.plan.pool_logits", d, 8);
  g.linear("e2e.plan.pool_out", d, d);
  g.layer_norm("e2e.plan.pool_norm", d);
  for (const char* proj : {"q_proj", "k_proj", "v_proj", "out_proj"})
    g.linear(std::string("e2e.plan.cross_attn.") + proj, d, d);
  g.layer_norm("e2e.plan.norm1", d);
  g.mlp2("e2e.plan.ffn", d, s.plan_ffn, d);
  g.layer_norm("e2e.plan.norm2", d);
  g.mlp2("e2e.plan.offset", d, d, 24);
  for (const std::string& m : metrics) {
    std::string name = m;
    for (char& ch : name) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    g.mlp2("e2e.scorer." + name, d, d, m == "NC" || m == "DDC" ? 3 : 1);
  }
  int64_t cd = 3;
  for (size_t j = 0; j < s.drv_channels.size(); ++j) {
    g.conv("e2e.drivable.enc." + std::to_string(j), cd, s.drv_channels[j], 3);
    cd = s.drv_channels[j];
  }
  for (size_t j = s.drv_channels.size(); j-- > 0;)
    g.conv("e2e.drivable.dec." + std::to_string(j), s.drv_channels[j],
           j ? s.drv_channels[j - 1] : s.drv_channels[0], 3);
  g.conv("e2e.drivable.head", s.drv_channels[0], 1, 1);
  w.write(path);
}

// The tiny E2E shapes of weights/E2E.md, with two blocks in the middle stage and two encoder and
// agent layers so that the identity path of an OSA block and the layer chaining are exercised.
E2eShape e2e_tiny() {
  E2eShape s;
  s.cameras = {"CAM_F0", "CAM_B0"};
  s.image_w = 256;
  s.image_h = 128;
  s.in_h = 32;
  s.in_w = 64;
  s.dim = 32;
  s.stem_channels = {8, 8, 16};
  s.stem_strides = {2, 1, 2};
  s.stage_channels = {8, 16, 16};
  s.stage_out = {16, 32, 48};
  s.stage_layers = {2, 2, 2};
  s.stage_blocks = {1, 2, 1};
  s.stage_down = {0, 1, 1};
  s.out_stages = {1, 2};
  s.bev = 16;
  s.enc_layers = 2;
  s.enc_heads = 2;
  s.enc_self_points = 2;
  s.enc_cross_points = 2;
  s.enc_ffn = 64;
  s.pillar_z = {-1.0f, 2.0f};
  s.agents = 4;
  s.agent_layers = 2;
  s.agent_heads = 2;
  s.agent_points = 2;
  s.agent_ffn = 64;
  s.classes = 7;
  s.vocab = 32;
  s.plan_heads = 2;
  s.plan_ffn = 64;
  s.drv_h = 32;
  s.drv_w = 64;
  s.drv_channels = {4, 8};
  return s;
}

// Medium (weights/E2E.md): full widths and vocabulary, 2 cameras at 1920 x 1080 -> 64 x 176, one
// block per stage, one encoder and one agent layer.
E2eShape e2e_medium() {
  E2eShape s = e2e_tiny();
  s.image_w = 1920;
  s.image_h = 1080;
  s.in_h = 64;
  s.in_w = 176;
  s.dim = 256;
  s.stem_channels = {64, 64, 128};
  s.stage_channels = {128, 160, 192, 224};
  s.stage_out = {256, 512, 768, 1024};
  s.stage_layers = {5, 5, 5, 5};
  s.stage_blocks = {1, 1, 1, 1};
  s.stage_down = {0, 1, 1, 1};
  s.out_stages = {1, 2, 3};
  s.bev = 128;
  s.enc_layers = 1;
  s.enc_heads = 8;
  s.enc_self_points = 4;
  s.enc_cross_points = 8;
  s.enc_ffn = 512;
  s.pillar_z = {-1.0f, 0.5f, 2.0f, 3.5f};
  s.agents = 32;
  s.agent_layers = 1;
  s.agent_heads = 8;
  s.agent_points = 4;
  s.agent_ffn = 512;
  s.vocab = 8192;
  s.plan_heads = 8;
  s.plan_ffn = 512;
  s.drv_h = 128;
  s.drv_w = 352;
  s.drv_channels = {32, 64, 128};
  return s;
}

}  // namespace

std::vector<GenConfig> gen_configs() {
  return {{"e2e-tiny-synthetic",
           "E2E branch, tiny shapes (2 cameras at 256 x 128, d 32, vocabulary 32), random weights"},
          {"e2e-medium-synthetic",
           "E2E branch, medium shapes (full widths, 2 cameras at 1920 x 1080 -> 64 x 176, "
           "vocabulary 8192), random weights"},
          {"mlp-tiny", "4-layer MLP, 64 rows, 64 -> 128 -> 128 -> 128 -> 16 (fast smoke model)"},
          {"mlp-scorer", "the scorer-sized MLP: 8192 rows, 256 -> 256 -> 256 -> 8"},
          {"mlp-wide", "LLM-sized linear stack: 128 rows, 4096 -> 11008 -> 4096"}};
}

void generate_model(const std::string& config, const std::string& path, uint64_t seed) {
  if (config == "e2e-tiny-synthetic") return write_e2e(config, e2e_tiny(), path, seed);
  if (config == "e2e-medium-synthetic") return write_e2e(config, e2e_medium(), path, seed);
  if (config == "mlp-tiny") return write_mlp(config, {64, 64, 16, {128, 128, 128}}, path, seed);
  if (config == "mlp-scorer") return write_mlp(config, {8192, 256, 8, {256, 256}}, path, seed);
  if (config == "mlp-wide") return write_mlp(config, {128, 4096, 4096, {11008}}, path, seed);
  std::string names;
  for (const GenConfig& c : gen_configs()) names += (names.empty() ? "" : ", ") + c.name;
  throw Error("unknown config '" + config + "' (known: " + names + ")");
}

}  // namespace dvr
