// resize_normalize, NEON (4 lanes: 12 values, 3 registers, per step of the vertical pass): the
// instantiation of image_simd.h over the shared traits.
#include "kernels/image/image_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

void resize_normalize_neon(const ResizeNormalizeArgs& a, ThreadSlice ts) {
  image_simd::resize_normalize<simd::Neon>(a, ts);
}

}  // namespace dvr
