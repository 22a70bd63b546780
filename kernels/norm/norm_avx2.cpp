// AVX2 norms: norm_simd.h over 8-lane vectors (the 32 canonical partial sums in 4 registers;
// short chunks through a padded copy, short tails through the scalar body).
#include <immintrin.h>

#include "kernels/norm/norm_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

namespace {

struct Avx2 : simd::Avx2 {
  // maxps returns its second operand unless the first is greater: z > m ? z : m exactly.
  static V max_step(V m, V z) { return max(z, m); }
};

}  // namespace

void layer_norm_avx2(const LayerNormArgs& args, ThreadSlice ts) {
  norm_simd::layer_norm<Avx2>(args, ts);
}

void rms_norm_avx2(const RmsNormArgs& args, ThreadSlice ts) { norm_simd::rms_norm<Avx2>(args, ts); }

void softmax_avx2(const SoftmaxArgs& args, ThreadSlice ts) { norm_simd::softmax<Avx2>(args, ts); }

}  // namespace dvr
