// NEON attention: attention_simd.h over 4-lane vectors. Scores in tiles of 4 query rows x 16
// keys, p V in tiles of 4 rows x 16 values of d (16 accumulators each).
#include <arm_neon.h>

#include "kernels/attention/attention_simd.h"
#include "kernels/math/math_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

namespace {

struct Neon : simd::Neon {
  static constexpr int kScoreRows = 4, kScoreVecs = 4;
  static constexpr int kPvRows = 4, kPvVecs = 4;
  static V exp(V a) { return math_simd::exp<simd::Neon>(a); }
};

}  // namespace

void mha_neon(const MhaArgs& args, ThreadSlice ts) { attention_simd::mha<Neon>(args, ts); }

void flash_attention_neon(const FlashAttentionArgs& args, ThreadSlice ts) {
  attention_simd::flash_attention<Neon>(args, ts);
}

}  // namespace dvr
