// Broadcast ops, AVX2 (8 lanes): instantiations of broadcast_simd.h over the shared traits.
#include <immintrin.h>

#include "kernels/broadcast/broadcast_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

namespace {

struct Avx2 : simd::Avx2 {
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
