// fp32 GEMM: every exact variant equals the scalar reference bit for bit (any shape, stride, thread
// count, with and without scratch), the scalar reference agrees with a double-precision GEMM within
// the fp32 error bound of its FMA chain, and the two weight packers agree.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "kernels/gemm/gemm_f32.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

struct Shape {
  int64_t M, N, K;
  int64_t lda_pad = 0, ldc_pad = 0;
};

struct Problem {
  Shape s;
  int64_t lda, ldc;
  std::vector<float> A, W, Wp, bias;
};

std::string describe(const Shape& s, bool bias, GemmAct act) {
  return "M=" + std::to_string(s.M) + " N=" + std::to_string(s.N) + " K=" + std::to_string(s.K) +
         " lda=K+" + std::to_string(s.lda_pad) + " ldc=N+" + std::to_string(s.ldc_pad) +
         (bias ? " bias" : "") + (act == GemmAct::relu ? " relu" : "");
}

// Random values in [-1, 1]; with `specials`, some A entries are -0 or NaN, some weights infinite
// and some bias entries -0 (only used with relu, which maps every NaN to +0, so NaN payloads never
// reach a comparison).
Problem make_problem(const Shape& s, uint32_t seed, bool specials) {
  Problem p;
  p.s = s;
  p.lda = s.K + s.lda_pad;
  p.ldc = s.N + s.ldc_pad;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  p.A.resize(static_cast<size_t>(std::max<int64_t>(1, s.M * p.lda)));
  for (float& x : p.A) x = u(rng);
  p.W.resize(static_cast<size_t>(std::max<int64_t>(1, s.K * s.N)));
  for (float& x : p.W) x = u(rng);
  p.bias.resize(static_cast<size_t>(s.N));
  for (float& x : p.bias) x = u(rng);
  if (specials) {
    std::uniform_int_distribution<size_t> pick_a(0, p.A.size() - 1), pick_w(0, p.W.size() - 1);
    for (int i = 0; i < 4; ++i) p.A[pick_a(rng)] = -0.0f;
    p.A[pick_a(rng)] = std::numeric_limits<float>::quiet_NaN();
    if (s.K * s.N > 0) p.W[pick_w(rng)] = std::numeric_limits<float>::infinity();
    p.bias[0] = -0.0f;
  }
  p.Wp.resize(static_cast<size_t>(std::max<int64_t>(1, gemm_f32_packed_size(s.K, s.N))));
  gemm_f32_pack(p.W.data(), s.N, s.K, s.N, p.Wp.data());
  return p;
}

constexpr float kSentinel = -7.25f;  // C padding must keep it: no variant writes beyond N

GemmF32Args make_args(const Problem& p, bool bias, GemmAct act, float* C) {
  GemmF32Args a;
  a.M = p.s.M;
  a.N = p.s.N;
  a.K = p.s.K;
  a.A = p.A.data();
  a.lda = p.lda;
  a.W_packed = p.Wp.data();
  a.bias = bias ? p.bias.data() : nullptr;
  a.C = C;
  a.ldc = p.ldc;
  a.act = act;
  return a;
}

// Calls ith = 0 .. nth-1 one after the other.
std::vector<float> run_sequential(GemmF32Fn fn, const Problem& p, bool bias, GemmAct act, int nth,
                                  bool with_scratch) {
  std::vector<float> C(static_cast<size_t>(p.s.M * p.ldc), kSentinel);
  std::vector<float> scratch(gemm_f32_scratch_bytes(p.s.M, p.s.N, p.s.K, nth) / sizeof(float) + 16);
  GemmF32Args a = make_args(p, bias, act, C.data());
  a.scratch = with_scratch ? scratch.data() : nullptr;
  for (int ith = 0; ith < nth; ++ith) fn(a, {ith, nth});
  return C;
}

std::vector<float> run_parallel_region(GemmF32Fn fn, const Problem& p, bool bias, GemmAct act) {
  std::vector<float> C(static_cast<size_t>(p.s.M * p.ldc), kSentinel);
  std::vector<float> scratch(gemm_f32_scratch_bytes(p.s.M, p.s.N, p.s.K, 2) / sizeof(float) + 16);
  GemmF32Args a = make_args(p, bias, act, C.data());
  a.scratch = scratch.data();
#pragma omp parallel num_threads(2)
  fn(a, {omp_get_thread_num(), omp_get_num_threads()});
  return C;
}

bool same_bytes(const std::vector<float>& x, const std::vector<float>& y) {
  return x.size() == y.size() && std::memcmp(x.data(), y.data(), x.size() * sizeof(float)) == 0;
}

GemmF32Fn scalar_fn() { return host_exact_variants("gemm_f32").front().as<GemmF32Fn>(); }

// Checks every host variant against the scalar reference (nth = 1) for one shape, for all four
// epilogues; `specials` adds NaN / inf / -0 inputs to the relu cases.
void expect_variants_match(const Shape& s, uint32_t seed, bool all_thread_counts) {
  const Problem plain = make_problem(s, seed, false);
  const Problem special = make_problem(s, seed, true);
  for (bool bias : {false, true}) {
    for (GemmAct act : {GemmAct::none, GemmAct::relu}) {
      const Problem& p = act == GemmAct::relu ? special : plain;
      const std::vector<float> ref = run_sequential(scalar_fn(), p, bias, act, 1, false);
      for (const KernelVariant& kv : host_exact_variants("gemm_f32")) {
        const GemmF32Fn fn = kv.as<GemmF32Fn>();
        const std::string what = std::string(kv.name) + " " + describe(s, bias, act);
        for (int nth : {1, 2, 3}) {
          if (!all_thread_counts && nth == 2) continue;
          ASSERT_TRUE(same_bytes(ref, run_sequential(fn, p, bias, act, nth, true)))
              << what << " nth=" << nth;
        }
        ASSERT_TRUE(same_bytes(ref, run_sequential(fn, p, bias, act, 1, false)))
            << what << " without scratch";
      }
    }
  }
}

#if defined(DVR_TEST_EMULATED)
const std::vector<int64_t> kSweepN = {1, 9, 16, 17, 33, 65};
const std::vector<int64_t> kSweepK = {0, 1, 7};
#else
const std::vector<int64_t> kSweepN = {1,  2,  7,  8,  9,  15, 16, 17,  31,
                                      32, 33, 47, 48, 49, 64, 65, 100, 129};
const std::vector<int64_t> kSweepK = {0, 1, 2, 7, 16, 33};
#endif

TEST(GemmF32, VariantsMatchScalarForEveryTileRemainder) {
  // M = 1 .. 29 covers every remainder of 6-, 8- and 14-row tiles and two main tiles of each.
  uint32_t seed = 1;
  for (int64_t M = 1; M <= 29; ++M) {
#if defined(DVR_TEST_EMULATED)
    if (M > 16 && M != 28 && M != 29) continue;
#endif
    for (int64_t N : kSweepN) {
      for (int64_t K : kSweepK) {
        expect_variants_match({M, N, K, (M + N) % 3, (M * N) % 5}, seed++, false);
        if (HasFatalFailure()) return;
      }
    }
  }
}

TEST(GemmF32, VariantsMatchScalarAcrossReductionBlocks) {
  // K around multiples of the 256-step reduction block: the chain continues from C.
#if defined(DVR_TEST_EMULATED)
  const std::vector<int64_t> ks = {255, 257};
  const std::vector<int64_t> ms = {1, 7, 15};
#else
  const std::vector<int64_t> ks = {255, 256, 257, 511, 513, 770};
  const std::vector<int64_t> ms = {1, 5, 6, 7, 14, 15, 29};
#endif
  uint32_t seed = 1000;
  for (int64_t K : ks) {
    for (int64_t M : ms) {
      for (int64_t N : {int64_t{17}, int64_t{48}}) {
        expect_variants_match({M, N, K, 5, 3}, seed++, true);
        if (HasFatalFailure()) return;
      }
    }
  }
}

TEST(GemmF32, VariantsMatchScalarAcrossRowBlocks) {
  // M beyond one packed row block (at most 224 rows), tall and wide splits over threads, and a
  // thread's columns beyond one pass of kGemmNcPanels panels (N > 2048; with K > one K block).
  static_assert(kGemmNcPanels * kGemmNR < 2065, "the wide shapes below must span two passes");
#if defined(DVR_TEST_EMULATED)
  const std::vector<Shape> shapes = {{230, 20, 9, 1, 2}, {40, 300, 5, 0, 0}, {2, 2065, 17, 0, 1}};
#else
  const std::vector<Shape> shapes = {{223, 33, 19, 2, 1}, {225, 70, 300, 0, 4}, {451, 20, 9, 1, 2},
                                     {40, 300, 5, 0, 0},  {3, 1100, 40, 1, 1},  {700, 16, 3, 0, 0},
                                     {9, 4133, 530, 1, 1}};
#endif
  uint32_t seed = 2000;
  for (const Shape& s : shapes) {
    expect_variants_match(s, seed++, true);
    if (HasFatalFailure()) return;
  }
}

TEST(GemmF32, ParallelRegionGivesTheSameBytes) {
  const std::vector<Shape> shapes = {{37, 70, 300, 3, 1}, {300, 40, 20, 0, 0}, {2, 200, 17, 0, 0}};
  uint32_t seed = 3000;
  for (const Shape& s : shapes) {
    const Problem p = make_problem(s, seed++, false);
    const std::vector<float> ref = run_sequential(scalar_fn(), p, true, GemmAct::relu, 1, false);
    for (const KernelVariant& kv : host_exact_variants("gemm_f32")) {
      EXPECT_TRUE(same_bytes(ref, run_parallel_region(kv.as<GemmF32Fn>(), p, true, GemmAct::relu)))
          << kv.name << " " << describe(s, true, GemmAct::relu);
    }
  }
}

TEST(GemmF32, ScalarReluMapsNaNAndNegativeZeroToPositiveZero) {
  Problem p = make_problem({2, 3, 2}, 7, false);
  p.A[0] = std::numeric_limits<float>::quiet_NaN();  // row 0: every output NaN before relu
  p.bias = {-0.0f, -0.0f, -0.0f};
  const std::vector<float> C = run_sequential(scalar_fn(), p, true, GemmAct::relu, 1, false);
  const float plus_zero = 0.0f;
  for (int n = 0; n < 3; ++n) EXPECT_EQ(std::memcmp(&C[n], &plus_zero, sizeof(float)), 0) << n;
  // K = 0: the output is the bias itself; -0 + relu -> +0.
  Problem e = make_problem({1, 3, 0}, 8, false);
  e.bias = {-0.0f, 2.0f, -3.0f};
  const std::vector<float> E = run_sequential(scalar_fn(), e, true, GemmAct::relu, 1, false);
  EXPECT_EQ(std::memcmp(&E[0], &plus_zero, sizeof(float)), 0);
  EXPECT_EQ(E[1], 2.0f);
  EXPECT_EQ(std::memcmp(&E[2], &plus_zero, sizeof(float)), 0);
}

// Each step acc = fma(a, w, acc) rounds once, and the bias add once more, so by the standard
// recursive-summation bound |out - exact| <= gamma_{K+1} * (sum_k |a_k w_k| + |bias|) with
// gamma_n = n u / (1 - n u), u = 2^-24. The double-precision reference is exact to ~K * 2^-53
// relative, far below that bound.
TEST(GemmF32, ScalarIsWithinTheFmaChainBoundOfDoublePrecision) {
  const std::vector<Shape> shapes = {{3, 5, 1}, {7, 33, 100}, {4, 20, 4096}, {2, 17, 11008}};
  uint32_t seed = 4000;
  for (const Shape& s : shapes) {
    const Problem p = make_problem(s, seed++, false);
    const std::vector<float> C = run_sequential(scalar_fn(), p, true, GemmAct::none, 1, false);
    const double u = std::ldexp(1.0, -24);
    const double n = static_cast<double>(s.K + 1);
    const double gamma = n * u / (1.0 - n * u);
    for (int64_t m = 0; m < s.M; ++m) {
      for (int64_t j = 0; j < s.N; ++j) {
        double exact = 0, magnitude = 0;
        for (int64_t k = 0; k < s.K; ++k) {
          const double prod = static_cast<double>(p.A[m * p.lda + k]) * p.W[k * s.N + j];
          exact += prod;
          magnitude += std::fabs(prod);
        }
        exact += p.bias[j];
        magnitude += std::fabs(p.bias[j]);
        EXPECT_LE(std::fabs(C[m * p.ldc + j] - exact), gamma * magnitude)
            << describe(s, true, GemmAct::none) << " m=" << m << " n=" << j;
      }
    }
  }
}

TEST(GemmF32Pack, MatrixAndLinearPackingAgree) {
  for (int64_t K : {1, 5, 40}) {
    for (int64_t N : {1, 15, 16, 17, 50}) {
      const int64_t ldw = N + 3;
      std::vector<float> W(K * ldw), Wt(N * K);
      for (int64_t k = 0; k < K; ++k) {
        for (int64_t n = 0; n < ldw; ++n) W[k * ldw + n] = static_cast<float>(k * 1000 + n + 1);
      }
      for (int64_t n = 0; n < N; ++n) {
        for (int64_t k = 0; k < K; ++k) Wt[n * K + k] = W[k * ldw + n];
      }
      std::vector<float> a(gemm_f32_packed_size(K, N), -1.0f), b(a.size(), -2.0f);
      gemm_f32_pack(W.data(), ldw, K, N, a.data());
      gemm_f32_pack_linear(Wt.data(), N, K, b.data());
      EXPECT_TRUE(same_bytes(a, b)) << "K=" << K << " N=" << N;
    }
  }
}

TEST(GemmF32Pack, PlacesEachWeightInItsPanelAndZeroFillsThePadding) {
  const int64_t K = 3, N = 20;
  std::vector<float> W(K * N);
  for (int64_t i = 0; i < K * N; ++i) W[i] = static_cast<float>(i + 1);
  std::vector<float> out(gemm_f32_packed_size(K, N), -1.0f);
  ASSERT_EQ(out.size(), static_cast<size_t>(K * 32));
  gemm_f32_pack(W.data(), N, K, N, out.data());
  for (int64_t k = 0; k < K; ++k) {
    for (int64_t n = 0; n < 32; ++n) {
      const float expected = n < N ? W[k * N + n] : 0.0f;
      EXPECT_EQ(out[(n / 16) * K * 16 + k * 16 + n % 16], expected) << "k=" << k << " n=" << n;
    }
  }
}

TEST(GemmF32Scratch, GrowsWithThreadsAndStaysWithinOneBlockPerThread) {
  EXPECT_EQ(gemm_f32_scratch_bytes(1000, 64, 1000, 2),
            2 * gemm_f32_scratch_bytes(1000, 64, 1000, 1));
  EXPECT_EQ(gemm_f32_scratch_bytes(100000, 64, 100000, 1),
            static_cast<size_t>(kGemmMc * kGemmKc) * sizeof(float));
  EXPECT_GT(gemm_f32_scratch_bytes(1, 1, 0, 1), 0u);
}

}  // namespace
}  // namespace dvr
