#pragma once
// Camera preprocessing: bilinear resize of an 8-bit RGB image and per-channel normalisation.
//
//   y[oy, ox, c] = (bilinear(x[., ., c], sy(oy), sx(ox)) - mean[c]) / std[c]
//
// Bilinear with align_corners = false and no antialiasing, the edge pixel replicated (as
// torch.nn.functional.interpolate(mode="bilinear", align_corners=False)) on the u8 values
// converted to float.
//
// Layouts: image [in_h][in_w][3] u8 (RGB, HWC); output [out_h][out_w][3] f32 (NHWC, one image).
// Source: `view` when it is non-null and bound (view->data non-null), else `image`. A bound view
// (pixel_format.h; the caller checks it with image_view_error) gives exactly the bits of the packed
// RGB image its pixels convert to: rgb rows are read in place at their stride, bgr and nv12 rows
// are converted (pixel_format.h's row converters of the variant's ISA) into the thread's scratch
// before the horizontal pass reads them.
//
// Canonical arithmetic (every variant), per axis of `in` source and `out` output pixels:
//   scale = float(in) / float(out)
//   s = (float(o) + 0.5f) * scale - 0.5f;  s = s > 0 ? s : 0
//   i0 = min(int(s), in - 1);  i1 = i0 < in - 1 ? i0 + 1 : i0
//   l = s - float(i0);  h = 1 - l
// then per output value (hx, lx along x; hy, ly along y; p = the four source values as float):
//   top = hx * p[y0][x0] + lx * p[y0][x1];  bottom = hx * p[y1][x0] + lx * p[y1][x1]
//   v = hy * top + ly * bottom;  y = (v - mean[c]) / std[c]
// (separate multiplies and adds, no FMA; IEEE division). SIMD lanes run over the output row's
// out_w * 3 values, so every variant performs the same operations per value.
//
// Threads split the output rows. Scratch: resize_normalize_scratch_bytes(in_w, out_w, nth) bytes;
// thread ith uses its share for the x taps, the two horizontally interpolated source rows and one
// converted source row (in_w * 3 bytes, reserved whatever the format: it is known at run time).
#include <cstddef>
#include <cstdint>

#include "kernels/core/slice.h"
#include "kernels/image/pixel_format.h"

namespace dvr {

struct ResizeNormalizeArgs {
  const uint8_t* image = nullptr;  // [in_h][in_w][3]
  int32_t in_h = 0, in_w = 0;
  int32_t out_h = 0, out_w = 0;
  const float* mean = nullptr;      // [3], 0-255 scale
  const float* stddev = nullptr;    // [3]
  float* out = nullptr;             // [out_h][out_w][3]
  float* scratch = nullptr;         // resize_normalize_scratch_bytes(in_w, out_w, nth)
  const ImageView* view = nullptr;  // read at run time; bound (data non-null): replaces `image`
};

using ResizeNormalizeFn = void (*)(const ResizeNormalizeArgs& args, ThreadSlice ts);

// One source axis tap: the two source pixels and their weights.
struct ResizeTap {
  int32_t i0 = 0, i1 = 0;
  float h = 1.0f, l = 0.0f;
};

// The canonical tap of output pixel o on an axis of `in` source and `out` output pixels.
static inline ResizeTap resize_tap(int32_t o, int32_t in, int32_t out) {
  const float scale = static_cast<float>(in) / static_cast<float>(out);
  float s = (static_cast<float>(o) + 0.5f) * scale - 0.5f;
  s = s > 0.0f ? s : 0.0f;
  int32_t i0 = static_cast<int32_t>(s);
  i0 = i0 < in - 1 ? i0 : in - 1;
  ResizeTap t;
  t.i0 = i0;
  t.i1 = i0 < in - 1 ? i0 + 1 : i0;
  t.l = s - static_cast<float>(i0);
  t.h = 1.0f - t.l;
  return t;
}

// Floats of scratch per thread: out_w taps (4 words each), two rows of out_w * 3 values and the
// converted source row (in_w * 3 bytes, rounded up to whole floats).
inline int64_t resize_normalize_scratch_floats_per_thread(int64_t in_w, int64_t out_w) {
  return (out_w * 4 + 2 * out_w * 3 + (in_w * 3 + 3) / 4 + 15) / 16 * 16;
}

inline size_t resize_normalize_scratch_bytes(int64_t in_w, int64_t out_w, int nth) {
  return static_cast<size_t>(resize_normalize_scratch_floats_per_thread(in_w, out_w) * nth) *
         sizeof(float);
}

void resize_normalize_scalar(const ResizeNormalizeArgs& args, ThreadSlice ts);
void resize_normalize_avx2(const ResizeNormalizeArgs& args, ThreadSlice ts);
void resize_normalize_neon(const ResizeNormalizeArgs& args, ThreadSlice ts);

}  // namespace dvr
