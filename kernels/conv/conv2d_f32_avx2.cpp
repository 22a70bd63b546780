// conv2d_f32, AVX2 + FMA: conv_simd.h over gemm_simd::Avx2Lanes, the general case on
// gemm_f32_blocked_avx2.
#include "kernels/conv/conv_simd.h"
#include "kernels/gemm/gemm_simd.h"

namespace dvr {

void conv2d_f32_avx2(const Conv2dF32Args& args, ThreadSlice ts) {
  conv_simd::conv2d_f32<gemm_simd::Avx2Lanes>(args, ts, gemm_f32_blocked_avx2);
}

}  // namespace dvr
