// NEON msda: msda_simd.h over 4-lane vectors with OffsetTaps (a branch per sample on its inside
// corners), a sample's four corner weights loaded as one vector and multiplied by lane, up to 4
// heads' sums interleaved in at most 28 of the 32 registers.
#include <arm_neon.h>

#include "kernels/msda/msda_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

namespace {

struct MsdaNeon : simd::Neon {
  static constexpr bool kBranchFree = false, kOutOfLineItems = true;
  static constexpr int kMaxGroup = 4, kAccumulators = 28;

  using IM = uint32x4_t;
  static I iload(const int32_t* p) { return vld1q_s32(p); }
  static void istore(int32_t* p, I v) { vst1q_s32(p, v); }
  static I imul(I a, I b) { return vmulq_s32(a, b); }
  static IM igreater(I a, I b) { return vcgtq_s32(a, b); }
  static IM iand(IM a, IM b) { return vandq_u32(a, b); }
  static I bit_where(IM m, int32_t bit) {
    return vreinterpretq_s32_u32(vandq_u32(m, vdupq_n_u32(static_cast<uint32_t>(bit))));
  }
  static I ior(I a, I b) { return vorrq_s32(a, b); }

  static V floor(V v) { return vrndmq_f32(v); }
  static I to_int(V v) { return vcvtq_s32_f32(v); }
  // vmaxq / vminq would return NaN for a NaN coordinate: compare-and-select instead.
  static V select_greater(V a, V b) { return vbslq_f32(vcgtq_f32(a, b), a, b); }
  static V select_less(V a, V b) { return vbslq_f32(vcltq_f32(a, b), a, b); }

  static V load_first(const float* p, int count) {
    if (count >= 4) return vld1q_f32(p);
    float tail[4] = {0, 0, 0, 0};
    for (int i = 0; i < count; ++i) tail[i] = p[i];
    return vld1q_f32(tail);
  }
  static void load_uv(const float* loc, int count, V* u, V* v) {
    float32x4x2_t uv;
    if (count >= 4) {
      uv = vld2q_f32(loc);
    } else {
      float tail[8] = {0, 0, 0, 0, 0, 0, 0, 0};
      for (int i = 0; i < 2 * count; ++i) tail[i] = loc[i];
      uv = vld2q_f32(tail);
    }
    *u = uv.val[0];
    *v = uv.val[1];
  }
  static void add_ref(const float* ref, int, const int32_t* anchor2, V* u, V* v) {
    float ru[4], rv[4];
    for (int i = 0; i < 4; ++i) {
      ru[i] = ref[anchor2[i]];
      rv[i] = ref[anchor2[i] + 1];
    }
    *u = vaddq_f32(vld1q_f32(ru), *u);
    *v = vaddq_f32(vld1q_f32(rv), *v);
  }

  // The four corner weights of sample s at w[4 s .. 4 s + 3].
  static void store_weights(float* w, int j, V w0, V w1, V w2, V w3) {
    vst4q_f32(w + 4 * j, (float32x4x4_t{{w0, w1, w2, w3}}));
  }
  using SampleWeights = float32x4_t;
  static SampleWeights sample_weights(const float* w, int s) { return vld1q_f32(w + 4 * s); }
  template <int K>
  static V fma_weight(SampleWeights w, V x, V acc) {
    return vfmaq_laneq_f32(acc, x, w, K);
  }
};

}  // namespace

void msda_neon(const MsdaArgs& a, ThreadSlice ts) { msda_simd::msda<MsdaNeon>(a, ts); }

void msda_cameras_neon(const MsdaCamerasArgs& a, ThreadSlice ts) {
  msda_simd::msda_cameras<MsdaNeon>(a, ts);
}

}  // namespace dvr
