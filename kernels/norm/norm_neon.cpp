// NEON norms: norm_simd.h over 4-lane vectors (the 32 canonical partial sums in 8 registers;
// short chunks through a padded copy, short tails through the scalar body).
#include <arm_neon.h>

#include "kernels/norm/norm_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

namespace {

struct Neon : simd::Neon {
  // fmaxnm returns the number when one operand is a quiet NaN (z = x * scale never is a
  // signalling one) and orders -0 < +0; otherwise it is z > m ? z : m.
  static V max_step(V m, V z) { return vmaxnmq_f32(z, m); }
};

}  // namespace

void layer_norm_neon(const LayerNormArgs& args, ThreadSlice ts) {
  norm_simd::layer_norm<Neon>(args, ts);
}

void rms_norm_neon(const RmsNormArgs& args, ThreadSlice ts) { norm_simd::rms_norm<Neon>(args, ts); }

void softmax_neon(const SoftmaxArgs& args, ThreadSlice ts) { norm_simd::softmax<Neon>(args, ts); }

}  // namespace dvr
