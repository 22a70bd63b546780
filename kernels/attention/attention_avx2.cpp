// AVX2 attention: attention_simd.h over 8-lane vectors. Scores in tiles of 4 query rows x 16
// keys, p V in tiles of 4 rows x 16 values of d (8 accumulators each).
#include <immintrin.h>

#include "kernels/attention/attention_simd.h"
#include "kernels/math/math_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

namespace {

struct Avx2 : simd::Avx2 {
  static constexpr int kScoreRows = 4, kScoreVecs = 2;
  static constexpr int kPvRows = 4, kPvVecs = 2;
  static V exp(V a) { return math_simd::exp<simd::Avx2>(a); }
};

}  // namespace

void mha_avx2(const MhaArgs& args, ThreadSlice ts) { attention_simd::mha<Avx2>(args, ts); }

void flash_attention_avx2(const FlashAttentionArgs& args, ThreadSlice ts) {
  attention_simd::flash_attention<Avx2>(args, ts);
}

}  // namespace dvr
