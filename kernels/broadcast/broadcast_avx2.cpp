// Broadcast ops, AVX2 (8 lanes): instantiations of broadcast_simd.h.
#include <immintrin.h>

#include "kernels/broadcast/broadcast_simd.h"

namespace dvr {

namespace {

struct Avx2 {
  using V = __m256;
  static constexpr int W = 8;
  static V load(const float* p) { return _mm256_loadu_ps(p); }
  static void store(float* p, V v) { _mm256_storeu_ps(p, v); }
  static V splat(float v) { return _mm256_set1_ps(v); }
  static V add(V a, V b) { return _mm256_add_ps(a, b); }
  static V mul(V a, V b) { return _mm256_mul_ps(a, b); }
  static V div(V a, V b) { return _mm256_div_ps(a, b); }
  static V gt(V a, V b) { return _mm256_cmp_ps(a, b, _CMP_GT_OQ); }
  static V select(V mask, V a, V b) { return _mm256_blendv_ps(b, a, mask); }
  static V pair(float u, float v) { return _mm256_setr_ps(u, v, u, v, u, v, u, v); }
};

}  // namespace

void add_rows_avx2(const AddRowsArgs& a, ThreadSlice ts) { broadcast_simd::add_rows<Avx2>(a, ts); }
void channel_gate_avx2(const ChannelGateArgs& a, ThreadSlice ts) {
  broadcast_simd::channel_gate<Avx2>(a, ts);
}
void sampling_locations_avx2(const SamplingLocationsArgs& a, ThreadSlice ts) {
  broadcast_simd::sampling_locations<Avx2>(a, ts);
}

}  // namespace dvr
