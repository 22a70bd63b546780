// The C++ packers and tables the VLA exporter reproduces in numpy: qgemm_pack_q8_0 /
// qgemm_pack_q4_0 (quantised LLM linears), patch_embed_f32_pack_weights (CLIP patch embedding)
// and rope_build_tables. Known inputs and their results go to a model file for
// tests/weights/vla_layouts_cross.py, which runs the exporter's code on the same inputs and
// compares the bytes.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "kernels/elementwise/rope.h"
#include "kernels/patch/patch_embed_f32.h"
#include "kernels/qgemm/qgemm.h"
#include "weights/model_file.h"

namespace dvr {
namespace {

// A weight whose blocks exercise every branch of the quantisers: ordinary values, all-zero and
// negative-zero blocks, magnitude ties of opposite signs (q4_0 takes the first), values exactly
// half-way between two codes, tiny blocks (subnormal fp16 scales), huge blocks (clamped scales).
std::vector<float> quantiser_cases(int64_t N, int64_t K, int64_t salt) {
  std::vector<float> w(static_cast<size_t>(N * K));
  for (int64_t n = 0; n < N; ++n) {
    for (int64_t k = 0; k < K; ++k) {
      const int64_t b = k / kQBlock, i = k % kQBlock;
      const int64_t kind = (n * 7 + b * 3 + salt) % 9;
      const float base = static_cast<float>((n * 131 + k * 71 + salt * 17) % 199 - 99) / 64.0f;
      float v = base;
      if (kind == 1) v = 0.0f;
      if (kind == 2) v = -0.0f;
      if (kind == 3) v = (i == 5) ? 3.0f : (i == 9 ? -3.0f : base);   // tie: +3 first
      if (kind == 4) v = (i == 2) ? -2.5f : (i == 20 ? 2.5f : base);  // tie: -2.5 first
      // q4_0 scale exactly -4 / -8 = 0.5, so w / d lands half-way between two codes.
      if (kind == 5) v = i == 0 ? -4.0f : static_cast<float>(i % 15 - 7) * 0.5f + 0.25f;
      if (kind == 6) v = base * 1e-6f;       // subnormal scales
      if (kind == 7) v = base * 1e7f;        // scale clamped
      if (kind == 8 && i == 31) v = 127.0f;  // one dominant value
      w[static_cast<size_t>(n * K + k)] = v;
    }
  }
  return w;
}

std::vector<float> patch_weights(int64_t n, int64_t salt) {
  std::vector<float> v(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    v[static_cast<size_t>(i)] =
        static_cast<float>((i * 37 + salt * 11) % 211 - 105) * 0.25f + 0.125f;
  }
  return v;
}

TEST(VlaLayoutsCross, WritesPackedKnownMatricesAndRopeTables) {
  const char* out = std::getenv("DVR_VLA_LAYOUTS_OUT");
  if (out == nullptr) GTEST_SKIP() << "run by tests/weights/vla_layouts_cross.py";
  ModelWriter w;

  // [N, K]: single columns, panel tails on both sides of 16, several blocks.
  const std::vector<std::pair<int64_t, int64_t>> shapes = {{1, 32},  {5, 64},   {16, 32},
                                                           {17, 96}, {33, 128}, {64, 256}};
  for (size_t s = 0; s < shapes.size(); ++s) {
    const auto [N, K] = shapes[s];
    const std::vector<float> weight = quantiser_cases(N, K, static_cast<int64_t>(s));
    const std::string name = "q" + std::to_string(s);
    w.add_tensor(name + ".input", DType::f32, {N, K}, weight.data(), weight.size() * 4);
    for (const QWeightType t : {QWeightType::q8_0, QWeightType::q4_0}) {
      std::vector<unsigned char> packed(static_cast<size_t>(qgemm_packed_bytes(t, N, K)));
      if (t == QWeightType::q8_0) {
        qgemm_pack_q8_0(weight.data(), N, K, packed.data());
      } else {
        qgemm_pack_q4_0(weight.data(), N, K, packed.data());
      }
      std::vector<float> dequantised(static_cast<size_t>(N * K));
      qgemm_dequantize_weights(t, packed.data(), N, K, dequantised.data());
      const std::string layout = qweight_layout_name(t);
      w.add_tensor(name + "." + layout + ".dequantised", DType::f32, {N, K}, dequantised.data(),
                   dequantised.size() * 4);
      w.add_tensor(name + "." + layout, DType::u8, {N, K}, std::move(packed), layout);
    }
  }

  // Patch embedding: CLIP's 3 x 14 x 14 and a small odd case.
  const std::vector<std::pair<int64_t, int64_t>> patch = {{32, 14}, {20, 2}};
  for (size_t s = 0; s < patch.size(); ++s) {
    const auto [D, P] = patch[s];
    const std::vector<float> weight = patch_weights(D * 3 * P * P, static_cast<int64_t>(s));
    std::vector<float> packed(static_cast<size_t>(patch_embed_f32_packed_size(3, P, D)));
    patch_embed_f32_pack_weights(weight.data(), 3, P, D, packed.data());
    const std::string name = "patch" + std::to_string(s);
    w.add_tensor(name + ".input", DType::f32, {D, 3, P, P}, weight.data(), weight.size() * 4);
    w.add_tensor(name + ".packed", DType::f32, {static_cast<int64_t>(packed.size())}, packed.data(),
                 packed.size() * 4);
  }

  // RoPE tables: Vicuna's (head_dim 128, theta 10000, its 4096 positions) and the tiny LLM's.
  const std::vector<std::pair<int64_t, int64_t>> rope = {{4096, 128}, {256, 16}};
  for (size_t s = 0; s < rope.size(); ++s) {
    const auto [positions, head_dim] = rope[s];
    std::vector<float> cos_t(static_cast<size_t>(positions * head_dim / 2));
    std::vector<float> sin_t(cos_t.size());
    rope_build_tables(positions, head_dim, 10000.0, cos_t.data(), sin_t.data());
    const std::string name = "rope" + std::to_string(s);
    w.add_tensor(name + ".cos", DType::f32, {positions, head_dim / 2}, cos_t.data(),
                 cos_t.size() * 4);
    w.add_tensor(name + ".sin", DType::f32, {positions, head_dim / 2}, sin_t.data(),
                 sin_t.size() * 4);
  }
  w.write(out);
}

}  // namespace
}  // namespace dvr
