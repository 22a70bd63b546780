// NEON element-wise ops: elementwise_simd.h over 4-lane vectors, the short tail through the
// scalar functions (which return the same bits).
#include <arm_neon.h>

#include "kernels/elementwise/elementwise_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

using simd::Neon;

void activation_neon(const ActivationArgs& args, ThreadSlice ts) {
  elementwise_simd::activation<Neon>(args, ts);
}

void swiglu_neon(const SwigluArgs& args, ThreadSlice ts) {
  elementwise_simd::swiglu<Neon>(args, ts);
}

void residual_add_neon(const ResidualAddArgs& args, ThreadSlice ts) {
  elementwise_simd::residual_add<Neon>(args, ts);
}

}  // namespace dvr
