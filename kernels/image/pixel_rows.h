#pragma once
// The parts of the pixel-format conversion every variant shares: the scalar tails of the row
// converters and the walk from a view's row to packed RGB. Internal linkage, as resize_rows.h, so
// each ISA file keeps its own copy.
#include <cstdint>
#include <cstring>

#include "kernels/image/pixel_format.h"

namespace dvr::pixel_detail {

static inline uint8_t clamp255(int32_t v) {
  return static_cast<uint8_t>(v < 0 ? 0 : (v > 255 ? 255 : v));
}

// Pixels [x0, w) of an NV12 row (pixel_format.h's formula).
static inline void nv12_tail(const uint8_t* y, const uint8_t* uv, int32_t x0, int32_t w,
                             uint8_t* out) {
  for (int32_t x = x0; x < w; ++x) {
    const int32_t c = static_cast<int32_t>(y[x]) - 16;
    const int32_t d = static_cast<int32_t>(uv[(x / 2) * 2]) - 128;
    const int32_t e = static_cast<int32_t>(uv[(x / 2) * 2 + 1]) - 128;
    out[3 * x + 0] = clamp255((298 * c + 409 * e + 128) >> 8);
    out[3 * x + 1] = clamp255((298 * c - 100 * d - 208 * e + 128) >> 8);
    out[3 * x + 2] = clamp255((298 * c + 516 * d + 128) >> 8);
  }
}

// Pixels [x0, w) of a BGR row.
static inline void bgr_tail(const uint8_t* bgr, int32_t x0, int32_t w, uint8_t* out) {
  for (int32_t x = x0; x < w; ++x) {
    out[3 * x + 0] = bgr[3 * x + 2];
    out[3 * x + 1] = bgr[3 * x + 1];
    out[3 * x + 2] = bgr[3 * x + 0];
  }
}

struct RowConverters {
  Nv12RowFn nv12;
  BgrRowFn bgr;
};

// Row iy of a bound view (w pixels) as packed RGB: a pointer into the view itself (rgb, read in
// place) or into `conv` (3 * w bytes), where the row is converted (bgr, nv12).
static inline const uint8_t* view_row(const ImageView& v, int32_t iy, int32_t w, uint8_t* conv,
                                      RowConverters rc) {
  const uint8_t* row = v.data + static_cast<int64_t>(iy) * v.stride;
  switch (v.format) {
    case PixelFormat::bgr:
      rc.bgr(row, w, conv);
      return conv;
    case PixelFormat::nv12:
      rc.nv12(row, v.uv + static_cast<int64_t>(iy / 2) * v.uv_stride, w, conv);
      return conv;
    case PixelFormat::rgb:
      break;
  }
  return row;
}

// The whole view to packed RGB [h][w][3].
static inline void image_to_rgb(const ImageView& v, int32_t h, int32_t w, uint8_t* out,
                                RowConverters rc) {
  const int64_t row_bytes = static_cast<int64_t>(w) * 3;
  for (int32_t iy = 0; iy < h; ++iy) {
    uint8_t* dst = out + iy * row_bytes;
    const uint8_t* row = view_row(v, iy, w, dst, rc);
    if (row != dst) std::memcpy(dst, row, static_cast<size_t>(row_bytes));
  }
}

}  // namespace dvr::pixel_detail
