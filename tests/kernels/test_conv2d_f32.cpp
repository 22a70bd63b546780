// conv2d_f32: every exact variant equals the scalar reference bit for bit (kernel sizes, strides,
// padding, groups, depthwise, thread counts, with and without scratch), the scalar reference agrees
// with a double-precision convolution within the error bound of its FMA chain, a 1 x 1 convolution
// is the GEMM, and the weight packing puts each weight where the reference reads it.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "kernels/conv/conv2d_f32.h"
#include "kernels/gemm/gemm_f32.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct ConvShape {
  int64_t batch, H, W, C_in, C_out, K, stride, pad, groups;
};

std::string describe(const ConvShape& s) {
  return "b=" + std::to_string(s.batch) + " " + std::to_string(s.H) + "x" + std::to_string(s.W) +
         " " + std::to_string(s.C_in) + "->" + std::to_string(s.C_out) + " k" +
         std::to_string(s.K) + " s" + std::to_string(s.stride) + " p" + std::to_string(s.pad) +
         " g" + std::to_string(s.groups);
}

struct ConvProblem {
  ConvShape s;
  std::vector<float> x, w_oihw, w_packed, bias;
  Conv2dF32Args args(bool with_bias, GemmAct act) const {
    Conv2dF32Args a;
    a.batch = s.batch;
    a.H = s.H;
    a.W = s.W;
    a.C_in = s.C_in;
    a.C_out = s.C_out;
    a.KH = a.KW = s.K;
    a.stride_h = a.stride_w = s.stride;
    a.pad_h = a.pad_w = s.pad;
    a.groups = s.groups;
    a.input = x.data();
    a.weights = w_packed.data();
    a.bias = with_bias ? bias.data() : nullptr;
    a.act = act;
    return a;
  }
  int64_t out_size() const {
    const Conv2dF32Args a = args(false, GemmAct::none);
    return s.batch * conv2d_f32_out_h(a) * conv2d_f32_out_w(a) * s.C_out;
  }
};

// `specials` puts NaN and -0 into the input (used with relu only, which maps NaN to +0).
ConvProblem make_problem(const ConvShape& s, uint32_t seed, bool specials) {
  ConvProblem p;
  p.s = s;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  p.x.resize(s.batch * s.H * s.W * s.C_in);
  for (float& v : p.x) v = u(rng);
  p.w_oihw.resize(s.C_out * (s.C_in / s.groups) * s.K * s.K);
  for (float& v : p.w_oihw) v = u(rng);
  p.bias.resize(s.C_out);
  for (float& v : p.bias) v = u(rng);
  if (specials) {
    std::uniform_int_distribution<size_t> pick(0, p.x.size() - 1);
    p.x[pick(rng)] = std::numeric_limits<float>::quiet_NaN();
    for (int i = 0; i < 3; ++i) p.x[pick(rng)] = -0.0f;
  }
  p.w_packed.resize(conv2d_f32_packed_size(s.C_in, s.C_out, s.K, s.K, s.groups));
  conv2d_f32_pack_weights(p.w_oihw.data(), s.C_in, s.C_out, s.K, s.K, s.groups, p.w_packed.data());
  return p;
}

std::vector<float> run(Conv2dF32Fn fn, const ConvProblem& p, bool bias, GemmAct act, int nth,
                       bool with_scratch) {
  std::vector<float> out(p.out_size(), -7.25f);
  Conv2dF32Args a = p.args(bias, act);
  std::vector<float> scratch(conv2d_f32_scratch_bytes(a, nth) / sizeof(float) + 16);
  a.output = out.data();
  a.scratch = with_scratch ? scratch.data() : nullptr;
  for (int ith = 0; ith < nth; ++ith) fn(a, {ith, nth});
  return out;
}

bool same_bytes(const std::vector<float>& x, const std::vector<float>& y) {
  return x.size() == y.size() && std::memcmp(x.data(), y.data(), x.size() * sizeof(float)) == 0;
}

Conv2dF32Fn scalar_fn() { return host_exact_variants("conv2d_f32").front().as<Conv2dF32Fn>(); }

void expect_variants_match(const ConvShape& s, uint32_t seed) {
  const ConvProblem plain = make_problem(s, seed, false);
  const ConvProblem special = make_problem(s, seed, true);
  for (bool bias : {false, true}) {
    for (GemmAct act : {GemmAct::none, GemmAct::relu}) {
      const ConvProblem& p = act == GemmAct::relu ? special : plain;
      const std::vector<float> ref = run(scalar_fn(), p, bias, act, 1, false);
      for (const KernelVariant& kv : host_exact_variants("conv2d_f32")) {
        const Conv2dF32Fn fn = kv.as<Conv2dF32Fn>();
        const std::string what = std::string(kv.name) + " " + describe(s) + (bias ? " bias" : "") +
                                 (act == GemmAct::relu ? " relu" : "");
        for (int nth : {1, 2, 3}) {
          ASSERT_TRUE(same_bytes(ref, run(fn, p, bias, act, nth, true))) << what << " nth=" << nth;
        }
        ASSERT_TRUE(same_bytes(ref, run(fn, p, bias, act, 1, false))) << what << " no scratch";
      }
    }
  }
}

TEST(Conv2dF32, VariantsMatchScalarOnEveryKernelStridePaddingAndGroupCase) {
#if defined(DVR_TEST_EMULATED)
  const std::vector<ConvShape> shapes = {{1, 5, 6, 3, 17, 3, 1, 1, 1},
                                         {2, 7, 5, 8, 16, 3, 2, 1, 1},
                                         {1, 4, 4, 12, 6, 3, 1, 1, 3},
                                         {1, 6, 7, 20, 20, 3, 2, 1, 20},
                                         {1, 3, 5, 9, 33, 1, 1, 0, 1}};
#else
  const std::vector<ConvShape> shapes = {
      {1, 5, 6, 3, 17, 3, 1, 1, 1},    {2, 7, 5, 8, 16, 3, 2, 1, 1},
      {1, 9, 9, 19, 33, 3, 1, 0, 1},   {1, 8, 11, 16, 48, 3, 2, 0, 1},
      {1, 4, 4, 12, 6, 3, 1, 1, 3},    {2, 6, 5, 8, 12, 3, 2, 1, 2},
      {1, 6, 7, 20, 20, 3, 1, 1, 20},  {1, 6, 7, 20, 20, 3, 2, 1, 20},
      {2, 5, 4, 37, 37, 3, 1, 0, 37},  {1, 3, 5, 9, 33, 1, 1, 0, 1},
      {1, 7, 9, 24, 40, 1, 2, 0, 1},   {1, 1, 1, 5, 7, 3, 1, 1, 1},
      {1, 16, 16, 40, 24, 3, 1, 1, 1}, {1, 5, 5, 6, 10, 3, 1, 1, 2},
      {1, 15, 16, 16, 16, 1, 1, 0, 1}, {1, 9, 8, 33, 33, 3, 2, 1, 33},
      {1, 5, 6, 70, 70, 3, 2, 1, 70}};
#endif
  uint32_t seed = 1;
  for (const ConvShape& s : shapes) {
    expect_variants_match(s, seed++);
    if (HasFatalFailure()) return;
  }
}

TEST(Conv2dF32, ParallelRegionGivesTheSameBytes) {
  for (const ConvShape& s :
       {ConvShape{1, 9, 10, 16, 24, 3, 1, 1, 1}, ConvShape{1, 9, 10, 16, 16, 3, 1, 1, 16}}) {
    const ConvProblem p = make_problem(s, 77, false);
    const std::vector<float> ref = run(scalar_fn(), p, true, GemmAct::relu, 1, false);
    for (const KernelVariant& kv : host_exact_variants("conv2d_f32")) {
      std::vector<float> out(p.out_size(), -7.25f);
      Conv2dF32Args a = p.args(true, GemmAct::relu);
      std::vector<float> scratch(conv2d_f32_scratch_bytes(a, 2) / sizeof(float) + 16);
      a.output = out.data();
      a.scratch = scratch.data();
      const Conv2dF32Fn fn = kv.as<Conv2dF32Fn>();
#pragma omp parallel num_threads(2)
      fn(a, {omp_get_thread_num(), omp_get_num_threads()});
      EXPECT_TRUE(same_bytes(ref, out)) << kv.name << " " << describe(s);
    }
  }
}

// Same bound as the GEMM (test_gemm_f32.cpp): K fused steps and one bias add, each rounding once:
// |out - exact| <= gamma_{K+1} * (sum |x w| + |bias|), gamma_n = n u / (1 - n u), u = 2^-24.
TEST(Conv2dF32, ScalarIsWithinTheFmaChainBoundOfDoublePrecision) {
  for (const ConvShape& s :
       {ConvShape{1, 6, 7, 9, 13, 3, 2, 1, 1}, ConvShape{1, 5, 5, 64, 10, 3, 1, 1, 2},
        ConvShape{2, 5, 6, 11, 11, 3, 1, 1, 11}}) {
    const ConvProblem p = make_problem(s, 5, false);
    const std::vector<float> out = run(scalar_fn(), p, true, GemmAct::none, 1, false);
    const Conv2dF32Args a = p.args(true, GemmAct::none);
    const int64_t oh = conv2d_f32_out_h(a), ow = conv2d_f32_out_w(a);
    const int64_t cig = s.C_in / s.groups, cog = s.C_out / s.groups;
    const double u = std::ldexp(1.0, -24);
    const double n = static_cast<double>(s.K * s.K * cig + 1);
    const double gamma = n * u / (1.0 - n * u);
    for (int64_t b = 0; b < s.batch; ++b) {
      for (int64_t oy = 0; oy < oh; ++oy) {
        for (int64_t ox = 0; ox < ow; ++ox) {
          for (int64_t co = 0; co < s.C_out; ++co) {
            const int64_t g = co / cog;
            double exact = p.bias[co], magnitude = std::fabs(p.bias[co]);
            for (int64_t c = 0; c < cig; ++c) {
              for (int64_t ky = 0; ky < s.K; ++ky) {
                for (int64_t kx = 0; kx < s.K; ++kx) {
                  const int64_t iy = oy * s.stride - s.pad + ky, ix = ox * s.stride - s.pad + kx;
                  if (iy < 0 || iy >= s.H || ix < 0 || ix >= s.W) continue;
                  const double prod =
                      static_cast<double>(p.x[((b * s.H + iy) * s.W + ix) * s.C_in + g * cig + c]) *
                      p.w_oihw[((co * cig + c) * s.K + ky) * s.K + kx];
                  exact += prod;
                  magnitude += std::fabs(prod);
                }
              }
            }
            const float got = out[((b * oh + oy) * ow + ox) * s.C_out + co];
            EXPECT_LE(std::fabs(got - exact), gamma * magnitude) << describe(s);
          }
        }
      }
    }
  }
}

TEST(Conv2dF32, OneByOneConvolutionIsTheGemm) {
  const ConvShape s{2, 5, 7, 19, 21, 1, 1, 0, 1};
  const ConvProblem p = make_problem(s, 9, false);
  const std::vector<float> conv = run(scalar_fn(), p, true, GemmAct::relu, 1, false);
  std::vector<float> gemm(p.out_size(), -7.25f);
  GemmF32Args g;
  g.M = s.batch * s.H * s.W;
  g.N = s.C_out;
  g.K = s.C_in;
  g.A = p.x.data();
  g.lda = s.C_in;
  g.W_packed = p.w_packed.data();
  g.bias = p.bias.data();
  g.C = gemm.data();
  g.ldc = s.C_out;
  g.act = GemmAct::relu;
  gemm_f32_scalar(g, {0, 1});
  EXPECT_TRUE(same_bytes(conv, gemm));
}

TEST(Conv2dF32Pack, PutsEachWeightAtItsGroupPanelAndImToColRow) {
  const ConvShape s{1, 1, 1, 6, 36, 3, 1, 0, 2};  // Cig 3, Cog 18: two panels per group
  const ConvProblem p = make_problem(s, 3, false);
  const int64_t cig = 3, cog = 18, kg = 27;
  for (int64_t co = 0; co < s.C_out; ++co) {
    const int64_t g = co / cog, j = co % cog;
    const float* wg = p.w_packed.data() + g * gemm_f32_packed_size(kg, cog);
    for (int64_t c = 0; c < cig; ++c) {
      for (int64_t ky = 0; ky < 3; ++ky) {
        for (int64_t kx = 0; kx < 3; ++kx) {
          const int64_t k = (ky * 3 + kx) * cig + c;
          EXPECT_EQ(wg[(j / 16 * kg + k) * 16 + j % 16],
                    p.w_oihw[((co * cig + c) * 3 + ky) * 3 + kx]);
        }
      }
    }
    for (int64_t k = 0; k < kg; ++k) EXPECT_EQ(wg[(1 * kg + k) * 16 + 15], 0.0f);  // column 31
  }
}

TEST(Conv2dF32Pack, DepthwiseWeightsAreTapMajorChannelLast) {
  const ConvShape s{1, 1, 1, 5, 5, 3, 1, 0, 5};
  const ConvProblem p = make_problem(s, 4, false);
  ASSERT_EQ(p.w_packed.size(), 45u);
  for (int64_t c = 0; c < 5; ++c) {
    for (int64_t t = 0; t < 9; ++t) EXPECT_EQ(p.w_packed[t * 5 + c], p.w_oihw[c * 9 + t]);
  }
  EXPECT_EQ(conv2d_f32_scratch_bytes(p.args(false, GemmAct::none), 2), 0u);
}

}  // namespace
}  // namespace dvr
