#pragma once
// The SIMD form of resize_normalize.h, written once over a vector-traits type T (kernels/simd: V,
// W, load, store, splat, add, sub, mul, div) and instantiated by resize_normalize_avx2.cpp and
// resize_normalize_neon.cpp (T lives in an anonymous namespace there, so every instantiation stays
// inside its file). The x taps, the horizontal pass and the row walk are resize_rows.h's, shared
// with the scalar reference; only the vertical pass and the normalisation are vectorised here.
//
// Lanes run over the output row's out_w * 3 values, 3 W at a time (W pixels): mean and std are laid
// out over three registers in the channel pattern c = j mod 3, so each lane subtracts and divides
// by its own channel's values. Exactness: each lane performs resize_normalize.h's operations for
// its value in the same order (separate multiplies and adds, no FMA), so the arithmetic of a lane
// never depends on W and every variant is bit-identical to the scalar reference.
#include <cstdint>

#include "kernels/image/resize_normalize.h"
#include "kernels/image/resize_rows.h"

namespace dvr::image_simd {

// rc: the row converters of T's ISA (pixel_format.h), for a bound bgr or nv12 view.
template <class T>
void resize_normalize(const ResizeNormalizeArgs& a, ThreadSlice ts,
                      pixel_detail::RowConverters rc) {
  using V = typename T::V;
  constexpr int kStep = 3 * T::W;  // values per step: W pixels of 3 channels
  const int64_t n = static_cast<int64_t>(a.out_w) * 3;
  alignas(64) float mean_pattern[kStep], std_pattern[kStep];
  for (int j = 0; j < kStep; ++j) {
    mean_pattern[j] = a.mean[j % 3];
    std_pattern[j] = a.stddev[j % 3];
  }
  V mean[3], stdv[3];
  for (int k = 0; k < 3; ++k) {
    mean[k] = T::load(mean_pattern + T::W * k);
    stdv[k] = T::load(std_pattern + T::W * k);
  }
  resize_detail::for_each_row(
      a, ts, rc, [&](const float* top, const float* bottom, float hy, float ly, float* out) {
        const V vh = T::splat(hy), vl = T::splat(ly);
        int64_t j = 0;
        for (; j + kStep <= n; j += kStep) {
          for (int k = 0; k < 3; ++k) {
            const V t = T::load(top + j + T::W * k);
            const V b = T::load(bottom + j + T::W * k);
            const V v = T::add(T::mul(vh, t), T::mul(vl, b));
            T::store(out + j + T::W * k, T::div(T::sub(v, mean[k]), stdv[k]));
          }
        }
        resize_detail::vertical_tail(top, bottom, hy, ly, a.mean, a.stddev, j, n, out);
      });
}

}  // namespace dvr::image_simd
