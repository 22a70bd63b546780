// Pooling, NEON (4 lanes over channels): instantiations of pool_simd.h over the shared traits.
#include "kernels/pool/pool_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

void max_pool2d_neon(const MaxPool2dArgs& a, ThreadSlice ts) {
  pool_simd::max_pool2d<simd::Neon>(a, ts);
}

void global_avg_pool_neon(const GlobalAvgPoolArgs& a, ThreadSlice ts) {
  pool_simd::global_avg_pool<simd::Neon>(a, ts);
}

}  // namespace dvr
