#pragma once
// Element-wise loops over a vector-traits type T (kernels/simd/vec_*.h): y[i] = f(in_0[i], ...)
// for the floats of one range, written once for every SIMD level.
//
// The last partial vector of a range is the one step that differs between levels:
//   - T with masked loads and stores (tail_mask, load_masked, store_masked; AVX-512 through
//     vec_avx512_tail.h) covers it with one masked vector step: masked-off lanes are neither read
//     nor written, so nothing past the range is touched.
//   - Otherwise (AVX2, NEON: no cheap masked access) the remaining elements go one at a time
//     through the scalar body.
// Both give the same bits, because the vector body performs lane by lane exactly the scalar
// body's operations in the same order (the caller's duty); the arithmetic of a lane never depends
// on W.
#include <cstdint>
#include <type_traits>

namespace dvr::simd {

// True when T has the masked loads and stores described above.
template <class T, class = void>
constexpr bool kMaskedTail = false;
template <class T>
constexpr bool kMaskedTail<T, std::void_t<decltype(T::tail_mask(int64_t{1}))>> = true;

// y[i] = vf(in[i]...) for i in [begin, end); U vectors per step while U W elements remain (the
// loads of a step all come before its stores, so y may be one of the inputs). sf is the scalar
// body for the elements after the last whole vector where T has no masked tail; with a masked
// tail every step after the U-vector ones is masked.
template <class T, int U, class VF, class SF, class... In>
inline void map(int64_t begin, int64_t end, float* y, VF vf, SF sf, const In*... in) {
  using V = typename T::V;
  constexpr int64_t W = T::W;
  int64_t i = begin;
  if constexpr (U > 1) {
    for (; i + U * W <= end; i += U * W) {
      V out[U];
#pragma GCC unroll 8
      for (int u = 0; u < U; ++u) out[u] = vf(T::load(in + i + u * W)...);
#pragma GCC unroll 8
      for (int u = 0; u < U; ++u) T::store(y + i + u * W, out[u]);
    }
  }
  if constexpr (kMaskedTail<T>) {
    static_cast<void>(sf);
    for (; i < end; i += W) {
      const auto k = T::tail_mask(end - i);
      T::store_masked(y + i, k, vf(T::load_masked(k, in + i)...));
    }
  } else {
    for (; i + W <= end; i += W) T::store(y + i, vf(T::load(in + i)...));
    for (; i < end; ++i) y[i] = sf(in[i]...);
  }
}

}  // namespace dvr::simd
