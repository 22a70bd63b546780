#pragma once
// Spatial pooling over NHWC (channel-last) fp32 tensors.
//
//   max_pool2d       y[b, oy, ox, c] = max over the window rows [oy s, min(oy s + k, H)) and
//                    columns [ox s, min(ox s + k, W)) of x[b, ., ., c]   (padding 0; the window is
//                    cut at the edge, as PyTorch's ceil_mode = True makes the last one)
//   global_avg_pool  y[b, c] = (sum_p x[b, p, c]) / float(H W)
//
// Layouts: x [batch][H][W][C]; max_pool2d y [batch][OH][OW][C] (OH, OW from pool_out_size);
// global_avg_pool y [batch][C].
//
// Canonical order (every variant; lanes run over channels):
//   max_pool2d       m = the window's first tap; for the other taps in (row, column) order:
//                    m = v > m ? v : m   (a NaN tap never replaces m; -0 and +0 keep the first)
//   global_avg_pool  acc = +0; for p = 0 .. HW-1: acc = acc + x[p]; y = acc / float(HW)
//
// Threads: max_pool2d splits the output rows (batch * OH); global_avg_pool splits (batch, block of
// kPoolChannelBlock channels) units and sums a thread's consecutive blocks of one batch entry
// (up to kPoolChannelsPerPass channels) in one pass over the pixels, so each pass reads contiguous
// runs of every pixel. Every output belongs to one thread.
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int64_t kPoolChannelBlock = 64;
constexpr int64_t kPoolChannelsPerPass = 1024;

// The channel runs one global_avg_pool call sums: consecutive units of one batch entry, at most
// kPoolChannelsPerPass channels each. Calls f(b, c0, c1) in order.
template <class F>
inline void global_avg_pool_runs(int64_t batch, int64_t C, ThreadSlice ts, F f) {
  const int64_t blocks = (C + kPoolChannelBlock - 1) / kPoolChannelBlock;
  const Range units = split_range(batch * blocks, ts);
  const int64_t per_pass = kPoolChannelsPerPass / kPoolChannelBlock;
  for (int64_t u = units.begin; u < units.end;) {
    const int64_t b = u / blocks;
    int64_t end = u + per_pass;
    end = end < units.end ? end : units.end;
    end = end < (b + 1) * blocks ? end : (b + 1) * blocks;
    const int64_t c0 = (u - b * blocks) * kPoolChannelBlock;
    const int64_t c1 = (end - b * blocks) * kPoolChannelBlock;
    f(b, c0, c1 < C ? c1 : C);
    u = end;
  }
}

// Output size of a window k, stride s, padding 0 pool over n inputs; ceil_mode as in PyTorch (the
// last window must start inside the input).
inline int64_t pool_out_size(int64_t n, int64_t k, int64_t s, bool ceil_mode) {
  const int64_t num = n - k + (ceil_mode ? s - 1 : 0);
  int64_t out = (num >= 0 ? num / s : -((-num + s - 1) / s)) + 1;  // floor division
  if (ceil_mode && out > 0 && (out - 1) * s >= n) --out;
  return out > 0 ? out : 0;
}

struct MaxPool2dArgs {
  int64_t batch = 1, H = 0, W = 0, C = 0;
  int64_t kernel = 3, stride = 2;
  int64_t OH = 0, OW = 0;
  const float* x = nullptr;
  float* y = nullptr;
};

struct GlobalAvgPoolArgs {
  int64_t batch = 1, pixels = 0, C = 0;  // pixels = H * W
  const float* x = nullptr;
  float* y = nullptr;
};

using MaxPool2dFn = void (*)(const MaxPool2dArgs& args, ThreadSlice ts);
using GlobalAvgPoolFn = void (*)(const GlobalAvgPoolArgs& args, ThreadSlice ts);

void max_pool2d_scalar(const MaxPool2dArgs& args, ThreadSlice ts);
void max_pool2d_avx2(const MaxPool2dArgs& args, ThreadSlice ts);
void max_pool2d_neon(const MaxPool2dArgs& args, ThreadSlice ts);

void global_avg_pool_scalar(const GlobalAvgPoolArgs& args, ThreadSlice ts);
void global_avg_pool_avx2(const GlobalAvgPoolArgs& args, ThreadSlice ts);
void global_avg_pool_neon(const GlobalAvgPoolArgs& args, ThreadSlice ts);

}  // namespace dvr
