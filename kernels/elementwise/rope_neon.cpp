// NEON rope: elementwise_simd.h's rope over 4-lane vectors (4 pairs at a time).
#include <arm_neon.h>

#include "kernels/elementwise/elementwise_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

namespace {

struct Neon : simd::Neon {
  static V fmsub(V a, V b, V c) { return vfmaq_f32(vnegq_f32(c), a, b); }
};

}  // namespace

void rope_neon(const RopeArgs& args, ThreadSlice ts) { elementwise_simd::rope<Neon>(args, ts); }

}  // namespace dvr
