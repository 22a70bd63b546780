// resize_normalize, NEON (4 lanes: 12 values, 3 registers, per step of the vertical pass): the
// instantiation of image_simd.h over the shared traits, with the NEON row converters of
// pixel_format_neon.cpp for bound bgr and nv12 views.
#include "kernels/image/image_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr {

void resize_normalize_neon(const ResizeNormalizeArgs& a, ThreadSlice ts) {
  image_simd::resize_normalize<simd::Neon>(a, ts, {nv12_row_to_rgb_neon, bgr_row_to_rgb_neon});
}

}  // namespace dvr
