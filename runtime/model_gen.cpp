#include "runtime/model_gen.h"

#include <cmath>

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

}  // namespace

std::vector<GenConfig> gen_configs() {
  return {{"mlp-tiny", "4-layer MLP, 64 rows, 64 -> 128 -> 128 -> 128 -> 16 (fast smoke model)"},
          {"mlp-scorer", "the scorer-sized MLP: 8192 rows, 256 -> 256 -> 256 -> 8"},
          {"mlp-wide", "LLM-sized linear stack: 128 rows, 4096 -> 11008 -> 4096"}};
}

void generate_model(const std::string& config, const std::string& path, uint64_t seed) {
  if (config == "mlp-tiny") return write_mlp(config, {64, 64, 16, {128, 128, 128}}, path, seed);
  if (config == "mlp-scorer") return write_mlp(config, {8192, 256, 8, {256, 256}}, path, seed);
  if (config == "mlp-wide") return write_mlp(config, {128, 4096, 4096, {11008}}, path, seed);
  std::string names;
  for (const GenConfig& c : gen_configs()) names += (names.empty() ? "" : ", ") + c.name;
  throw Error("unknown config '" + config + "' (known: " + names + ")");
}

}  // namespace dvr
