#pragma once
// Data movement without arithmetic: results are copies of input bytes, so every variant is exact.
//
//   concat              out[o] = part_0[o] | part_1[o] | ... : `outer` rows, row o of the output
//                       the concatenation of row o of every part (channel concatenation of NHWC
//                       maps: outer = pixels; flat concatenation: outer = 1)
//   upsample_nearest2x  y[b, oy, ox, c] = x[b, oy / 2, ox / 2, c]  (NHWC, nearest, scale 2)
//
// Layouts: concat parts are [outer][bytes_i] contiguous, the output [outer][sum bytes_i];
// upsample x [batch][H][W][C] f32, y [batch][2H][2W][C].
//
// Threads: concat splits the output bytes evenly (in blocks of kConcatGrain bytes), so a flat
// concatenation of a few large parts is shared as well as a channel concatenation of many pixels;
// upsample splits the output rows (batch * 2H).
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int kConcatMaxParts = 32;
constexpr int64_t kConcatGrain = 256;

struct ConcatArgs {
  int64_t outer = 0;
  int32_t parts = 0;
  const void* src[kConcatMaxParts] = {};
  int64_t bytes[kConcatMaxParts] = {};  // bytes of one row of each part
  void* dst = nullptr;
};

struct UpsampleNearest2xArgs {
  int64_t batch = 1, H = 0, W = 0, C = 0;
  const float* x = nullptr;
  float* y = nullptr;
};

using ConcatFn = void (*)(const ConcatArgs& args, ThreadSlice ts);
using UpsampleNearest2xFn = void (*)(const UpsampleNearest2xArgs& args, ThreadSlice ts);

void concat_scalar(const ConcatArgs& args, ThreadSlice ts);
void upsample_nearest2x_scalar(const UpsampleNearest2xArgs& args, ThreadSlice ts);

}  // namespace dvr
