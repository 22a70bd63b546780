// Broadcast ops, NEON (4 lanes): instantiations of broadcast_simd.h.
#include <arm_neon.h>

#include "kernels/broadcast/broadcast_simd.h"

namespace dvr {

namespace {

struct Neon {
  using V = float32x4_t;
  static constexpr int W = 4;
  static V load(const float* p) { return vld1q_f32(p); }
  static void store(float* p, V v) { vst1q_f32(p, v); }
  static V splat(float v) { return vdupq_n_f32(v); }
  static V add(V a, V b) { return vaddq_f32(a, b); }
  static V mul(V a, V b) { return vmulq_f32(a, b); }
  static V div(V a, V b) { return vdivq_f32(a, b); }
  static V gt(V a, V b) { return vreinterpretq_f32_u32(vcgtq_f32(a, b)); }
  static V select(V mask, V a, V b) { return vbslq_f32(vreinterpretq_u32_f32(mask), a, b); }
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
