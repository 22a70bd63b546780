#pragma once
// Element-wise ops with a broadcast operand, fp32.
//
//   add_rows            y[r, j] = act((x[r, j] + e[j]) + e2[j])      e2 optional; act none | relu
//                       (embeddings added to every row: level / camera embeddings of the neck, the
//                       ego half of the planning head's fusion layer)
//   channel_gate        y[b, p, c] = x[b, p, c] * hsigmoid(g[b, c]) (+ r[b, p, c])   (VoVNet eSE)
//                       hsigmoid(t) = min(max(t + 3, 0), 6) / 6
//   sampling_locations  y[q, j] = (ref[q, j mod 2] +) off[q, j] / norm[j]
//                       (deformable attention: offsets in pixels of each level -> normalised
//                       sampling locations; norm holds (W_l, H_l) repeated over heads and points)
//
// Canonical arithmetic (every variant, per element, in this order; no FMA):
//   add_rows            t = x + e; [t = t + e2]; relu: t > 0 ? t : +0 (NaN and -0 give +0)
//   channel_gate        t = g + 3; t = t > 0 ? t : +0; t = t < 6 ? t : 6; h = t / 6;
//                       y = x * h; [y = y + r]          (a NaN gate gives h = +0)
//   sampling_locations  d = off / norm[j]; [y = ref + d]
//
// Layouts: row-major, rows of n (or C) contiguous floats. y may be x (in place); channel_gate's y
// may also be r.
//
// Threads: add_rows and sampling_locations split the rows, channel_gate the (b, p) pixels;
// channel_gate computes h for up to kGateChannelChunk channels of a batch entry once and applies it
// to every pixel of its share.
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int64_t kGateChannelChunk = 1024;

struct AddRowsArgs {
  int64_t rows = 0, n = 0;
  const float* x = nullptr;   // [rows][n]
  const float* e = nullptr;   // [n]
  const float* e2 = nullptr;  // [n] or nullptr
  bool relu = false;
  float* y = nullptr;  // [rows][n]
};

struct ChannelGateArgs {
  int64_t batch = 1, pixels = 0, C = 0;
  const float* x = nullptr;         // [batch][pixels][C]
  const float* gate = nullptr;      // [batch][C], before the hsigmoid
  const float* residual = nullptr;  // [batch][pixels][C] or nullptr
  float* y = nullptr;               // [batch][pixels][C]
};

struct SamplingLocationsArgs {
  int64_t rows = 0, n = 0;         // n even: (u, v) pairs
  const float* offsets = nullptr;  // [rows][n]
  const float* norm = nullptr;     // [n]
  const float* ref = nullptr;      // [rows][2] or nullptr
  float* y = nullptr;              // [rows][n]
};

using AddRowsFn = void (*)(const AddRowsArgs& args, ThreadSlice ts);
using ChannelGateFn = void (*)(const ChannelGateArgs& args, ThreadSlice ts);
using SamplingLocationsFn = void (*)(const SamplingLocationsArgs& args, ThreadSlice ts);

void add_rows_scalar(const AddRowsArgs& args, ThreadSlice ts);
void add_rows_avx2(const AddRowsArgs& args, ThreadSlice ts);
void add_rows_neon(const AddRowsArgs& args, ThreadSlice ts);

void channel_gate_scalar(const ChannelGateArgs& args, ThreadSlice ts);
void channel_gate_avx2(const ChannelGateArgs& args, ThreadSlice ts);
void channel_gate_neon(const ChannelGateArgs& args, ThreadSlice ts);

void sampling_locations_scalar(const SamplingLocationsArgs& args, ThreadSlice ts);
void sampling_locations_avx2(const SamplingLocationsArgs& args, ThreadSlice ts);
void sampling_locations_neon(const SamplingLocationsArgs& args, ThreadSlice ts);

}  // namespace dvr
