// AVX-512 attention: attention_simd.h over 16-lane vectors. Scores in tiles of 4 query rows x 64
// keys, p V in tiles of 4 rows x 64 values of d (16 accumulators each; measured faster than
// 4 x 32 at the LLM and CLIP shapes once the values are read contiguously).
#include <immintrin.h>

#include "kernels/attention/attention_simd.h"
#include "kernels/math/math_simd.h"
#include "kernels/simd/vec_avx512.h"

namespace dvr {

namespace {

struct Avx512 : simd::Avx512 {
  static constexpr int kScoreRows = 4, kScoreVecs = 4;
  static constexpr int kPvRows = 4, kPvVecs = 4;
  static V exp(V a) { return math_simd::exp<simd::Avx512>(a); }
};

}  // namespace

void mha_avx512(const MhaArgs& args, ThreadSlice ts) { attention_simd::mha<Avx512>(args, ts); }

void flash_attention_avx512(const FlashAttentionArgs& args, ThreadSlice ts) {
  attention_simd::flash_attention<Avx512>(args, ts);
}

}  // namespace dvr
