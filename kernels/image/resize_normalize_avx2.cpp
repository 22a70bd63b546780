// resize_normalize, AVX2: the vertical pass and normalisation 24 values (8 pixels) at a time, with
// the channel pattern of mean and std laid out over three registers.
#include <immintrin.h>

#include "kernels/image/resize_normalize.h"
#include "kernels/image/resize_rows.h"

namespace dvr {

void resize_normalize_avx2(const ResizeNormalizeArgs& a, ThreadSlice ts) {
  const int64_t n = static_cast<int64_t>(a.out_w) * 3;
  alignas(32) float mean24[24], std24[24];
  for (int j = 0; j < 24; ++j) {
    mean24[j] = a.mean[j % 3];
    std24[j] = a.stddev[j % 3];
  }
  __m256 mean[3], stdv[3];
  for (int k = 0; k < 3; ++k) {
    mean[k] = _mm256_load_ps(mean24 + 8 * k);
    stdv[k] = _mm256_load_ps(std24 + 8 * k);
  }
  resize_detail::for_each_row(
      a, ts, [&](const float* top, const float* bottom, float hy, float ly, float* out) {
        const __m256 vh = _mm256_set1_ps(hy), vl = _mm256_set1_ps(ly);
        int64_t j = 0;
        for (; j + 24 <= n; j += 24) {
          for (int k = 0; k < 3; ++k) {
            const __m256 t = _mm256_loadu_ps(top + j + 8 * k);
            const __m256 b = _mm256_loadu_ps(bottom + j + 8 * k);
            const __m256 v = _mm256_add_ps(_mm256_mul_ps(vh, t), _mm256_mul_ps(vl, b));
            _mm256_storeu_ps(out + j + 8 * k, _mm256_div_ps(_mm256_sub_ps(v, mean[k]), stdv[k]));
          }
        }
        resize_detail::vertical_tail(top, bottom, hy, ly, a.mean, a.stddev, j, n, out);
      });
}

}  // namespace dvr
