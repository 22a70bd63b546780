#pragma once
// The SIMD form of pixel_format.h's row converters, written once over an integer traits type T
// that each ISA file defines in an anonymous namespace (the float traits of kernels/simd have no
// byte loads, widening or interleaved stores):
//   I                       W int32 lanes, one pixel each (W even)
//   splat, add, sub, mul    int32 lane operations (mul: the low 32 bits, exact here)
//   sar8, clamp255          arithmetic shift right by 8; clamp to [0, 255] (integer max / min)
//   load_y(p)               W luma bytes p[0 .. W) widened to int32
//   load_uv(p, u, v)        W / 2 chroma pairs p[0 .. W): u, v per pixel (each pair twice)
//   store_rgb(p, r, g, b)   W pixels, each lane in [0, 255], to p[0 .. 3 W) interleaved
//   kBgrStep, kBgrSpan      bgr_block converts kBgrStep pixels and touches (reads and writes)
//                           the bytes of kBgrSpan pixels from its start; bytes past the step that
//                           it writes hold no defined value and are written again by the next
//                           step or the scalar tail
//   bgr_block(src, dst)     the byte swap of kBgrStep pixels
// Exactness: the lanes compute pixel_format.h's formula in int32 with no overflow (proved there),
// so the order of the additions does not matter and every variant equals the scalar reference;
// the pixels past the last full step go through the shared scalar tail (pixel_rows.h).
#include <cstdint>

#include "kernels/image/pixel_format.h"
#include "kernels/image/pixel_rows.h"

namespace dvr::pixel_simd {

template <class T>
void nv12_row_to_rgb(const uint8_t* y, const uint8_t* uv, int32_t w, uint8_t* out) {
  using I = typename T::I;
  const I k16 = T::splat(16), k128 = T::splat(128);
  const I k298 = T::splat(298), k409 = T::splat(409), k100 = T::splat(100);
  const I k208 = T::splat(208), k516 = T::splat(516);
  int32_t x = 0;
  for (; x + T::W <= w; x += T::W) {  // x is a multiple of W, so even: chroma pairs start at x
    const I c = T::sub(T::load_y(y + x), k16);
    I u, v;
    T::load_uv(uv + x, u, v);
    const I d = T::sub(u, k128), e = T::sub(v, k128);
    const I base = T::add(T::mul(k298, c), k128);
    const I r = T::add(base, T::mul(k409, e));
    const I g = T::sub(T::sub(base, T::mul(k100, d)), T::mul(k208, e));
    const I b = T::add(base, T::mul(k516, d));
    T::store_rgb(out + 3 * x, T::clamp255(T::sar8(r)), T::clamp255(T::sar8(g)),
                 T::clamp255(T::sar8(b)));
  }
  pixel_detail::nv12_tail(y, uv, x, w, out);
}

template <class T>
void bgr_row_to_rgb(const uint8_t* bgr, int32_t w, uint8_t* out) {
  int32_t x = 0;
  for (; x + T::kBgrSpan <= w; x += T::kBgrStep) T::bgr_block(bgr + 3 * x, out + 3 * x);
  pixel_detail::bgr_tail(bgr, x, w, out);
}

}  // namespace dvr::pixel_simd
