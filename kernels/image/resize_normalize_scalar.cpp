// Reference resize_normalize (see resize_normalize.h).
#include "kernels/image/resize_normalize.h"
#include "kernels/image/resize_rows.h"

namespace dvr {

void resize_normalize_scalar(const ResizeNormalizeArgs& a, ThreadSlice ts) {
  const int64_t n = static_cast<int64_t>(a.out_w) * 3;
  resize_detail::for_each_row(
      a, ts, {nv12_row_to_rgb_scalar, bgr_row_to_rgb_scalar},
      [&](const float* top, const float* bottom, float hy, float ly, float* out) {
        resize_detail::vertical_tail(top, bottom, hy, ly, a.mean, a.stddev, 0, n, out);
      });
}

}  // namespace dvr
