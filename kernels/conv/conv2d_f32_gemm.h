#pragma once
// The general (non-depthwise) convolution as one blocked GEMM per group over im2col rows, shared
// by the SIMD variants: `blocked` is the ISA's gemm_f32_blocked_<level>.
#include "kernels/conv/conv2d_f32.h"
#include "kernels/gemm/gemm_f32_blocked.h"

namespace dvr {

using GemmF32BlockedFn = void (*)(const GemmF32BlockedArgs& args, ThreadSlice ts);

void conv2d_f32_im2col_gemm(const Conv2dF32Args& args, ThreadSlice ts, GemmF32BlockedFn blocked);

}  // namespace dvr
