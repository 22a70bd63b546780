#pragma once
// The canonical bilinear tap shared by multi-scale deformable attention (kernels/msda/) and BEV
// sampling (kernels/bev_sample/): where one sample lands on an H x W map and what each of its four
// corners weighs. `align_corners = false` semantics: pixel (row i, column j) has its centre at
// pixel coordinates (x, y) = (j, i), so the normalised image coordinate u in [0, 1] maps to
// x = u * W - 0.5; zero padding: a corner outside the map contributes nothing.
//
// Canonical arithmetic (fp32, every variant performs exactly these IEEE operations):
//   x = clamp(x, -2, W + 1)     as  x = (x > -2) ? x : -2;  x = (x < W + 1) ? x : W + 1
//                               (a NaN coordinate becomes -2, i.e. falls outside; clamping
//                               moves only coordinates whose four corners are all outside)
//   x0 = floor(x);  fx = x - x0;  gx = 1 - fx          (same for y: y0, fy, gy)
//   ay0 = scale * gy;  ay1 = scale * fy
//   w00 = ay0 * gx;  w01 = ay0 * fx;  w10 = ay1 * gx;  w11 = ay1 * fx
// Corner k = 0..3 is (y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1); it is inside when
// 0 <= column < W and 0 <= row < H (bit k of `inside`).
//
// These helpers have internal linkage (static inline) on purpose: every ISA file compiles its own
// copy with its own flags, so no copy built for a wider ISA can be picked by the linker for code
// that runs on a narrower one.
#include <cmath>
#include <cstdint>

namespace dvr {

struct BilinearTap {
  int32_t x0 = 0, y0 = 0;  // top-left corner, may lie outside the map
  float w[4] = {0, 0, 0, 0};
  unsigned inside = 0;  // bit k: corner k lies inside the map
};

// Bilinear tap at pixel coordinates (x, y) on an H x W map, weights multiplied by `scale`.
static inline BilinearTap bilinear_tap(float x, float y, int32_t width, int32_t height,
                                       float scale) {
  const float x_hi = static_cast<float>(width) + 1.0f;
  const float y_hi = static_cast<float>(height) + 1.0f;
  x = x > -2.0f ? x : -2.0f;
  x = x < x_hi ? x : x_hi;
  y = y > -2.0f ? y : -2.0f;
  y = y < y_hi ? y : y_hi;
  const float xf = std::floor(x), yf = std::floor(y);
  const float fx = x - xf, fy = y - yf;
  const float gx = 1.0f - fx, gy = 1.0f - fy;
  const float ay0 = scale * gy, ay1 = scale * fy;
  BilinearTap t;
  t.x0 = static_cast<int32_t>(xf);
  t.y0 = static_cast<int32_t>(yf);
  t.w[0] = ay0 * gx;
  t.w[1] = ay0 * fx;
  t.w[2] = ay1 * gx;
  t.w[3] = ay1 * fx;
  const bool cx0 = t.x0 >= 0 && t.x0 < width, cx1 = t.x0 + 1 >= 0 && t.x0 + 1 < width;
  const bool cy0 = t.y0 >= 0 && t.y0 < height, cy1 = t.y0 + 1 >= 0 && t.y0 + 1 < height;
  t.inside = (cy0 && cx0 ? 1u : 0u) | (cy0 && cx1 ? 2u : 0u) | (cy1 && cx0 ? 4u : 0u) |
             (cy1 && cx1 ? 8u : 0u);
  return t;
}

// Pixel coordinate of a normalised image coordinate u in [0, 1] on an axis of n pixels.
static inline float bilinear_pixel_coord(float u, int32_t n) {
  return std::fma(u, static_cast<float>(n), -0.5f);
}

}  // namespace dvr
