// Reference row converters and image_to_rgb, and image_view_error (see pixel_format.h).
#include "kernels/image/pixel_format.h"
#include "kernels/image/pixel_rows.h"

namespace dvr {

const char* image_view_error(const ImageView& v, int64_t h, int64_t w) {
  if (h <= 0 || w <= 0) return "image size must be positive";
  if (v.format != PixelFormat::rgb && v.format != PixelFormat::bgr && v.format != PixelFormat::nv12)
    return "image view has an unknown pixel format";
  if (!v.data) return "image view has no pixel data (data is null)";
  if (v.format == PixelFormat::nv12) {
    if (v.stride < w) return "NV12 image view: Y plane stride is smaller than the width";
    if (!v.uv) return "NV12 image view has no chroma plane (uv is null)";
    if (v.uv_stride < (w + 1) / 2 * 2)
      return "NV12 image view: UV plane stride is smaller than 2 * ceil(width / 2) bytes";
    return nullptr;
  }
  if (v.stride < 3 * w) return "RGB/BGR image view: row stride is smaller than 3 * width bytes";
  return nullptr;
}

// The specification of the conversion: pixel_format.h's formula, one pixel at a time.
void nv12_row_to_rgb_scalar(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out) {
  for (int32_t x = 0; x < w; ++x) {
    const int32_t c = static_cast<int32_t>(y[x]) - 16;
    const int32_t d = static_cast<int32_t>(uv[(x / 2) * 2]) - 128;
    const int32_t e = static_cast<int32_t>(uv[(x / 2) * 2 + 1]) - 128;
    const int32_t r = (298 * c + 409 * e + 128) >> 8;
    const int32_t g = (298 * c - 100 * d - 208 * e + 128) >> 8;
    const int32_t b = (298 * c + 516 * d + 128) >> 8;
    out[3 * x + 0] = static_cast<uint8_t>(r < 0 ? 0 : (r > 255 ? 255 : r));
    out[3 * x + 1] = static_cast<uint8_t>(g < 0 ? 0 : (g > 255 ? 255 : g));
    out[3 * x + 2] = static_cast<uint8_t>(b < 0 ? 0 : (b > 255 ? 255 : b));
  }
}

void bgr_row_to_rgb_scalar(const uint8_t* bgr, int32_t w, uint8_t* out) {
  for (int32_t x = 0; x < w; ++x) {
    out[3 * x + 0] = bgr[3 * x + 2];
    out[3 * x + 1] = bgr[3 * x + 1];
    out[3 * x + 2] = bgr[3 * x + 0];
  }
}

void image_to_rgb_scalar(const ImageView& v, int32_t h, int32_t w, uint8_t* out) {
  pixel_detail::image_to_rgb(v, h, w, out, {nv12_row_to_rgb_scalar, bgr_row_to_rgb_scalar});
}

}  // namespace dvr
