// mha and flash_attention: every exact variant equals the scalar reference bit for bit for any
// shape, stride, mask and thread count; the scalar references agree with a double-precision
// softmax attention over the full score matrix; causal attention ignores future keys; and with a
// single key tile the two canonical orders coincide.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "kernels/attention/attention.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

constexpr double kEps = 0x1p-24;
constexpr float kNegInf = -std::numeric_limits<float>::infinity();

struct Shape {
  int64_t Lq, Lk, heads, kv_heads, dh;
  bool causal;
};

std::string describe(const Shape& s) {
  return "Lq=" + std::to_string(s.Lq) + " Lk=" + std::to_string(s.Lk) +
         " heads=" + std::to_string(s.heads) + "/" + std::to_string(s.kv_heads) +
         " dh=" + std::to_string(s.dh) + (s.causal ? " causal" : "");
}

struct Problem {
  Shape s;
  int64_t ldq, ldk, ldv, ldo, ldmask;
  std::vector<float> Q, K, V, mask;
};

Problem make_problem(const Shape& s, uint32_t seed) {
  Problem p{s,
            s.heads * s.dh + 3,
            s.kv_heads * s.dh + 1,
            s.kv_heads * s.dh + 5,
            s.heads * s.dh + 2,
            s.Lk + 1,
            {},
            {},
            {},
            {}};
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, 1.0f);
  auto fill = [&](std::vector<float>& v, int64_t rows, int64_t ld, float spread) {
    v.assign(static_cast<size_t>(std::max<int64_t>(rows * ld, 1)), 0.0f);
    for (float& x : v) x = spread * g(rng);
  };
  fill(p.Q, s.Lq, p.ldq, 1.5f);
  fill(p.K, s.Lk, p.ldk, 1.5f);
  fill(p.V, s.Lk, p.ldv, 1.0f);
  fill(p.mask, s.Lq, p.ldmask, 0.5f);
  for (int64_t i = 0; i < s.Lq; ++i)
    for (int64_t j = (i % 3); j < s.Lk; j += 4) p.mask[i * p.ldmask + j] = kNegInf;
  if (s.Lq > 2)
    for (int64_t j = 0; j < s.Lk; ++j) p.mask[2 * p.ldmask + j] = kNegInf;  // fully masked row
  return p;
}

MhaArgs mha_args(const Problem& p, bool masked, float* O, float* scratch) {
  MhaArgs a;
  a.Lq = p.s.Lq;
  a.Lk = p.s.Lk;
  a.heads = p.s.heads;
  a.head_dim = p.s.dh;
  a.Q = p.Q.data();
  a.ldq = p.ldq;
  a.K = p.K.data();
  a.ldk = p.ldk;
  a.V = p.V.data();
  a.ldv = p.ldv;
  a.mask = masked ? p.mask.data() : nullptr;
  a.ldmask = p.ldmask;
  a.scale = attention_scale(p.s.dh);
  a.O = O;
  a.ldo = p.ldo;
  a.scratch = scratch;
  return a;
}

FlashAttentionArgs flash_args(const Problem& p, float* O, float* scratch) {
  FlashAttentionArgs a;
  a.Lq = p.s.Lq;
  a.Lk = p.s.Lk;
  a.heads = p.s.heads;
  a.kv_heads = p.s.kv_heads;
  a.head_dim = p.s.dh;
  a.causal = p.s.causal;
  a.Q = p.Q.data();
  a.ldq = p.ldq;
  a.K = p.K.data();
  a.ldk = p.ldk;
  a.V = p.V.data();
  a.ldv = p.ldv;
  a.scale = attention_scale(p.s.dh);
  a.O = O;
  a.ldo = p.ldo;
  a.scratch = scratch;
  return a;
}

template <class Fn, class Args>
void run_sliced(Fn fn, const Args& a, int nth) {
  for (int ith = 0; ith < nth; ++ith) fn(a, ThreadSlice{ith, nth});
}

std::vector<float> scratch_for(size_t bytes) {
  return std::vector<float>(bytes / sizeof(float) + 16);
}

const Shape kMhaShapes[] = {
    {32, 32, 8, 8, 32, false},  // agent self-attention
    {37, 32, 8, 8, 32, false},  // trajectory queries -> agents (tail rows)
    {5, 1, 2, 2, 8, false},    {9, 33, 3, 3, 16, false}, {21, 70, 2, 2, 20, false},
    {7, 5, 1, 1, 4, false},    {3, 64, 2, 2, 7, false},
};

const Shape kFlashShapes[] = {
    {150, 150, 2, 2, 128, true},  // LLM heads, several key tiles
    {70, 70, 2, 2, 64, false},    // CLIP heads
    {65, 65, 4, 2, 16, true},     // grouped kv heads
    {1, 1, 1, 1, 8, true},       {100, 100, 2, 2, 8, false}, {97, 97, 1, 1, 20, true},
    {40, 100, 2, 2, 32, true},  // queries are the last 40 of 100 positions
    {100, 40, 2, 2, 32, true},  // more queries than keys: the first 60 see nothing
    {33, 129, 1, 1, 12, false},
    {9, 20, 1, 1, 2056, true},  // head dim past kZeroFloats (the plain key loop)
};

TEST(Mha, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("mha");
  ASSERT_TRUE(level_is_scalar(variants.at(0).level));
  for (const Shape& s : kMhaShapes) {
    const Problem p = make_problem(s, uint32_t(s.Lq * 31 + s.Lk));
    for (bool masked : {false, true}) {
      std::vector<float> scratch = scratch_for(mha_scratch_bytes(s.Lk, s.heads, s.dh, 3));
      std::vector<float> want(static_cast<size_t>(s.Lq * p.ldo), -7.25f), got(want.size());
      run_sliced(mha_scalar, mha_args(p, masked, want.data(), scratch.data()), 1);
      for (const KernelVariant& v : variants) {
        for (int nth : {1, 2, 3}) {
          std::fill(got.begin(), got.end(), -7.25f);
          run_sliced(v.as<MhaFn>(), mha_args(p, masked, got.data(), scratch.data()), nth);
          ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size() * sizeof(float)), 0)
              << v.name << " " << describe(s) << (masked ? " masked" : "") << " threads=" << nth;
        }
      }
    }
  }
}

TEST(FlashAttention, EveryVariantMatchesScalarBitForBit) {
  const std::vector<KernelVariant> variants = host_exact_variants("flash_attention");
  ASSERT_TRUE(level_is_scalar(variants.at(0).level));
  for (const Shape& s : kFlashShapes) {
    const Problem p = make_problem(s, uint32_t(s.Lq * 17 + s.dh));
    std::vector<float> scratch = scratch_for(flash_attention_scratch_bytes(s.Lk, s.dh, 3));
    std::vector<float> want(static_cast<size_t>(s.Lq * p.ldo), -7.25f), got(want.size());
    run_sliced(flash_attention_scalar, flash_args(p, want.data(), scratch.data()), 1);
    for (const KernelVariant& v : variants) {
      for (int nth : {1, 2, 3}) {
        std::fill(got.begin(), got.end(), -7.25f);
        run_sliced(v.as<FlashAttentionFn>(), flash_args(p, got.data(), scratch.data()), nth);
        ASSERT_EQ(std::memcmp(want.data(), got.data(), want.size() * sizeof(float)), 0)
            << v.name << " " << describe(s) << " threads=" << nth;
      }
    }
  }
}

// Double-precision attention over the full score matrix. Returns o and, per output, an error
// bound for the float kernels: each score errs by up to dh eps sum_d |q_d k_d| scale (one FMA
// chain), which moves p_j by that much relatively (twice: through s_j and through the maximum);
// the sum l, the p V chain and the rescaling steps add (Lk + Lk/32 + 2 tiles + 10) eps relative to
// sum_j p_j |v_jd| / l.
struct Reference {
  std::vector<double> o, tol;
};

Reference reference_attention(const Problem& p, bool masked, bool flash) {
  const Shape& s = p.s;
  Reference ref{std::vector<double>(static_cast<size_t>(s.Lq * p.ldo), 0.0),
                std::vector<double>(static_cast<size_t>(s.Lq * p.ldo), 0.0)};
  const int64_t group = s.heads / s.kv_heads;
  const double scale = attention_scale(s.dh);
  std::vector<double> sc(static_cast<size_t>(s.Lk)), abs_dot(static_cast<size_t>(s.Lk));
  for (int64_t i = 0; i < s.Lq; ++i) {
    const int64_t visible = flash && s.causal ? std::min(s.Lk, i + (s.Lk - s.Lq) + 1) : s.Lk;
    for (int64_t h = 0; h < s.heads; ++h) {
      const int64_t kvh = h / group;
      double m = -INFINITY, worst_dot = 0;
      for (int64_t j = 0; j < visible; ++j) {
        double acc = 0, aacc = 0;
        for (int64_t d = 0; d < s.dh; ++d) {
          const double t = double(p.Q[i * p.ldq + h * s.dh + d]) * p.K[j * p.ldk + kvh * s.dh + d];
          acc += t;
          aacc += std::fabs(t);
        }
        sc[j] = acc * scale + (masked ? p.mask[i * p.ldmask + j] : 0.0f);
        worst_dot = std::max(worst_dot, aacc * scale);
        m = std::max(m, sc[j]);
      }
      if (visible <= 0 || m == -INFINITY) continue;  // reference output +0
      double l = 0;
      for (int64_t j = 0; j < visible; ++j) l += std::exp(sc[j] - m);
      const double tiles = flash ? double(visible + kFlashKeyTile - 1) / kFlashKeyTile : 1.0;
      const double rel = (2.0 * s.dh * worst_dot + 4.0 * (std::fabs(m) + 1.0) + visible +
                          visible / 32.0 + 2.0 * tiles + 10.0) *
                         kEps;
      for (int64_t d = 0; d < s.dh; ++d) {
        double o = 0, mag = 0;
        for (int64_t j = 0; j < visible; ++j) {
          const double w = std::exp(sc[j] - m) / l;
          o += w * p.V[j * p.ldv + kvh * s.dh + d];
          mag += w * std::fabs(p.V[j * p.ldv + kvh * s.dh + d]);
        }
        ref.o[i * p.ldo + h * s.dh + d] = o;
        ref.tol[i * p.ldo + h * s.dh + d] = rel * mag + 1e-30;
      }
    }
  }
  return ref;
}

void expect_near_reference(const std::vector<float>& got, const Reference& ref, const Problem& p,
                           const std::string& what) {
  for (int64_t i = 0; i < p.s.Lq; ++i) {
    for (int64_t c = 0; c < p.s.heads * p.s.dh; ++c) {
      const size_t k = static_cast<size_t>(i * p.ldo + c);
      ASSERT_NEAR(got[k], ref.o[k], ref.tol[k]) << what << " row " << i << " col " << c;
    }
  }
}

TEST(Mha, ScalarAgreesWithDoublePrecisionSoftmaxAttention) {
  for (const Shape& s : kMhaShapes) {
    const Problem p = make_problem(s, uint32_t(s.Lq * 7 + s.Lk));
    for (bool masked : {false, true}) {
      std::vector<float> scratch = scratch_for(mha_scratch_bytes(s.Lk, s.heads, s.dh, 1));
      std::vector<float> got(static_cast<size_t>(s.Lq * p.ldo), 0.0f);
      run_sliced(mha_scalar, mha_args(p, masked, got.data(), scratch.data()), 1);
      expect_near_reference(got, reference_attention(p, masked, false), p,
                            describe(s) + (masked ? " masked" : ""));
    }
  }
}

TEST(Mha, FullyMaskedRowGivesZeros) {
  const Shape s{6, 10, 2, 2, 8, false};
  const Problem p = make_problem(s, 5);
  for (const KernelVariant& v : host_exact_variants("mha")) {
    std::vector<float> scratch = scratch_for(mha_scratch_bytes(s.Lk, s.heads, s.dh, 1));
    std::vector<float> got(static_cast<size_t>(s.Lq * p.ldo), -7.25f);
    run_sliced(v.as<MhaFn>(), mha_args(p, true, got.data(), scratch.data()), 1);
    for (int64_t c = 0; c < s.heads * s.dh; ++c) EXPECT_EQ(got[2 * p.ldo + c], 0.0f) << v.name;
  }
}

TEST(FlashAttention, ScalarAgreesWithDoublePrecisionSoftmaxAttention) {
  for (const Shape& s : kFlashShapes) {
    const Problem p = make_problem(s, uint32_t(s.Lq * 5 + s.dh));
    std::vector<float> scratch = scratch_for(flash_attention_scratch_bytes(s.Lk, s.dh, 1));
    std::vector<float> got(static_cast<size_t>(s.Lq * p.ldo), 0.0f);
    run_sliced(flash_attention_scalar, flash_args(p, got.data(), scratch.data()), 1);
    expect_near_reference(got, reference_attention(p, false, true), p, describe(s));
  }
}

TEST(FlashAttention, FutureKeysAndValuesDoNotChangeEarlierOutputs) {
  const Shape s{150, 150, 2, 2, 32, true};
  for (const KernelVariant& v : host_exact_variants("flash_attention")) {
    const Problem p = make_problem(s, 3);
    std::vector<float> scratch = scratch_for(flash_attention_scratch_bytes(s.Lk, s.dh, 2));
    std::vector<float> before(static_cast<size_t>(s.Lq * p.ldo), 0.0f), after(before.size());
    run_sliced(v.as<FlashAttentionFn>(), flash_args(p, before.data(), scratch.data()), 2);
    for (int64_t cut : {0, 63, 64, 100}) {
      Problem q = p;
      for (int64_t j = cut + 1; j < s.Lk; ++j) {
        for (int64_t c = 0; c < s.kv_heads * s.dh; ++c) {
          q.K[j * q.ldk + c] = 100.0f + static_cast<float>(c);
          q.V[j * q.ldv + c] = -50.0f;
        }
      }
      run_sliced(v.as<FlashAttentionFn>(), flash_args(q, after.data(), scratch.data()), 2);
      for (int64_t i = 0; i < s.Lq; ++i) {
        const bool same =
            std::memcmp(&before[i * p.ldo], &after[i * p.ldo], s.heads * s.dh * sizeof(float)) == 0;
        if (i <= cut) {
          ASSERT_TRUE(same) << v.name << " output " << i << " changed by keys after " << cut;
        } else {
          ASSERT_FALSE(same) << v.name << " output " << i << " ignores key " << i;
        }
      }
    }
  }
}

// With at most one key tile and no causal mask, flash_attention's order (64-slot tree, chain from
// +0 after alpha = 0) coincides with mha's (32-lane sum, chain from +0): the same bits.
TEST(FlashAttention, SingleKeyTileEqualsMhaBitForBit) {
  for (int64_t lk : {1, 17, 32, 50, 64}) {
    const Shape s{23, lk, 3, 3, 16, false};
    const Problem p = make_problem(s, uint32_t(lk));
    std::vector<float> scratch = scratch_for(std::max(flash_attention_scratch_bytes(s.Lk, s.dh, 1),
                                                      mha_scratch_bytes(s.Lk, s.heads, s.dh, 1)));
    std::vector<float> flash(static_cast<size_t>(s.Lq * p.ldo), 0.0f), mha(flash.size(), 0.0f);
    run_sliced(flash_attention_scalar, flash_args(p, flash.data(), scratch.data()), 1);
    run_sliced(mha_scalar, mha_args(p, false, mha.data(), scratch.data()), 1);
    EXPECT_EQ(std::memcmp(flash.data(), mha.data(), flash.size() * sizeof(float)), 0)
        << "Lk=" << lk;
  }
}

}  // namespace
}  // namespace dvr
