// AVX2 element-wise ops: elementwise_simd.h over 8-lane vectors, the short tail through the
// scalar functions (which return the same bits).
#include <immintrin.h>

#include "kernels/elementwise/elementwise_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

using simd::Avx2;

void activation_avx2(const ActivationArgs& args, ThreadSlice ts) {
  elementwise_simd::activation<Avx2>(args, ts);
}

void swiglu_avx2(const SwigluArgs& args, ThreadSlice ts) {
  elementwise_simd::swiglu<Avx2>(args, ts);
}

void residual_add_avx2(const ResidualAddArgs& args, ThreadSlice ts) {
  elementwise_simd::residual_add<Avx2>(args, ts);
}

}  // namespace dvr
