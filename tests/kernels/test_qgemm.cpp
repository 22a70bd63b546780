// Quantised GEMM: the fp16 conversion agrees with the hardware, the activation quantiser follows
// its rule (never -128, ties to even, exact on its own grid) with identical bytes in every variant,
// the packed layouts are pinned by hand-built blocks and round-trip through the dequantiser, every
// qgemm variant equals the scalar reference bit for bit (any shape, thread count, bias, row
// stride), and the scalar reference agrees with a double-precision product of the dequantised
// operands.
#include <gtest/gtest.h>
#include <omp.h>

#if defined(__x86_64__)
#include <immintrin.h>
#else
#include <arm_neon.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "kernels/qgemm/qgemm.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

#if defined(DVR_TEST_EMULATED)
constexpr bool kEmulated = true;
#else
constexpr bool kEmulated = false;
#endif

// 64-byte aligned byte buffer (the planner and the model file guarantee this alignment).
struct Bytes {
  explicit Bytes(int64_t n, uint8_t fill = 0)
      : size(n), ptr(static_cast<uint8_t*>(std::aligned_alloc(64, round(n))), &std::free) {
    std::memset(ptr.get(), fill, static_cast<size_t>(round(n)));
  }
  static size_t round(int64_t n) { return static_cast<size_t>((n + 63) / 64 * 64 + 64); }
  uint8_t* data() const { return ptr.get(); }
  int64_t size;
  std::unique_ptr<uint8_t, decltype(&std::free)> ptr;
};

float fp32_bits(uint32_t u) {
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}
uint32_t bits_of(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

uint16_t hardware_fp16(float f) {
#if defined(__x86_64__)
  // _mm_cvtps_ph rather than _cvtss_sh: clang's _cvtss_sh is a macro with a compound literal,
  // which -Wpedantic rejects.
  const __m128i h = _mm_cvtps_ph(_mm_set_ss(f), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  return static_cast<uint16_t>(_mm_extract_epi16(h, 0));
#else
  const float16x4_t h = vcvt_f16_f32(vdupq_n_f32(f));
  return vget_lane_u16(vreinterpret_u16_f16(h), 0);
#endif
}

float hardware_fp32(uint16_t h) {
#if defined(__x86_64__)
  return _cvtsh_ss(h);
#else
  return vgetq_lane_f32(vcvt_f32_f16(vreinterpret_f16_u16(vdup_n_u16(h))), 0);
#endif
}

bool is_nan16(uint16_t h) { return (h & 0x7c00) == 0x7c00 && (h & 0x3ff) != 0; }

TEST(Fp16, WideningIsExactAndMatchesHardware) {
  for (uint32_t h = 0; h < 65536; ++h) {
    if (is_nan16(static_cast<uint16_t>(h))) continue;
    const float f = fp32_from_fp16(static_cast<uint16_t>(h));
    ASSERT_EQ(bits_of(f), bits_of(hardware_fp32(static_cast<uint16_t>(h)))) << std::hex << h;
    ASSERT_EQ(fp16_from_fp32(f), h) << std::hex << h;
  }
}

TEST(Fp16, NarrowingRoundsToNearestEvenLikeHardware) {
  std::vector<float> values = {0.0f,
                               -0.0f,
                               65504.0f,
                               65519.99f,
                               65520.0f,
                               65536.0f,
                               1e9f,
                               std::numeric_limits<float>::infinity(),
                               5.9604645e-8f,
                               2.9802322e-8f,
                               2.9802326e-8f,
                               8.940697e-8f,
                               6.097555e-5f,
                               6.1035156e-5f,
                               1.0f + 1.0f / 2048,
                               1.0f + 3.0f / 2048,
                               1e-10f};
  // Every tie and near-tie just above and below each fp16 value in a few binades, plus random bits.
  for (uint32_t h : {0x0001u, 0x0155u, 0x03ffu, 0x0400u, 0x3c00u, 0x3c01u, 0x7bfeu}) {
    const uint32_t u = bits_of(fp32_from_fp16(static_cast<uint16_t>(h)));
    for (uint32_t delta : {0x0fffu, 0x1000u, 0x1001u, 0x2000u})
      values.push_back(fp32_bits(u + delta));
  }
  std::mt19937 rng(7);
  const int n = kEmulated ? 20000 : 400000;
  for (int i = 0; i < n; ++i) {
    const uint32_t u = rng();
    const float f = fp32_bits(u);
    if (!std::isnan(f)) values.push_back(f);
  }
  for (float f : values) {
    for (float s : {f, -f}) {
      ASSERT_EQ(fp16_from_fp32(s), hardware_fp16(s)) << std::hexfloat << s;
    }
  }
}

// ---- activation quantiser ----

std::vector<float> random_rows(int64_t M, int64_t K, int64_t ldx, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, 1.0f);
  std::uniform_int_distribution<int> pick(0, 15);
  std::vector<float> x(static_cast<size_t>(M * ldx), 0.0f);
  for (int64_t m = 0; m < M; ++m) {
    for (int64_t b = 0; b < K / 32; ++b) {
      const int kind = pick(rng);
      for (int i = 0; i < 32; ++i) {
        float v = g(rng) * (kind == 0 ? 1e-3f : (kind == 1 ? 300.0f : 1.0f));
        if (kind == 2) v = 0.0f;                                    // all-zero block
        if (kind == 3 && i == 5) v = -40.0f;                        // negative outlier sets amax
        if (kind == 4) v = static_cast<float>((i % 7) - 3) * 0.5f;  // exact ties
        if (kind == 5) v *= 1e-40f;  // subnormal block: d is subnormal and x / d may pass 127
        x[static_cast<size_t>(m * ldx + b * 32 + i)] = v;
      }
    }
  }
  return x;
}

void run_quantizer(QuantizeQ8RowsFn fn, const QuantizeQ8RowsArgs& a, int nth) {
  for (int ith = 0; ith < nth; ++ith) fn(a, {ith, nth});
}

Bytes quantize_scalar(const std::vector<float>& x, int64_t M, int64_t K, int64_t ldx) {
  Bytes out(quantize_q8_rows_bytes(M, K), 0xcd);
  run_quantizer(quantize_q8_rows_scalar, {M, K, x.data(), ldx, out.data()}, 1);
  return out;
}

TEST(QuantizeQ8Rows, EveryVariantWritesIdenticalBytesForAnyThreadCount) {
  const std::vector<KernelVariant> variants = host_exact_variants("quantize_q8_rows");
  ASSERT_FALSE(variants.empty());
  for (int64_t M : {1, 2, 3, 7, 33}) {
    for (int64_t K : {32, 64, 96, 1024}) {
      const int64_t ldx = K + 3;
      const std::vector<float> x = random_rows(M, K, ldx, static_cast<uint32_t>(M * 1000 + K));
      const Bytes ref = quantize_scalar(x, M, K, ldx);
      for (const KernelVariant& kv : variants) {
        for (int nth : {1, 2, 3}) {
          Bytes out(quantize_q8_rows_bytes(M, K), 0x5a);
          run_quantizer(kv.as<QuantizeQ8RowsFn>(), {M, K, x.data(), ldx, out.data()}, nth);
          ASSERT_EQ(std::memcmp(out.data(), ref.data(), static_cast<size_t>(ref.size)), 0)
              << kv.name << " M=" << M << " K=" << K << " nth=" << nth;
        }
      }
    }
  }
}

TEST(QuantizeQ8Rows, CodesNeverReachMinus128AndTheLargestMagnitudeIs127) {
  const int64_t M = 9, K = 256;
  std::vector<float> x = random_rows(M, K, K, 11);
  for (int64_t i = 0; i < M * K; i += 37) x[static_cast<size_t>(i)] = -1e30f;  // extreme negatives
  for (const KernelVariant& kv : host_exact_variants("quantize_q8_rows")) {
    Bytes out(quantize_q8_rows_bytes(M, K));
    run_quantizer(kv.as<QuantizeQ8RowsFn>(), {M, K, x.data(), K, out.data()}, 1);
    for (int64_t m = 0; m < M; ++m) {
      const int8_t* q = q8_row_codes(out.data(), K, m);
      for (int64_t b = 0; b < K / 32; ++b) {
        int amax = 0, sum = 0;
        for (int i = 0; i < 32; ++i) {
          ASSERT_GE(q[b * 32 + i], -127) << kv.name;
          amax = std::max(amax, std::abs(static_cast<int>(q[b * 32 + i])));
          sum += q[b * 32 + i];
        }
        // With a normal scale amax / d is 127 within 2^-23 relative; a subnormal scale only
        // promises the clamp.
        const float d = q8_row_scale(out.data(), K, m, b);
        if (d == 0.0f) {
          EXPECT_EQ(amax, 0) << kv.name << " m=" << m << " b=" << b;
        } else if (d >= std::numeric_limits<float>::min()) {
          EXPECT_EQ(amax, 127) << kv.name << " m=" << m << " b=" << b;
        }
        EXPECT_EQ(sum, q8_row_sum(out.data(), K, m, b)) << kv.name;
      }
    }
  }
}

TEST(QuantizeQ8Rows, HalfwayValuesRoundToEven) {
  // amax = 127 gives d = 1 exactly, so x / d is x and the rounding rule alone decides the code.
  std::vector<float> x(32, 0.0f);
  const float halves[] = {0.5f, 1.5f, 2.5f, -0.5f, -1.5f, -2.5f, 126.5f, 3.49f};
  const int expected[] = {0, 2, 2, 0, -2, -2, 126, 3};
  for (int i = 0; i < 8; ++i) x[static_cast<size_t>(i)] = halves[i];
  x[31] = -127.0f;
  for (const KernelVariant& kv : host_exact_variants("quantize_q8_rows")) {
    Bytes out(quantize_q8_rows_bytes(1, 32));
    run_quantizer(kv.as<QuantizeQ8RowsFn>(), {1, 32, x.data(), 32, out.data()}, 1);
    ASSERT_EQ(q8_row_scale(out.data(), 32, 0, 0), 1.0f) << kv.name;
    const int8_t* q = q8_row_codes(out.data(), 32, 0);
    for (int i = 0; i < 8; ++i) EXPECT_EQ(q[i], expected[i]) << kv.name << " x=" << halves[i];
    EXPECT_EQ(q[31], -127) << kv.name;
  }
}

TEST(QuantizeQ8Rows, ValuesOnAPowerOfTwoGridRoundTripExactly) {
  // With d = 2^e, 127 d and its division by 127 are exact, so quantising q * d returns q and d.
  const int64_t M = 3, K = 96;
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> code(-127, 127);
  std::vector<float> x(static_cast<size_t>(M * K));
  std::vector<int> q_in(x.size());
  for (int64_t m = 0; m < M; ++m) {
    for (int64_t b = 0; b < K / 32; ++b) {
      const float d = std::ldexp(1.0f, static_cast<int>(-10 + 7 * m + 3 * b));
      for (int i = 0; i < 32; ++i) {
        const size_t at = static_cast<size_t>(m * K + b * 32 + i);
        q_in[at] = i == 17 ? (b % 2 ? 127 : -127) : code(rng);
        x[at] = static_cast<float>(q_in[at]) * d;
      }
    }
  }
  for (const KernelVariant& kv : host_exact_variants("quantize_q8_rows")) {
    Bytes out(quantize_q8_rows_bytes(M, K));
    run_quantizer(kv.as<QuantizeQ8RowsFn>(), {M, K, x.data(), K, out.data()}, 1);
    std::vector<float> back(x.size());
    dequantize_q8_rows(out.data(), M, K, back.data(), K);
    for (int64_t m = 0; m < M; ++m) {
      for (int64_t k = 0; k < K; ++k) {
        const size_t at = static_cast<size_t>(m * K + k);
        ASSERT_EQ(q8_row_codes(out.data(), K, m)[k], q_in[at])
            << kv.name << " m=" << m << " k=" << k;
        ASSERT_EQ(bits_of(back[at]), bits_of(x[at])) << kv.name << " m=" << m << " k=" << k;
      }
    }
  }
}

TEST(QuantizeQ8Rows, RequantisingDequantisedRowsKeepsEveryCode) {
  const int64_t M = 5, K = 512;
  const std::vector<float> x = random_rows(M, K, K, 3);
  const Bytes first = quantize_scalar(x, M, K, K);
  std::vector<float> back(x.size());
  dequantize_q8_rows(first.data(), M, K, back.data(), K);
  const Bytes second = quantize_scalar(back, M, K, K);
  for (int64_t m = 0; m < M; ++m)
    ASSERT_EQ(std::memcmp(q8_row_codes(first.data(), K, m), q8_row_codes(second.data(), K, m),
                          static_cast<size_t>(K)),
              0)
        << "m=" << m;
}

// ---- packed weights ----

std::vector<float> random_weights(int64_t N, int64_t K, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, 0.02f);
  std::uniform_int_distribution<int> pick(0, 11);
  std::vector<float> w(static_cast<size_t>(N * K));
  for (int64_t n = 0; n < N; ++n) {
    for (int64_t b = 0; b < K / 32; ++b) {
      const int kind = pick(rng);
      for (int i = 0; i < 32; ++i) {
        float v = g(rng);
        if (kind == 0) v = 0.0f;
        if (kind == 1 && i == 9) v = 0.5f;  // positive extreme (q4_0 scale turns negative)
        if (kind == 2 && i == 30) v = -0.5f;
        w[static_cast<size_t>(n * K + b * 32 + i)] = v;
      }
    }
  }
  return w;
}

Bytes pack(QWeightType t, const std::vector<float>& w, int64_t N, int64_t K) {
  Bytes out(qgemm_packed_bytes(t, N, K), 0xee);
  if (t == QWeightType::q8_0)
    qgemm_pack_q8_0(w.data(), N, K, out.data());
  else
    qgemm_pack_q4_0(w.data(), N, K, out.data());
  return out;
}

// Byte offsets written out from the layout description in qgemm.h.
size_t q8_code_offset(int64_t K, int64_t n, int64_t k) {
  return static_cast<size_t>((n / 16) * qgemm_panel_bytes(QWeightType::q8_0, K) + 512 * (k / 32) +
                             64 * ((k % 32) / 4) + 4 * (n % 16) + k % 4);
}
size_t scale_offset(QWeightType t, int64_t K, int64_t n, int64_t b) {
  return static_cast<size_t>((n / 16) * qgemm_panel_bytes(t, K) +
                             (t == QWeightType::q8_0 ? 512 : 256) * (K / 32) + 32 * b +
                             2 * (n % 16));
}

TEST(QGemmPack, Q8LayoutIsPinnedByAHandBuiltBlock) {
  // Column 17 (panel 1, lane 1) of N = 20, K = 64: w = (k - 31) / 32 for block 1 (amax 1 at k = 63
  // so d = 1/127 rounds to fp16 0x2008), block 0 all zero.
  const int64_t N = 20, K = 64, n = 17;
  std::vector<float> w(static_cast<size_t>(N * K), 0.0f);
  for (int k = 32; k < 64; ++k)
    w[static_cast<size_t>(n * K + k)] = static_cast<float>(k - 31) / 32.0f;
  const Bytes p = pack(QWeightType::q8_0, w, N, K);
  const float d = fp32_from_fp16(0x2008);
  ASSERT_EQ(fp16_from_fp32(1.0f / 127.0f), 0x2008);
  for (int k = 0; k < 64; ++k) {
    const int expect =
        k < 32 ? 0 : static_cast<int>(std::nearbyint(w[static_cast<size_t>(n * K + k)] / d));
    EXPECT_EQ(static_cast<int8_t>(p.data()[q8_code_offset(K, n, k)]), expect) << "k=" << k;
  }
  const uint8_t* s = p.data() + scale_offset(QWeightType::q8_0, K, n, 1);
  EXPECT_EQ(s[0] | (s[1] << 8), 0x2008);
  const uint8_t* s0 = p.data() + scale_offset(QWeightType::q8_0, K, n, 0);
  EXPECT_EQ(s0[0] | (s0[1] << 8), 0);
  // Padding columns 20..31 are zero codes with zero scales.
  for (int64_t pad = N; pad < 32; ++pad)
    for (int k = 0; k < 64; ++k) EXPECT_EQ(p.data()[q8_code_offset(K, pad, k)], 0);
}

TEST(QGemmPack, Q4NibbleOrderIsPinnedByAHandBuiltBlock) {
  // Column 6 of N = 7, K = 32: codes q[k] all different in neighbouring k, the block extreme -8 at
  // k = 0 (so d = -8 / -8 = 1 and every w / d is its code), the bytes written from the layout text.
  const int64_t N = 7, K = 32, n = 6;
  int q[32];
  for (int k = 0; k < 32; ++k) q[k] = k == 0 ? -8 : (k * 5) % 15 - 7;
  std::vector<float> w(static_cast<size_t>(N * K), 0.0f);
  for (int k = 0; k < 32; ++k) w[static_cast<size_t>(n * K + k)] = static_cast<float>(q[k]);
  Bytes hand(qgemm_packed_bytes(QWeightType::q4_0, N, K), 0x00);
  const int64_t so = qgemm_panel_scales_offset(QWeightType::q4_0, K);
  std::memset(hand.data(), 0x88, static_cast<size_t>(so));  // code 0 everywhere else
  for (int c = 0; c < 4; ++c)
    for (int i = 0; i < 4; ++i)
      hand.data()[64 * c + 4 * n + i] =
          static_cast<uint8_t>((q[4 * c + i] + 8) | ((q[16 + 4 * c + i] + 8) << 4));
  hand.data()[so + 2 * n] = 0x00;  // fp16 1.0 = 0x3c00, little-endian
  hand.data()[so + 2 * n + 1] = 0x3c;
  const Bytes p = pack(QWeightType::q4_0, w, N, K);
  for (int64_t i = 0; i < p.size; ++i) ASSERT_EQ(p.data()[i], hand.data()[i]) << "byte " << i;
  std::vector<float> back(static_cast<size_t>(N * K));
  qgemm_dequantize_weights(QWeightType::q4_0, hand.data(), N, K, back.data());
  for (int k = 0; k < 32; ++k)
    EXPECT_EQ(back[static_cast<size_t>(n * K + k)], static_cast<float>(q[k]));
  // Row m of a one-hot activation (127 at k = m, so d = 1) picks code m through the GEMM itself.
  std::vector<float> x(32 * 32, 0.0f);
  for (int m = 0; m < 32; ++m) x[static_cast<size_t>(m * 32 + m)] = 127.0f;
  const Bytes xq = quantize_scalar(x, 32, 32, 32);
  std::vector<float> y(32 * N);
  QGemmArgs a;
  a.M = 32;
  a.N = N;
  a.K = K;
  a.x = xq.data();
  a.w = hand.data();
  a.y = y.data();
  a.ldy = N;
  qgemm_q4_0_scalar(a, {0, 1});
  for (int m = 0; m < 32; ++m)
    EXPECT_EQ(y[static_cast<size_t>(m * N + n)], 127.0f * q[m]) << "k=" << m;
}

TEST(QGemmPack, DequantisedWeightsAreWithinHalfAStepAndRepackIdentically) {
  for (QWeightType t : {QWeightType::q8_0, QWeightType::q4_0}) {
    const int64_t N = 37, K = 160;
    const std::vector<float> w = random_weights(N, K, 21);
    const Bytes p = pack(t, w, N, K);
    std::vector<float> back(w.size());
    qgemm_dequantize_weights(t, p.data(), N, K, back.data());
    for (int64_t n = 0; n < N; ++n) {
      for (int64_t b = 0; b < K / 32; ++b) {
        const uint8_t* s = p.data() + scale_offset(t, K, n, b);
        const float d = std::fabs(fp32_from_fp16(static_cast<uint16_t>(s[0] | (s[1] << 8))));
        for (int i = 0; i < 32; ++i) {
          const size_t at = static_cast<size_t>(n * K + b * 32 + i);
          // q8_0: nearest code (|w| / d <= 127.07 after fp16 rounding of d). q4_0: nearest code,
          // except values of the sign opposite to the extreme that clamp from 8 to 7.
          const float step = t == QWeightType::q8_0 ? 0.5f : 1.0f;
          EXPECT_LE(std::fabs(w[at] - back[at]), step * d * 1.0001f)
              << qweight_layout_name(t) << " n=" << n << " k=" << b * 32 + i;
        }
      }
    }
    const Bytes again = pack(t, back, N, K);
    EXPECT_EQ(std::memcmp(again.data(), p.data(), static_cast<size_t>(p.size)), 0)
        << qweight_layout_name(t);
  }
}

// ---- qgemm ----

struct Problem {
  int64_t M = 0, N = 0, K = 0, ldy = 0;
  QWeightType type = QWeightType::q8_0;
  Bytes x{1}, w{1};
  std::vector<float> bias;
};

Problem make_problem(QWeightType t, int64_t M, int64_t N, int64_t K, uint32_t seed) {
  Problem p;
  p.M = M;
  p.N = N;
  p.K = K;
  p.ldy = N + 5;
  p.type = t;
  const std::vector<float> xf = random_rows(M, K, K, seed);
  p.x = quantize_scalar(xf, M, K, K);
  p.w = pack(t, random_weights(N, K, seed + 1), N, K);
  std::mt19937 rng(seed + 2);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  p.bias.resize(static_cast<size_t>(N));
  for (float& b : p.bias) b = u(rng);
  return p;
}

constexpr float kSentinel = -7.25f;  // y padding (columns N .. ldy) must keep it

QGemmArgs make_args(const Problem& p, bool bias, std::vector<float>& y) {
  y.assign(static_cast<size_t>(p.M * p.ldy), kSentinel);
  QGemmArgs a;
  a.M = p.M;
  a.N = p.N;
  a.K = p.K;
  a.x = p.x.data();
  a.w = p.w.data();
  a.bias = bias ? p.bias.data() : nullptr;
  a.y = y.data();
  a.ldy = p.ldy;
  return a;
}

const char* op_name(QWeightType t) { return t == QWeightType::q8_0 ? "qgemm_q8_0" : "qgemm_q4_0"; }
QGemmFn scalar_fn(QWeightType t) {
  return t == QWeightType::q8_0 ? qgemm_q8_0_scalar : qgemm_q4_0_scalar;
}

std::vector<float> run_scalar(const Problem& p, bool bias) {
  std::vector<float> y;
  scalar_fn(p.type)(make_args(p, bias, y), {0, 1});
  return y;
}

std::string describe(const Problem& p, bool bias) {
  return std::string(qweight_layout_name(p.type)) + " M=" + std::to_string(p.M) +
         " N=" + std::to_string(p.N) + " K=" + std::to_string(p.K) + (bias ? " bias" : "");
}

struct Sweep {
  std::vector<int64_t> M, N, K;
};

Sweep exactness_sweep() {
  // M: GEMV, tiny, every tail of the 4- and 6-row tiles, past one 96-row unit; N: tails of the
  // 4/8/16-column vectors, 16-column panels and 64-column units (1..8 vectors of a 64-column
  // single-row tile); K: 1..3 blocks.
  if (kEmulated) return {{1, 2, 3, 5, 7, 98}, {1, 5, 16, 19, 70}, {32, 96}};
  return {{1, 2, 3, 4, 5, 6, 7, 9, 13, 97, 129},
          {1, 7, 8, 15, 16, 17, 33, 40, 47, 55, 64, 83, 130},
          {32, 64, 96}};
}

void expect_variants_match_scalar(const Problem& p) {
  for (bool bias : {false, true}) {
    const std::vector<float> ref = run_scalar(p, bias);
    for (int64_t m = 0; m < p.M; ++m)
      for (int64_t n = p.N; n < p.ldy; ++n)
        ASSERT_EQ(ref[static_cast<size_t>(m * p.ldy + n)], kSentinel) << describe(p, bias);
    for (const KernelVariant& kv : host_exact_variants(op_name(p.type))) {
      for (int nth : {1, 2, 3}) {
        std::vector<float> y;
        const QGemmArgs a = make_args(p, bias, y);
        for (int ith = 0; ith < nth; ++ith) kv.as<QGemmFn>()(a, {ith, nth});
        ASSERT_EQ(std::memcmp(y.data(), ref.data(), ref.size() * sizeof(float)), 0)
            << kv.name << " nth=" << nth << " " << describe(p, bias);
      }
    }
  }
}

TEST(QGemmUnits, CoverEveryOutputExactlyOnceAndSplitIntoContiguousRangesOfEqualWork) {
  for (int64_t M : {1, 2, 95, 96, 97, 383, 384, 385, 1100}) {
    for (int64_t N : {1, 63, 64, 65, 200}) {
      std::vector<int> seen(static_cast<size_t>(M * N), 0);
      const int64_t count = qgemm_unit_count(M, N);
      for (int64_t u = 0; u < count; ++u) {
        const QGemmUnit unit = qgemm_unit(M, N, u);
        ASSERT_LT(unit.r0, unit.r1) << "M=" << M << " N=" << N << " u=" << u;
        ASSERT_LT(unit.c0, unit.c1) << "M=" << M << " N=" << N << " u=" << u;
        for (int64_t m = unit.r0; m < unit.r1; ++m)
          for (int64_t n = unit.c0; n < unit.c1; ++n) ++seen[static_cast<size_t>(m * N + n)];
      }
      for (size_t i = 0; i < seen.size(); ++i)
        ASSERT_EQ(seen[i], 1) << "M=" << M << " N=" << N << " element " << i;
      // The closed-form work before each unit against the sum of the units' sizes.
      int64_t done = 0;
      for (int64_t u = 0; u < count; ++u) {
        ASSERT_EQ(qgemm_units_work(M, N, u), done) << "M=" << M << " N=" << N << " u=" << u;
        const QGemmUnit unit = qgemm_unit(M, N, u);
        done += (unit.r1 - unit.r0) * (unit.c1 - unit.c0);
      }
      ASSERT_EQ(done, M * N);
      for (int nth : {2, 3}) {
        int64_t next = 0;
        for (int ith = 0; ith < nth; ++ith) {
          const Range r = qgemm_unit_range(M, N, {ith, nth});
          EXPECT_EQ(r.begin, next) << "M=" << M << " N=" << N << " nth=" << nth;
          next = r.end;
          // Cut at the first unit by which (ith + 1) / nth of the elements are done.
          const int64_t target = M * N * (ith + 1);
          if (r.end < count) {
            EXPECT_GE(qgemm_units_work(M, N, r.end) * nth, target);
          }
          if (r.end > 0) {
            EXPECT_LT(qgemm_units_work(M, N, r.end - 1) * nth, target);
          }
        }
        EXPECT_EQ(next, count);
      }
    }
  }
}

TEST(QGemm, EveryVariantMatchesScalarBitForBitOverTheShapeSweep) {
  const Sweep s = exactness_sweep();
  uint32_t seed = 100;
  for (QWeightType t : {QWeightType::q8_0, QWeightType::q4_0})
    for (int64_t K : s.K)
      for (int64_t M : s.M)
        for (int64_t N : s.N) expect_variants_match_scalar(make_problem(t, M, N, K, ++seed));
}

TEST(QGemm, EveryVariantMatchesScalarAtLlamaSizedK) {
  // Long block chains, for the single-row stream and for several row tiles.
  const int64_t K = kEmulated ? 1024 : 4096;
  for (QWeightType t : {QWeightType::q8_0, QWeightType::q4_0}) {
    expect_variants_match_scalar(make_problem(t, 1, 70, K, 7));
    expect_variants_match_scalar(make_problem(t, kEmulated ? 7 : 13, 33, K, 8));
  }
}

TEST(QGemm, EveryVariantMatchesScalarAcrossRowGroups) {
  // More rows than one 384-row group: units of the second group and a short last row block.
  for (QWeightType t : {QWeightType::q8_0, QWeightType::q4_0})
    expect_variants_match_scalar(make_problem(t, kEmulated ? 390 : 500, 150, 64, 9));
}

TEST(QGemm, TwoOpenMpThreadsGiveTheScalarBytes) {
  for (QWeightType t : {QWeightType::q8_0, QWeightType::q4_0}) {
    const Problem p = make_problem(t, kEmulated ? 37 : 129, 83, 256, 31);
    const std::vector<float> ref = run_scalar(p, true);
    for (const KernelVariant& kv : host_exact_variants(op_name(t))) {
      std::vector<float> y;
      const QGemmArgs a = make_args(p, true, y);
      const QGemmFn fn = kv.as<QGemmFn>();
      int threads = 0;
#pragma omp parallel num_threads(2)
      {
#pragma omp single
        threads = omp_get_num_threads();
        fn(a, {omp_get_thread_num(), omp_get_num_threads()});
      }
      EXPECT_EQ(threads, 2);
      ASSERT_EQ(std::memcmp(y.data(), ref.data(), ref.size() * sizeof(float)), 0) << kv.name;
    }
  }
}

TEST(QGemm, ScalarAgreesWithADoublePrecisionProductOfTheDequantisedOperands) {
  // The integer block sums are exact; the float part is K/32 fma steps, each with one rounded
  // scale product, then the bias addition. A standard forward bound for that chain is
  //   |y - y_exact| <= (K/32 + 2) * 2^-24 * (sum_k |x_k w_k| + |bias|),
  // with x and w the dequantised operands, evaluated here in double.
  for (QWeightType t : {QWeightType::q8_0, QWeightType::q4_0}) {
    for (int64_t K : {32, 288, 4096}) {
      const Problem p = make_problem(t, 3, 21, K, static_cast<uint32_t>(K));
      const std::vector<float> y = run_scalar(p, true);
      std::vector<float> w(static_cast<size_t>(p.N * K));
      qgemm_dequantize_weights(t, p.w.data(), p.N, K, w.data());
      for (int64_t m = 0; m < p.M; ++m) {
        const int8_t* q = q8_row_codes(p.x.data(), K, m);
        for (int64_t n = 0; n < p.N; ++n) {
          double exact = p.bias[static_cast<size_t>(n)];
          double magnitude = std::fabs(exact);
          for (int64_t k = 0; k < K; ++k) {
            const double xv = static_cast<double>(q[k]) * q8_row_scale(p.x.data(), K, m, k / 32);
            const double term = xv * w[static_cast<size_t>(n * K + k)];
            exact += term;
            magnitude += std::fabs(term);
          }
          const double tol = static_cast<double>(K / 32 + 2) * std::ldexp(1.0, -24) * magnitude;
          EXPECT_NEAR(y[static_cast<size_t>(m * p.ldy + n)], exact, tol)
              << describe(p, true) << " m=" << m << " n=" << n;
        }
      }
    }
  }
}

TEST(QGemm, HostOffersAVariantPerSimdLevel) {
  for (const char* op : {"qgemm_q8_0", "qgemm_q4_0"}) {
    const std::vector<KernelVariant> v = host_exact_variants(op);
    ASSERT_FALSE(v.empty());
    EXPECT_TRUE(level_is_scalar(v.front().level)) << op;
    EXPECT_GE(v.size(), 2u) << op << ": no SIMD variant runs on this host";
  }
}

}  // namespace
}  // namespace dvr
