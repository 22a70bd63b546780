// Pooling, AVX2 (8 lanes over channels): instantiations of pool_simd.h over the shared traits.
#include "kernels/pool/pool_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

void max_pool2d_avx2(const MaxPool2dArgs& a, ThreadSlice ts) {
  pool_simd::max_pool2d<simd::Avx2>(a, ts);
}

void global_avg_pool_avx2(const GlobalAvgPoolArgs& a, ThreadSlice ts) {
  pool_simd::global_avg_pool<simd::Avx2>(a, ts);
}

}  // namespace dvr
