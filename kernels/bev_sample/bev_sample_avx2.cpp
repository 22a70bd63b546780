// AVX2 + FMA variant: per point, lanes over channels in blocks of 64 (8 accumulators), then 8, then
// single channels; corners in canonical order within every block. A call whose output exceeds
// kBevSampleStreamBytes writes its 64-channel blocks with non-temporal stores where they are
// 32-byte aligned: that output cannot stay in the caches for its consumer, and streaming saves
// the read of every line before it is written (measured on Zen 5, vocabulary table, 2 threads:
// 1.92 -> 1.48 ms). The values stored are the same.
#include <immintrin.h>

#include <cmath>
#include <cstdint>
#include <type_traits>

#include "kernels/bev_sample/bev_sample.h"

namespace dvr {

namespace {

template <int NV, bool kStream>
inline void block(const float* bev, int32_t channels, const BevSampleTableEntry& e, int32_t c,
                  float* out) {
  __m256 acc[NV];
  for (int i = 0; i < NV; ++i) acc[i] = _mm256_setzero_ps();
  for (int k = 0; k < 4; ++k) {
    if (e.index[k] < 0) continue;
    const __m256 w = _mm256_set1_ps(e.weight[k]);
    const float* px = bev + static_cast<int64_t>(e.index[k]) * channels + c;
    for (int i = 0; i < NV; ++i) acc[i] = _mm256_fmadd_ps(w, _mm256_loadu_ps(px + 8 * i), acc[i]);
  }
  if (kStream && (reinterpret_cast<uintptr_t>(out + c) & 31) == 0) {
    for (int i = 0; i < NV; ++i) _mm256_stream_ps(out + c + 8 * i, acc[i]);
  } else {
    for (int i = 0; i < NV; ++i) _mm256_storeu_ps(out + c + 8 * i, acc[i]);
  }
}

template <bool kStream>
void weighted_sum(const float* bev, int32_t channels, const BevSampleTableEntry& e, float* out) {
  int32_t c = 0;
  for (; c + 64 <= channels; c += 64) block<8, kStream>(bev, channels, e, c, out);
  for (; c + 8 <= channels; c += 8) block<1, false>(bev, channels, e, c, out);
  for (; c < channels; ++c) {
    float acc = 0.0f;
    for (int k = 0; k < 4; ++k) {
      if (e.index[k] >= 0)
        acc = std::fma(e.weight[k], bev[static_cast<int64_t>(e.index[k]) * channels + c], acc);
    }
    out[c] = acc;
  }
}

// Runs run(std::true_type) when the output (points * ldo floats) exceeds kBevSampleStreamBytes,
// then fences: non-temporal stores are weakly ordered, and the fence makes them visible before the
// caller's barrier hands the output to other threads. Otherwise run(std::false_type).
template <class Run>
void with_stores_for(int64_t points, int64_t ldo, Run run) {
  if (points * ldo * static_cast<int64_t>(sizeof(float)) > kBevSampleStreamBytes) {
    run(std::true_type{});
    _mm_sfence();
  } else {
    run(std::false_type{});
  }
}

template <bool kStream>
void sample_direct(const BevSampleArgs& a, ThreadSlice ts) {
  const BevAxis ax = bev_sample_axis(a.width, a.half_extent_m);
  const BevAxis ay = bev_sample_axis(a.height, a.half_extent_m);
  const Range pts = split_range(a.points, ts);
  for (int64_t n = pts.begin; n < pts.end; ++n) {
    const BevSampleTableEntry e =
        bev_sample_entry(a.xy[2 * n], a.xy[2 * n + 1], a.height, a.width, ax, ay);
    weighted_sum<kStream>(a.bev, a.channels, e, a.out + n * a.ldo);
  }
}

template <bool kStream>
void sample_table(const BevSampleTableArgs& a, ThreadSlice ts) {
  const Range pts = split_range(a.points, ts);
  for (int64_t n = pts.begin; n < pts.end; ++n) {
    weighted_sum<kStream>(a.bev, a.channels, a.table[n], a.out + n * a.ldo);
  }
}

}  // namespace

void bev_sample_avx2(const BevSampleArgs& a, ThreadSlice ts) {
  with_stores_for(a.points, a.ldo,
                  [&](auto stream) { sample_direct<decltype(stream)::value>(a, ts); });
}

void bev_sample_table_avx2(const BevSampleTableArgs& a, ThreadSlice ts) {
  with_stores_for(a.points, a.ldo,
                  [&](auto stream) { sample_table<decltype(stream)::value>(a, ts); });
}

}  // namespace dvr
