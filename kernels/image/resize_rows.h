#pragma once
// The parts of resize_normalize every variant shares: the x taps, the horizontal pass and the row
// walk (scalar code; the SIMD variants vectorise only the vertical pass, image_simd.h). Internal
// linkage, as kernels/msda/bilinear.h, so each ISA file keeps its own copy.
#include <cstdint>

#include "kernels/image/pixel_rows.h"
#include "kernels/image/resize_normalize.h"

namespace dvr::resize_detail {

struct ThreadScratch {
  ResizeTap* taps;  // [out_w]
  float* row[2];    // [out_w * 3] each: source rows interpolated along x
  uint8_t* conv;    // [in_w * 3]: a bound view's source row converted to RGB
};

static inline ThreadScratch thread_scratch(const ResizeNormalizeArgs& a, ThreadSlice ts) {
  float* base = a.scratch + resize_normalize_scratch_floats_per_thread(a.in_w, a.out_w) * ts.ith;
  ThreadScratch s;
  s.taps = reinterpret_cast<ResizeTap*>(base);
  s.row[0] = base + static_cast<int64_t>(a.out_w) * 4;
  s.row[1] = s.row[0] + static_cast<int64_t>(a.out_w) * 3;
  s.conv = reinterpret_cast<uint8_t*>(s.row[1] + static_cast<int64_t>(a.out_w) * 3);
  return s;
}

static inline void x_taps(const ResizeNormalizeArgs& a, ResizeTap* taps) {
  for (int32_t ox = 0; ox < a.out_w; ++ox) taps[ox] = resize_tap(ox, a.in_w, a.out_w);
}

// Source row iy as packed RGB: args.image's row, or the bound view's (in place or converted into
// s.conv).
static inline const uint8_t* source_row(const ResizeNormalizeArgs& a, const ThreadScratch& s,
                                        pixel_detail::RowConverters rc, int32_t iy) {
  if (a.view && a.view->data) return pixel_detail::view_row(*a.view, iy, a.in_w, s.conv, rc);
  return a.image + static_cast<int64_t>(iy) * a.in_w * 3;
}

// dst[ox * 3 + c] = hx * src[x0][c] + lx * src[x1][c] for the packed RGB source row `src`.
static inline void horizontal(const ResizeNormalizeArgs& a, const ResizeTap* taps,
                              const uint8_t* src, float* dst) {
  for (int32_t ox = 0; ox < a.out_w; ++ox) {
    const ResizeTap t = taps[ox];
    const uint8_t* p0 = src + t.i0 * 3;
    const uint8_t* p1 = src + t.i1 * 3;
    for (int c = 0; c < 3; ++c)
      dst[ox * 3 + c] = t.h * static_cast<float>(p0[c]) + t.l * static_cast<float>(p1[c]);
  }
}

// Calls vertical(top, bottom, hy, ly, out_row) for every output row of this thread's share, with
// the source rows interpolated along x (a row pair shared with the previous output row is reused:
// the values are the same either way). rc: the row converters of the caller's ISA.
template <class Vertical>
static inline void for_each_row(const ResizeNormalizeArgs& a, ThreadSlice ts,
                                pixel_detail::RowConverters rc, Vertical vertical) {
  const Range rows = split_range(a.out_h, ts);
  if (rows.empty()) return;
  ThreadScratch s = thread_scratch(a, ts);
  x_taps(a, s.taps);
  int32_t held[2] = {-1, -1};  // source row in s.row[k]
  for (int64_t oy = rows.begin; oy < rows.end; ++oy) {
    const ResizeTap ty = resize_tap(static_cast<int32_t>(oy), a.in_h, a.out_h);
    if (held[0] != ty.i0) {
      if (held[1] == ty.i0) {
        float* t = s.row[0];
        s.row[0] = s.row[1];
        s.row[1] = t;
        held[0] = held[1];
        held[1] = -1;
      } else {
        horizontal(a, s.taps, source_row(a, s, rc, ty.i0), s.row[0]);
        held[0] = ty.i0;
      }
    }
    if (held[1] != ty.i1) {
      horizontal(a, s.taps, source_row(a, s, rc, ty.i1), s.row[1]);
      held[1] = ty.i1;
    }
    vertical(s.row[0], s.row[1], ty.h, ty.l, a.out + oy * a.out_w * 3);
  }
}

// The scalar vertical pass over values [j0, n) of a row.
static inline void vertical_tail(const float* top, const float* bottom, float hy, float ly,
                                 const float* mean, const float* stdv, int64_t j0, int64_t n,
                                 float* out) {
  for (int64_t j = j0; j < n; ++j) {
    const int c = static_cast<int>(j % 3);
    const float v = hy * top[j] + ly * bottom[j];
    out[j] = (v - mean[c]) / stdv[c];
  }
}

}  // namespace dvr::resize_detail
