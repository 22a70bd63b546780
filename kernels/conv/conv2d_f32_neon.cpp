// conv2d_f32, NEON: the general case as im2col GEMMs on gemm_f32_blocked_neon, depthwise directly
// with 4 channels per q register (conv2d_f32_depthwise.h). Both keep the reference order.
#include <arm_neon.h>

#include "kernels/conv/conv2d_f32_depthwise.h"
#include "kernels/conv/conv2d_f32_gemm.h"

namespace dvr {

namespace {

struct Q {
  static constexpr int64_t kLanes = 4;
  using T = float32x4_t;
  static T zero() { return vdupq_n_f32(0.0f); }
  static T load(const float* p, int64_t n) {
    if (n >= 4) return vld1q_f32(p);
    float tmp[4] = {0.0f, 0.0f, 0.0f, 0.0f};
    for (int64_t i = 0; i < n; ++i) tmp[i] = p[i];
    return vld1q_f32(tmp);
  }
  static void store(float* p, T v, int64_t n) {
    if (n >= 4) {
      vst1q_f32(p, v);
      return;
    }
    float tmp[4];
    vst1q_f32(tmp, v);
    for (int64_t i = 0; i < n; ++i) p[i] = tmp[i];
  }
  static T fma(T x, T w, T acc) { return vfmaq_f32(acc, x, w); }
  static T add(T x, T y) { return vaddq_f32(x, y); }
  // Compare-and-select: vmaxq_f32 would propagate NaN where the reference gives +0.
  static T relu(T x) { return vbslq_f32(vcgtq_f32(x, zero()), x, zero()); }
};

}  // namespace

void conv2d_f32_neon(const Conv2dF32Args& args, ThreadSlice ts) {
  if (conv2d_f32_is_depthwise(args.C_in, args.C_out, args.groups)) {
    conv2d_f32_depthwise<Q>(args, ts);
  } else {
    conv2d_f32_im2col_gemm(args, ts, gemm_f32_blocked_neon);
  }
}

}  // namespace dvr
