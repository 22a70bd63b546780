// patch_embed_f32: every exact variant equals the scalar reference bit for bit, the scalar
// reference agrees with double precision within its FMA-chain bound, and it is the stride-P
// convolution plus the position embedding with the class row in front.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "kernels/conv/conv2d_f32.h"
#include "kernels/patch/patch_embed_f32.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct PatchShape {
  int64_t H, W, C, P, D;
};

struct PatchProblem {
  PatchShape s;
  std::vector<float> image, w_dcpp, w_packed, cls, pos;
  PatchEmbedF32Args args() const {
    PatchEmbedF32Args a;
    a.H = s.H;
    a.W = s.W;
    a.C = s.C;
    a.patch = s.P;
    a.D = s.D;
    a.image = image.data();
    a.W_packed = w_packed.data();
    a.class_embedding = cls.data();
    a.position_embedding = pos.data();
    return a;
  }
  int64_t rows() const { return 1 + (s.H / s.P) * (s.W / s.P); }
};

PatchProblem make_problem(const PatchShape& s, uint32_t seed) {
  PatchProblem p;
  p.s = s;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  auto fill = [&](std::vector<float>& v, int64_t n) {
    v.resize(n);
    for (float& x : v) x = u(rng);
  };
  fill(p.image, s.H * s.W * s.C);
  fill(p.w_dcpp, s.D * s.C * s.P * s.P);
  fill(p.cls, s.D);
  fill(p.pos, p.rows() * s.D);
  p.w_packed.resize(patch_embed_f32_packed_size(s.C, s.P, s.D));
  patch_embed_f32_pack_weights(p.w_dcpp.data(), s.C, s.P, s.D, p.w_packed.data());
  return p;
}

std::vector<float> run(PatchEmbedF32Fn fn, const PatchProblem& p, int nth, bool with_scratch) {
  std::vector<float> out(p.rows() * p.s.D, -7.25f);
  PatchEmbedF32Args a = p.args();
  std::vector<float> scratch(patch_embed_f32_scratch_bytes(a, nth) / sizeof(float) + 16);
  a.out = out.data();
  a.scratch = with_scratch ? scratch.data() : nullptr;
  for (int ith = 0; ith < nth; ++ith) fn(a, {ith, nth});
  return out;
}

bool same_bytes(const std::vector<float>& x, const std::vector<float>& y) {
  return x.size() == y.size() && std::memcmp(x.data(), y.data(), x.size() * sizeof(float)) == 0;
}

PatchEmbedF32Fn scalar_fn() {
  return host_exact_variants("patch_embed_f32").front().as<PatchEmbedF32Fn>();
}

TEST(PatchEmbedF32, VariantsMatchScalar) {
#if defined(DVR_TEST_EMULATED)
  const std::vector<PatchShape> shapes = {{28, 28, 3, 14, 32}, {9, 13, 3, 4, 17}};
#else
  const std::vector<PatchShape> shapes = {{28, 28, 3, 14, 32},
                                          {30, 31, 3, 14, 33},
                                          {9, 13, 3, 4, 17},
                                          {70, 56, 3, 14, 40},
                                          {64, 64, 3, 4, 20}};
#endif
  uint32_t seed = 1;
  for (const PatchShape& s : shapes) {
    const PatchProblem p = make_problem(s, seed++);
    const std::vector<float> ref = run(scalar_fn(), p, 1, false);
    for (const KernelVariant& kv : host_exact_variants("patch_embed_f32")) {
      const PatchEmbedF32Fn fn = kv.as<PatchEmbedF32Fn>();
      for (int nth : {1, 2, 3}) {
        EXPECT_TRUE(same_bytes(ref, run(fn, p, nth, true)))
            << kv.name << " " << s.H << "x" << s.W << " P" << s.P << " D" << s.D << " nth=" << nth;
      }
      EXPECT_TRUE(same_bytes(ref, run(fn, p, 1, false))) << kv.name << " without scratch";
      std::vector<float> par(p.rows() * s.D, -7.25f);
      PatchEmbedF32Args a = p.args();
      std::vector<float> scratch(patch_embed_f32_scratch_bytes(a, 2) / sizeof(float) + 16);
      a.out = par.data();
      a.scratch = scratch.data();
#pragma omp parallel num_threads(2)
      fn(a, {omp_get_thread_num(), omp_get_num_threads()});
      EXPECT_TRUE(same_bytes(ref, par)) << kv.name << " in a 2-thread region";
    }
  }
}

TEST(PatchEmbedF32, IsTheStridedConvolutionPlusPositionsAfterTheClassRow) {
  const PatchShape s{30, 44, 3, 14, 20};
  const PatchProblem p = make_problem(s, 11);
  const std::vector<float> out = run(scalar_fn(), p, 1, false);
  std::vector<float> wconv(conv2d_f32_packed_size(s.C, s.D, s.P, s.P, 1));
  conv2d_f32_pack_weights(p.w_dcpp.data(), s.C, s.D, s.P, s.P, 1, wconv.data());
  ASSERT_TRUE(same_bytes(wconv, p.w_packed)) << "the two packings must agree";
  Conv2dF32Args c;
  c.H = s.H;
  c.W = s.W;
  c.C_in = s.C;
  c.C_out = s.D;
  c.KH = c.KW = c.stride_h = c.stride_w = s.P;
  c.input = p.image.data();
  c.weights = wconv.data();
  std::vector<float> conv((p.rows() - 1) * s.D);
  c.output = conv.data();
  conv2d_f32_scalar(c, {0, 1});
  for (int64_t d = 0; d < s.D; ++d) {
    EXPECT_EQ(out[d], p.cls[d] + p.pos[d]);
    for (int64_t i = 0; i + 1 < p.rows(); ++i) {
      EXPECT_EQ(out[(1 + i) * s.D + d], conv[i * s.D + d] + p.pos[(1 + i) * s.D + d]);
    }
  }
}

// K fused steps and the position add, each rounding once (see test_gemm_f32.cpp):
// |out - exact| <= gamma_{K+1} * (sum |x w| + |pos|), gamma_n = n u / (1 - n u), u = 2^-24.
TEST(PatchEmbedF32, ScalarIsWithinTheFmaChainBoundOfDoublePrecision) {
  const PatchShape s{28, 42, 3, 14, 24};
  const PatchProblem p = make_problem(s, 13);
  const std::vector<float> out = run(scalar_fn(), p, 1, false);
  const int64_t gw = s.W / s.P, K = s.P * s.P * s.C;
  const double u = std::ldexp(1.0, -24);
  const double gamma = (K + 1) * u / (1.0 - (K + 1) * u);
  for (int64_t i = 0; i + 1 < p.rows(); ++i) {
    for (int64_t d = 0; d < s.D; ++d) {
      double exact = p.pos[(1 + i) * s.D + d], magnitude = std::fabs(exact);
      for (int64_t c = 0; c < s.C; ++c) {
        for (int64_t ky = 0; ky < s.P; ++ky) {
          for (int64_t kx = 0; kx < s.P; ++kx) {
            const double prod =
                static_cast<double>(
                    p.image[((i / gw * s.P + ky) * s.W + i % gw * s.P + kx) * s.C + c]) *
                p.w_dcpp[((d * s.C + c) * s.P + ky) * s.P + kx];
            exact += prod;
            magnitude += std::fabs(prod);
          }
        }
      }
      EXPECT_LE(std::fabs(out[(1 + i) * s.D + d] - exact), gamma * magnitude) << i << " " << d;
    }
  }
}

}  // namespace
}  // namespace dvr
