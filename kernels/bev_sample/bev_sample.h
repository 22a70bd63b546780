#pragma once
// Bilinear sampling of a BEV feature map at ego-frame points (x, y) in metres, fp32.
//
//   out[n, c] = bilinear(bev[., c], px_n, py_n),   px = ((x / R + 1) W - 1) / 2,  py likewise with
//   y and H
//
// i.e. torch's grid_sample at the normalised point (x / R, y / R) with align_corners = false and
// zeros outside, R = half_extent_m (MODEL.md: 128 x 128 cells of 0.5 m, R = 32 m; the cell (i, j)
// centred at x = -R + (2R / W)(j + 0.5), y = -R + (2R / H)(i + 0.5) is read back exactly there).
//
// BEV layout: channel-last, row index follows y, column index follows x:
//   bev[(i * W + j) * C + c]
// Outputs: out[n * ldo + c], ldo >= C. Any C >= 1.
//
// Canonical arithmetic (exact profile; every variant and the table builder):
//   sx = float(W) / (2 R), ox = 0.5f * float(W) - 0.5f   (sy, oy with H): bev_sample_axis()
//   px = fma(x, sx, ox),  py = fma(y, sy, oy)
//   tap = bilinear_tap(px, py, W, H, 1.0f)              (kernels/msda/bilinear.h)
//   acc = +0.0f; for corner k = 0 .. 3 inside the map: acc = fma(tap.w[k], bev[corner k, c], acc)
// SIMD lanes run over the channels.
//
// Two forms, giving identical bits for the same points:
//   bev_sample        points given at run time (the VLA trajectory);
//   bev_sample_table  points fixed by the model (the 8192 x 8 vocabulary waypoints): their taps are
//                     computed once at plan time (bev_sample_table_build) and the run-time kernel
//                     is a gather and weighted sum.
#include <cmath>
#include <cstdint>

#include "kernels/core/slice.h"
#include "kernels/msda/bilinear.h"

namespace dvr {

// The affine map from metres to pixel coordinates on an axis of n cells spanning [-R, R].
// (static inline, as in bilinear.h: each ISA file keeps its own copy.)
struct BevAxis {
  float scale = 0.0f, offset = 0.0f;
};
static inline BevAxis bev_sample_axis(int32_t n, float half_extent_m) {
  return {static_cast<float>(n) / (2.0f * half_extent_m), 0.5f * static_cast<float>(n) - 0.5f};
}

struct BevSampleArgs {
  const float* bev = nullptr;  // [H][W][C]
  int32_t height = 0, width = 0, channels = 0;
  float half_extent_m = 32.0f;
  int64_t points = 0;
  const float* xy = nullptr;  // [points][2]: ego x, y in metres
  float* out = nullptr;       // [points][ldo]
  int64_t ldo = 0;
};

using BevSampleFn = void (*)(const BevSampleArgs& args, ThreadSlice ts);

// One point's taps: index[k] is the pixel (i * W + j) of corner k, or -1 when that corner lies
// outside the map (it is skipped, as in the direct form); weight[k] its weight. Corner order
// (y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1). 32 bytes per point: 2 MiB for the
// 8192 x 8 vocabulary.
struct BevSampleTableEntry {
  int32_t index[4];
  float weight[4];
};

// The canonical taps of ego point (x, y) as a table entry.
static inline BevSampleTableEntry bev_sample_entry(float x, float y, int32_t height, int32_t width,
                                                   BevAxis ax, BevAxis ay) {
  const BilinearTap t = bilinear_tap(std::fma(x, ax.scale, ax.offset),
                                     std::fma(y, ay.scale, ay.offset), width, height, 1.0f);
  BevSampleTableEntry e;
  for (int k = 0; k < 4; ++k) {
    const bool inside = (t.inside >> k) & 1u;
    e.index[k] = inside ? (t.y0 + (k >> 1)) * width + t.x0 + (k & 1) : -1;
    e.weight[k] = inside ? t.w[k] : 0.0f;
  }
  return e;
}

// Plan time, pure: the taps of `points` ego points on an H x W BEV of half extent R, entry n for
// point n. (Visiting the entries sorted by BEV cell was measured: the scattered 1 KiB output rows
// cost more than the corner reuse saves on the real vocabulary, whose order already has locality.)
void bev_sample_table_build(int32_t height, int32_t width, float half_extent_m, int64_t points,
                            const float* xy, BevSampleTableEntry* table);

struct BevSampleTableArgs {
  const float* bev = nullptr;  // [H][W][C]
  int32_t channels = 0;
  int64_t points = 0;
  const BevSampleTableEntry* table = nullptr;  // [points]
  float* out = nullptr;                        // [points][ldo]
  int64_t ldo = 0;
};

using BevSampleTableFn = void (*)(const BevSampleTableArgs& args, ThreadSlice ts);

// Output size beyond which the AVX2 variants write with non-temporal stores (points * ldo floats;
// above half the last-level cache of the target CPUs, the output is evicted before it is read).
constexpr int64_t kBevSampleStreamBytes = int64_t{16} << 20;

// Variants. Threads split the points; every output row belongs to one thread.
void bev_sample_scalar(const BevSampleArgs& args, ThreadSlice ts);
void bev_sample_avx2(const BevSampleArgs& args, ThreadSlice ts);
void bev_sample_neon(const BevSampleArgs& args, ThreadSlice ts);

void bev_sample_table_scalar(const BevSampleTableArgs& args, ThreadSlice ts);
void bev_sample_table_avx2(const BevSampleTableArgs& args, ThreadSlice ts);
void bev_sample_table_neon(const BevSampleTableArgs& args, ThreadSlice ts);

}  // namespace dvr
