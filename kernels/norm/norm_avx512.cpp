// AVX-512 norms: norm_simd.h over 16-lane vectors (the 32 canonical partial sums in 2 registers;
// short chunks and tails through masked loads and stores).
#include <immintrin.h>

#include "kernels/norm/norm_simd.h"
#include "kernels/simd/vec_avx512_tail.h"

namespace dvr {

namespace {

struct Avx512 : simd::Avx512Tail {
  // vmaxps returns its second operand unless the first is greater: z > m ? z : m exactly.
  static V max_step(V m, V z) { return max(z, m); }
};

}  // namespace

void layer_norm_avx512(const LayerNormArgs& args, ThreadSlice ts) {
  norm_simd::layer_norm<Avx512>(args, ts);
}

void rms_norm_avx512(const RmsNormArgs& args, ThreadSlice ts) {
  norm_simd::rms_norm<Avx512>(args, ts);
}

void softmax_avx512(const SoftmaxArgs& args, ThreadSlice ts) {
  norm_simd::softmax<Avx512>(args, ts);
}

}  // namespace dvr
