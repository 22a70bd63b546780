#pragma once
// Row normalisations and the row softmax.
//
//   layer_norm  y = (x - mean) rstd gamma + beta,  mean = S(x) / n,  var = S2(x - mean) / n,
//               rstd = 1 / sqrt(var + eps)                                   (PyTorch LayerNorm)
//   rms_norm    y = (x rstd) w,  rstd = 1 / sqrt(S2(x) / n + eps)           (LLaMA RMSNorm)
//   softmax     y = e / S(e),  e = exp(z - max z),  z = scale x           (one softmax per row)
//
// Layouts: `rows` rows of n floats, row r at x + r ldx (y + r ldy); gamma, beta and w hold n
// floats. y may be x (same stride): every row is read before it is written.
//
// Canonical row sums (identical in every variant; kRowSumLanes = 32):
//   S(v):  s[0..31] = +0; for i = 0 .. n-1 in order: s[i mod 32] = s[i mod 32] + v[i];
//          then the halving tree: for h = 16, 8, 4, 2, 1: for j < h: s[j] = s[j] + s[j + h];
//          the sum is s[0].
//   S2(v): the same with s[i mod 32] = fma(v[i], v[i], s[i mod 32]).
// SIMD lanes are these 32 partial sums (AVX2: 4 registers, AVX-512: 2, NEON: 8); a short last
// chunk is padded with -0 for S (x + -0 == x for every x) and with 0 for S2.
//
// Per element, in this order:
//   layer_norm  d = x - mean; y = fma(d * rstd, gamma, beta)
//   rms_norm    y = (x * rstd) * w
//   softmax     z = x * scale; m = max z; e = exp(z - m) (kernels/math); y = e * (1 / S(e));
//               a row whose maximum is -inf (fully masked) gives +0 everywhere.
// Divisions by n use the float n; 1 / sqrt is an IEEE sqrt followed by an IEEE division.
//
// Bit-exactness holds for every input between variants of one architecture and for finite inputs
// (softmax: and -inf) across architectures; an infinity inside a layer_norm / rms_norm row, or
// +inf in a softmax row, produces the CPU's default NaN, whose bits differ between x86 and ARM.
//
// Threads split the rows (split_range(rows, ts)); each row is computed by one call.
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int kRowSumLanes = 32;

struct LayerNormArgs {
  int64_t rows = 0, n = 0;
  const float* x = nullptr;
  int64_t ldx = 0;
  const float* gamma = nullptr;  // n
  const float* beta = nullptr;   // n
  float eps = 1e-5f;
  float* y = nullptr;
  int64_t ldy = 0;
};

struct RmsNormArgs {
  int64_t rows = 0, n = 0;
  const float* x = nullptr;
  int64_t ldx = 0;
  const float* w = nullptr;  // n
  float eps = 1e-5f;
  float* y = nullptr;
  int64_t ldy = 0;
};

struct SoftmaxArgs {
  int64_t rows = 0, n = 0;
  const float* x = nullptr;
  int64_t ldx = 0;
  float scale = 1.0f;
  float* y = nullptr;
  int64_t ldy = 0;
};

using LayerNormFn = void (*)(const LayerNormArgs& args, ThreadSlice ts);
using RmsNormFn = void (*)(const RmsNormArgs& args, ThreadSlice ts);
using SoftmaxFn = void (*)(const SoftmaxArgs& args, ThreadSlice ts);

void layer_norm_scalar(const LayerNormArgs& args, ThreadSlice ts);
void layer_norm_avx2(const LayerNormArgs& args, ThreadSlice ts);
void layer_norm_avx512(const LayerNormArgs& args, ThreadSlice ts);
void layer_norm_neon(const LayerNormArgs& args, ThreadSlice ts);

void rms_norm_scalar(const RmsNormArgs& args, ThreadSlice ts);
void rms_norm_avx2(const RmsNormArgs& args, ThreadSlice ts);
void rms_norm_avx512(const RmsNormArgs& args, ThreadSlice ts);
void rms_norm_neon(const RmsNormArgs& args, ThreadSlice ts);

void softmax_scalar(const SoftmaxArgs& args, ThreadSlice ts);
void softmax_avx2(const SoftmaxArgs& args, ThreadSlice ts);
void softmax_avx512(const SoftmaxArgs& args, ThreadSlice ts);
void softmax_neon(const SoftmaxArgs& args, ThreadSlice ts);

}  // namespace dvr
