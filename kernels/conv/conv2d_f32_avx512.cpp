// conv2d_f32, AVX-512: conv_simd.h over gemm_simd::Avx512Lanes, the general case on
// gemm_f32_blocked_avx512.
#include "kernels/conv/conv_simd.h"
#include "kernels/gemm/gemm_simd.h"

namespace dvr {

void conv2d_f32_avx512(const Conv2dF32Args& args, ThreadSlice ts) {
  conv_simd::conv2d_f32<gemm_simd::Avx512Lanes>(args, ts, gemm_f32_blocked_avx512);
}

}  // namespace dvr
