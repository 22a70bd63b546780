#pragma once
// Camera pixel formats: a view of an image in the caller's memory, the canonical conversion of
// every format to packed 8-bit RGB, the row converters and the whole-image converter.
//
// Formats:
//   rgb   interleaved R, G, B bytes per pixel, rows `stride` bytes apart;
//   bgr   interleaved B, G, R bytes per pixel, rows `stride` bytes apart; to RGB: the byte swap;
//   nv12  a Y plane of one byte per pixel (rows `stride` apart) and an interleaved chroma plane of
//         one U, V byte pair per 2 x 2 pixel block (rows `uv_stride` apart); the chroma of pixel
//         (x, y) is at uv[(y / 2) * uv_stride + (x / 2) * 2 + {0, 1}].
//
// Canonical NV12 -> RGB (BT.601, limited range, integer; every variant gives these bits): with Y,
// U, V the bytes of a pixel, c = Y - 16, d = U - 128, e = V - 128,
//   R = clamp255((298 c + 409 e + 128) >> 8)
//   G = clamp255((298 c - 100 d - 208 e + 128) >> 8)
//   B = clamp255((298 c + 516 d + 128) >> 8)
// in int32 with an arithmetic (flooring) shift; clamp255 clamps to [0, 255].
//
// No int32 overflows: c is in [-16, 239] and d, e in [-128, 127], so
//   298 c             in [-4768, 71222]
//   409 e, 516 d      in [-52352, 51943] and [-66048, 65532]
//   -100 d, -208 e    in [-12700, 12800] and [-26416, 26624]
// and every partial sum of the three expressions (in any order, the 128 included) lies in
// [-4768 - 66048, 71222 + 65532 + 128] = [-70816, 136882], far inside int32 (|x| < 2^31). Because
// no partial sum overflows, integer addition is exact and associative here, and the SIMD variants
// may add the terms in any order. No variant uses int16 arithmetic (the sums exceed 2^15); bytes
// are widened to int32 lanes before any arithmetic, and the results, after the clamp, narrowed
// back to bytes without saturation effects (they are already in [0, 255]).
//
// Definition of resize_normalize over a view (resize_normalize.h): the bits of resize_normalize
// over the packed RGB image obtained by converting every pixel as above.
#include <cstdint>

namespace dvr {

enum class PixelFormat : uint8_t { rgb = 0, bgr = 1, nv12 = 2 };

// A camera image in the caller's memory. rgb / bgr: `data` holds in_h rows of 3 * in_w bytes,
// `stride` bytes apart (stride >= 3 * in_w). nv12: `data` is the Y plane (in_h rows of in_w
// bytes, `stride` >= in_w apart) and `uv` the interleaved chroma plane (ceil(in_h / 2) rows of
// 2 * ceil(in_w / 2) bytes, U then V, `uv_stride` apart); the chroma of pixel (x, y) is at
// uv[(y / 2) * uv_stride + (x / 2) * 2 + {0, 1}].
struct ImageView {
  const uint8_t* data = nullptr;  // nullptr: not bound (the kernel reads args.image)
  int64_t stride = 0;
  const uint8_t* uv = nullptr;
  int64_t uv_stride = 0;
  PixelFormat format = PixelFormat::rgb;
};

// Checks a view against an image of h x w pixels: non-null planes, strides large enough, a known
// format. Returns nullptr when valid, else a static English message (no allocation).
const char* image_view_error(const ImageView& v, int64_t h, int64_t w);

// Row converters: one row of w pixels to packed RGB (out: 3 * w bytes, not overlapping the
// input). nv12: `y` is the row's w luma bytes and `uv` its chroma row (2 * ceil(w / 2) bytes).
using Nv12RowFn = void (*)(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out);
using BgrRowFn = void (*)(const uint8_t* bgr, int32_t w, uint8_t* out);

void nv12_row_to_rgb_scalar(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out);
void nv12_row_to_rgb_avx2(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out);
void nv12_row_to_rgb_neon(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out);
void bgr_row_to_rgb_scalar(const uint8_t* bgr, int32_t w, uint8_t* out);
void bgr_row_to_rgb_avx2(const uint8_t* bgr, int32_t w, uint8_t* out);
void bgr_row_to_rgb_neon(const uint8_t* bgr, int32_t w, uint8_t* out);

// The whole image: out is [h][w][3] packed RGB (single-threaded; the view must be valid for h x w,
// see image_view_error).
using ImageToRgbFn = void (*)(const ImageView& v, int32_t h, int32_t w, uint8_t* out);

void image_to_rgb_scalar(const ImageView& v, int32_t h, int32_t w, uint8_t* out);
void image_to_rgb_avx2(const ImageView& v, int32_t h, int32_t w, uint8_t* out);
void image_to_rgb_neon(const ImageView& v, int32_t h, int32_t w, uint8_t* out);

}  // namespace dvr
