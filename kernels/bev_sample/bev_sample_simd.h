#pragma once
// The SIMD form of bev_sample.h (bev_sample and bev_sample_table), written once over a
// vector-traits type T and instantiated by bev_sample_avx2.cpp and bev_sample_neon.cpp, each with
// its own ISA flags. T derives from the float traits of kernels/simd/ and lives in an anonymous
// namespace there, so every instantiation stays inside its file.
//
// Per point, lanes over the channels: blocks of 64 channels (64 / W accumulators), then blocks of
// W, then single channels; in every block the corners in canonical order, each an FMA of its
// weight into the accumulators. The arithmetic of a channel never depends on W or on the block it
// falls in, so every variant is bit-identical to bev_sample_scalar.cpp.
//
// Where the ISAs differ: T::kStreamStores. A call whose output exceeds kBevSampleStreamBytes
// writes its 64-channel blocks with non-temporal stores where they are vector-aligned (x86: that
// output cannot stay in the caches for its consumer, and streaming saves the read of every line
// before it is written; measured on Zen 5, vocabulary table, 2 threads: 1.92 -> 1.48 ms), then
// fences. The values stored are the same. The NEON traits have no such stores.
//
// T provides, besides the kernels/simd float traits (V, W, load, store, zero, splat, fmadd):
//   kStreamStores        whether large outputs are streamed
//   stream(p, v)         non-temporal store of a vector at a vector-aligned p (kStreamStores)
//   store_fence()        makes the streamed stores visible before the caller's barrier hands the
//                        output to other threads (kStreamStores)
#include <cmath>
#include <cstdint>
#include <type_traits>

#include "kernels/bev_sample/bev_sample.h"

namespace dvr::bev_sample_simd {

// out[c .. c + NV W) of one point.
template <class T, int NV, bool kStream>
inline void block(const float* bev, int32_t channels, const BevSampleTableEntry& e, int32_t c,
                  float* out) {
  typename T::V acc[NV];
  for (int i = 0; i < NV; ++i) acc[i] = T::zero();
  for (int k = 0; k < 4; ++k) {
    if (e.index[k] < 0) continue;
    const typename T::V w = T::splat(e.weight[k]);
    const float* px = bev + static_cast<int64_t>(e.index[k]) * channels + c;
    for (int i = 0; i < NV; ++i) acc[i] = T::fmadd(w, T::load(px + T::W * i), acc[i]);
  }
  if constexpr (kStream) {
    if (reinterpret_cast<uintptr_t>(out + c) % sizeof(typename T::V) == 0) {
      for (int i = 0; i < NV; ++i) T::stream(out + c + T::W * i, acc[i]);
    } else {
      for (int i = 0; i < NV; ++i) T::store(out + c + T::W * i, acc[i]);
    }
  } else {
    for (int i = 0; i < NV; ++i) T::store(out + c + T::W * i, acc[i]);
  }
}

template <class T, bool kStream>
void weighted_sum(const float* bev, int32_t channels, const BevSampleTableEntry& e, float* out) {
  int32_t c = 0;
  for (; c + 64 <= channels; c += 64) block<T, 64 / T::W, kStream>(bev, channels, e, c, out);
  for (; c + T::W <= channels; c += T::W) block<T, 1, false>(bev, channels, e, c, out);
  for (; c < channels; ++c) {
    float acc = 0.0f;
    for (int k = 0; k < 4; ++k) {
      if (e.index[k] >= 0)
        acc = std::fma(e.weight[k], bev[static_cast<int64_t>(e.index[k]) * channels + c], acc);
    }
    out[c] = acc;
  }
}

// Runs run(std::true_type) when T streams and the output (points * ldo floats) exceeds
// kBevSampleStreamBytes, then fences; otherwise run(std::false_type).
template <class T, class Run>
void with_stores_for(int64_t points, int64_t ldo, Run run) {
  if constexpr (T::kStreamStores) {
    if (points * ldo * static_cast<int64_t>(sizeof(float)) > kBevSampleStreamBytes) {
      run(std::true_type{});
      T::store_fence();
      return;
    }
  }
  run(std::false_type{});
}

template <class T>
void bev_sample(const BevSampleArgs& a, ThreadSlice ts) {
  with_stores_for<T>(a.points, a.ldo, [&](auto stream) {
    const BevAxis ax = bev_sample_axis(a.width, a.half_extent_m);
    const BevAxis ay = bev_sample_axis(a.height, a.half_extent_m);
    const Range pts = split_range(a.points, ts);
    for (int64_t n = pts.begin; n < pts.end; ++n) {
      const BevSampleTableEntry e =
          bev_sample_entry(a.xy[2 * n], a.xy[2 * n + 1], a.height, a.width, ax, ay);
      weighted_sum<T, decltype(stream)::value>(a.bev, a.channels, e, a.out + n * a.ldo);
    }
  });
}

template <class T>
void bev_sample_table(const BevSampleTableArgs& a, ThreadSlice ts) {
  with_stores_for<T>(a.points, a.ldo, [&](auto stream) {
    const Range pts = split_range(a.points, ts);
    for (int64_t n = pts.begin; n < pts.end; ++n) {
      weighted_sum<T, decltype(stream)::value>(a.bev, a.channels, a.table[n], a.out + n * a.ldo);
    }
  });
}

}  // namespace dvr::bev_sample_simd
