// Broadcast ops, NEON (4 lanes): instantiations of broadcast_simd.h over the shared traits.
#include <arm_neon.h>

#include "kernels/broadcast/broadcast_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

namespace {

struct Neon : simd::Neon {
  static V pair(float u, float v) {
    const float p[4] = {u, v, u, v};
    return vld1q_f32(p);
  }
};

}  // namespace

void add_rows_neon(const AddRowsArgs& a, ThreadSlice ts) { broadcast_simd::add_rows<Neon>(a, ts); }
void channel_gate_neon(const ChannelGateArgs& a, ThreadSlice ts) {
  broadcast_simd::channel_gate<Neon>(a, ts);
}
void sampling_locations_neon(const SamplingLocationsArgs& a, ThreadSlice ts) {
  broadcast_simd::sampling_locations<Neon>(a, ts);
}

}  // namespace dvr
