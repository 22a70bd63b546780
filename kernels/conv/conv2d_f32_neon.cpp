// conv2d_f32, NEON: conv_simd.h over gemm_simd::NeonLanes, the general case on
// gemm_f32_blocked_neon.
#include "kernels/conv/conv_simd.h"
#include "kernels/gemm/gemm_simd.h"

namespace dvr {

void conv2d_f32_neon(const Conv2dF32Args& args, ThreadSlice ts) {
  conv_simd::conv2d_f32<gemm_simd::NeonLanes>(args, ts, gemm_f32_blocked_neon);
}

}  // namespace dvr
