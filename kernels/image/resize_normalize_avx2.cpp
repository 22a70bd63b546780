// resize_normalize, AVX2 (8 lanes: 24 values, 3 registers, per step of the vertical pass): the
// instantiation of image_simd.h over the shared traits, with the AVX2 row converters of
// pixel_format_avx2.cpp for bound bgr and nv12 views.
#include "kernels/image/image_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

void resize_normalize_avx2(const ResizeNormalizeArgs& a, ThreadSlice ts) {
  image_simd::resize_normalize<simd::Avx2>(a, ts, {nv12_row_to_rgb_avx2, bgr_row_to_rgb_avx2});
}

}  // namespace dvr
