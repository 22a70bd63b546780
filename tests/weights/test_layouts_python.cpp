// The C++ weight packers (gemm_f32_pack, gemm_f32_pack_linear, conv2d_f32_pack_weights) on known
// matrices, written to a model file for tests/weights/layouts_cross.py, which packs the same
// inputs with the exporter's numpy packers (dvr_model.layouts) and compares the bytes.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "kernels/conv/conv2d_f32.h"
#include "kernels/gemm/gemm_f32.h"
#include "weights/model_file.h"

namespace dvr {
namespace {

// Distinct, exactly representable values, none of them zero (so padding shows).
std::vector<float> known_values(int64_t n, int64_t salt) {
  std::vector<float> v(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    v[static_cast<size_t>(i)] =
        static_cast<float>((i * 37 + salt * 11) % 211 - 105) * 0.25f + 0.125f;
  }
  return v;
}

struct ConvCase {
  int64_t c_out, c_in, kh, kw, groups;
};

TEST(LayoutsCross, WritesPackedKnownMatrices) {
  const char* out = std::getenv("DVR_LAYOUTS_OUT");
  if (out == nullptr) GTEST_SKIP() << "run by tests/weights/layouts_cross.py";
  ModelWriter w;

  // Linear weights [N, K]: tails of the 16-wide panels on both sides of a panel boundary.
  const std::vector<std::pair<int64_t, int64_t>> linear = {{1, 1},  {5, 3},   {16, 7},
                                                           {17, 4}, {33, 20}, {64, 9}};
  for (size_t i = 0; i < linear.size(); ++i) {
    const auto [N, K] = linear[i];
    const std::vector<float> weight = known_values(N * K, static_cast<int64_t>(i));
    std::vector<float> packed(static_cast<size_t>(gemm_f32_packed_size(K, N)));
    gemm_f32_pack_linear(weight.data(), N, K, packed.data());
    const std::string name = "linear" + std::to_string(i);
    w.add_tensor(name + ".input", DType::f32, {N, K}, weight.data(), weight.size() * 4);
    w.add_tensor(name + ".packed", DType::f32, {static_cast<int64_t>(packed.size())}, packed.data(),
                 packed.size() * 4);
  }

  // A K x N matrix with a row stride wider than N (gemm_f32_pack).
  {
    const int64_t K = 5, N = 18, ldw = 21;
    const std::vector<float> m = known_values(K * ldw, 99);
    std::vector<float> packed(static_cast<size_t>(gemm_f32_packed_size(K, N)));
    gemm_f32_pack(m.data(), ldw, K, N, packed.data());
    std::vector<float> dense(static_cast<size_t>(K * N));
    for (int64_t k = 0; k < K; ++k) {
      for (int64_t n = 0; n < N; ++n)
        dense[static_cast<size_t>(k * N + n)] = m[static_cast<size_t>(k * ldw + n)];
    }
    w.add_tensor("kn.input", DType::f32, {K, N}, dense.data(), dense.size() * 4);
    w.add_tensor("kn.packed", DType::f32, {static_cast<int64_t>(packed.size())}, packed.data(),
                 packed.size() * 4);
  }

  // Convolutions: general, grouped, 1x1, and depthwise (its own layout).
  const std::vector<ConvCase> conv = {{8, 3, 3, 3, 1},  {17, 5, 3, 3, 1}, {6, 4, 1, 1, 2},
                                      {12, 6, 3, 3, 3}, {4, 4, 3, 3, 4},  {32, 32, 3, 3, 32},
                                      {5, 2, 1, 1, 1},  {20, 8, 1, 3, 1}};
  for (size_t i = 0; i < conv.size(); ++i) {
    const ConvCase c = conv[i];
    const int64_t cig = c.c_in / c.groups;
    const std::vector<float> weight =
        known_values(c.c_out * cig * c.kh * c.kw, 7 + static_cast<int64_t>(i));
    const int64_t size = conv2d_f32_packed_size(c.c_in, c.c_out, c.kh, c.kw, c.groups);
    std::vector<float> packed(static_cast<size_t>(size));
    conv2d_f32_pack_weights(weight.data(), c.c_in, c.c_out, c.kh, c.kw, c.groups, packed.data());
    const std::string name = "conv" + std::to_string(i);
    w.set_i64_array("layouts." + name, {c.c_out, c.c_in, c.kh, c.kw, c.groups});
    w.add_tensor(name + ".input", DType::f32, {c.c_out, cig, c.kh, c.kw}, weight.data(),
                 weight.size() * 4);
    w.add_tensor(name + ".packed", DType::f32, {size}, packed.data(), packed.size() * 4);
  }
  w.write(out);
}

}  // namespace
}  // namespace dvr
