#pragma once
// Synthetic model files with seeded random weights, for named configs. The DiffVLA++ configs are
// exported by the PyTorch reference (weights/python); the configs here are the small graphs that
// prove the whole path (file -> graph -> plan -> run) and feed tests and benchmarks.
#include <cstdint>
#include <string>
#include <vector>

namespace dvr {

struct GenConfig {
  std::string name;
  std::string description;
};

// Configs `generate_model` knows.
std::vector<GenConfig> gen_configs();

// Writes the model for `config` to `path` (atomically). Throws dvr::Error for an unknown config.
void generate_model(const std::string& config, const std::string& path, uint64_t seed);

// Deterministic pseudo-random numbers (SplitMix64), for weights and sample inputs.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : s_(seed) {}
  uint64_t next();
  // Uniform in [lo, hi).
  float uniform(float lo, float hi);

 private:
  uint64_t s_;
};

}  // namespace dvr
