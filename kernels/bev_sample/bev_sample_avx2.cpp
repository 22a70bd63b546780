// AVX2 + FMA BEV sampling: bev_sample_simd.h over 8-lane vectors (64-channel blocks of 8
// accumulators), large outputs written with non-temporal stores.
#include <immintrin.h>

#include "kernels/bev_sample/bev_sample_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

namespace {

struct BevSampleAvx2 : simd::Avx2 {
  static constexpr bool kStreamStores = true;
  static void stream(float* p, V v) { _mm256_stream_ps(p, v); }
  static void store_fence() { _mm_sfence(); }
};

}  // namespace

void bev_sample_avx2(const BevSampleArgs& a, ThreadSlice ts) {
  bev_sample_simd::bev_sample<BevSampleAvx2>(a, ts);
}

void bev_sample_table_avx2(const BevSampleTableArgs& a, ThreadSlice ts) {
  bev_sample_simd::bev_sample_table<BevSampleAvx2>(a, ts);
}

}  // namespace dvr
