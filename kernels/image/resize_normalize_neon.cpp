// resize_normalize, NEON: the vertical pass and normalisation 12 values (4 pixels) at a time, with
// the channel pattern of mean and std laid out over three registers.
#include <arm_neon.h>

#include "kernels/image/resize_normalize.h"
#include "kernels/image/resize_rows.h"

namespace dvr {

void resize_normalize_neon(const ResizeNormalizeArgs& a, ThreadSlice ts) {
  const int64_t n = static_cast<int64_t>(a.out_w) * 3;
  float mean12[12], std12[12];
  for (int j = 0; j < 12; ++j) {
    mean12[j] = a.mean[j % 3];
    std12[j] = a.stddev[j % 3];
  }
  float32x4_t mean[3], stdv[3];
  for (int k = 0; k < 3; ++k) {
    mean[k] = vld1q_f32(mean12 + 4 * k);
    stdv[k] = vld1q_f32(std12 + 4 * k);
  }
  resize_detail::for_each_row(
      a, ts, [&](const float* top, const float* bottom, float hy, float ly, float* out) {
        const float32x4_t vh = vdupq_n_f32(hy), vl = vdupq_n_f32(ly);
        int64_t j = 0;
        for (; j + 12 <= n; j += 12) {
          for (int k = 0; k < 3; ++k) {
            const float32x4_t t = vld1q_f32(top + j + 4 * k);
            const float32x4_t b = vld1q_f32(bottom + j + 4 * k);
            const float32x4_t v = vaddq_f32(vmulq_f32(vh, t), vmulq_f32(vl, b));
            vst1q_f32(out + j + 4 * k, vdivq_f32(vsubq_f32(v, mean[k]), stdv[k]));
          }
        }
        resize_detail::vertical_tail(top, bottom, hy, ly, a.mean, a.stddev, j, n, out);
      });
}

}  // namespace dvr
