#pragma once
// The SIMD form of pool.h, written once over a vector-traits type T (kernels/simd: V, W, load,
// store, splat, add, div, greater, select) and instantiated by pool_avx2.cpp and pool_neon.cpp (T
// lives in an anonymous namespace there, so every instantiation stays inside its file). Lanes run
// over channels; the last C % W channels use the scalar operations of pool_scalar.cpp.
//
// Exactness: each lane performs pool.h's canonical order for its channel, so the arithmetic of a
// lane never depends on W and every variant is bit-identical to the scalar reference. The window
// maximum stays a compare-and-select (m = v > m ? v : m, not T::max): a NaN tap must never replace
// m and -0 / +0 must keep the first tap, which the hardware max rules do not give on every ISA.
#include <algorithm>
#include <cstdint>

#include "kernels/pool/pool.h"

namespace dvr::pool_simd {

template <class T>
void max_pool2d(const MaxPool2dArgs& a, ThreadSlice ts) {
  using V = typename T::V;
  const Range rows = split_range(a.batch * a.OH, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const int64_t b = r / a.OH, oy = r % a.OH;
    const int64_t y0 = oy * a.stride, y1 = std::min(y0 + a.kernel, a.H);
    for (int64_t ox = 0; ox < a.OW; ++ox) {
      const int64_t x0 = ox * a.stride, x1 = std::min(x0 + a.kernel, a.W);
      float* out = a.y + (r * a.OW + ox) * a.C;
      const float* first = a.x + ((b * a.H + y0) * a.W + x0) * a.C;
      const int64_t row_step = a.W * a.C;
      int64_t c = 0;
      for (; c + T::W <= a.C; c += T::W) {
        V m = T::load(first + c);
        const float* row = first + c;  // tap (iy, x0)
        for (int64_t iy = y0; iy < y1; ++iy, row += row_step) {
          const float* tap = row;
          for (int64_t ix = x0; ix < x1; ++ix, tap += a.C) {
            const V v = T::load(tap);
            m = T::select(T::greater(v, m), v, m);
          }
        }
        T::store(out + c, m);
      }
      for (; c < a.C; ++c) {
        float m = first[c];
        for (int64_t iy = y0; iy < y1; ++iy) {
          for (int64_t ix = x0; ix < x1; ++ix) {
            const float v = a.x[((b * a.H + iy) * a.W + ix) * a.C + c];
            m = v > m ? v : m;
          }
        }
        out[c] = m;
      }
    }
  }
}

template <class T>
void global_avg_pool(const GlobalAvgPoolArgs& a, ThreadSlice ts) {
  const float count = static_cast<float>(a.pixels);
  const typename T::V vcount = T::splat(count);
  global_avg_pool_runs(a.batch, a.C, ts, [&](int64_t b, int64_t c0, int64_t c1) {
    alignas(64) float acc[kPoolChannelsPerPass];
    const int64_t n = c1 - c0, nv = n / T::W * T::W;
    for (int64_t c = 0; c < n; ++c) acc[c] = 0.0f;
    const float* x = a.x + b * a.pixels * a.C + c0;
    for (int64_t p = 0; p < a.pixels; ++p) {
      const float* row = x + p * a.C;
      for (int64_t c = 0; c < nv; c += T::W)
        T::store(acc + c, T::add(T::load(acc + c), T::load(row + c)));
      for (int64_t c = nv; c < n; ++c) acc[c] = acc[c] + row[c];
    }
    float* y = a.y + b * a.C + c0;
    for (int64_t c = 0; c < nv; c += T::W) T::store(y + c, T::div(T::load(acc + c), vcount));
    for (int64_t c = nv; c < n; ++c) y[c] = acc[c] / count;
  });
}

}  // namespace dvr::pool_simd
