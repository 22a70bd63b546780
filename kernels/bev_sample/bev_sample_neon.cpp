// NEON BEV sampling: bev_sample_simd.h over 4-lane vectors (64-channel blocks of 16
// accumulators), ordinary stores only.
#include <arm_neon.h>

#include "kernels/bev_sample/bev_sample_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

namespace {

struct BevSampleNeon : simd::Neon {
  static constexpr bool kStreamStores = false;
};

}  // namespace

void bev_sample_neon(const BevSampleArgs& a, ThreadSlice ts) {
  bev_sample_simd::bev_sample<BevSampleNeon>(a, ts);
}

void bev_sample_table_neon(const BevSampleTableArgs& a, ThreadSlice ts) {
  bev_sample_simd::bev_sample_table<BevSampleNeon>(a, ts);
}

}  // namespace dvr
