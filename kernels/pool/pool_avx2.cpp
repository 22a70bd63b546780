// Pooling, AVX2: lanes over channels (see pool.h); channel tails use the scalar operations.
#include <immintrin.h>

#include <algorithm>

#include "kernels/pool/pool.h"

namespace dvr {

void max_pool2d_avx2(const MaxPool2dArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.batch * a.OH, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const int64_t b = r / a.OH, oy = r % a.OH;
    const int64_t y0 = oy * a.stride, y1 = std::min(y0 + a.kernel, a.H);
    for (int64_t ox = 0; ox < a.OW; ++ox) {
      const int64_t x0 = ox * a.stride, x1 = std::min(x0 + a.kernel, a.W);
      float* out = a.y + (r * a.OW + ox) * a.C;
      const float* first = a.x + ((b * a.H + y0) * a.W + x0) * a.C;
      int64_t c = 0;
      for (; c + 8 <= a.C; c += 8) {
        __m256 m = _mm256_loadu_ps(first + c);
        for (int64_t iy = y0; iy < y1; ++iy) {
          for (int64_t ix = x0; ix < x1; ++ix) {
            const __m256 v = _mm256_loadu_ps(a.x + ((b * a.H + iy) * a.W + ix) * a.C + c);
            m = _mm256_blendv_ps(m, v, _mm256_cmp_ps(v, m, _CMP_GT_OQ));
          }
        }
        _mm256_storeu_ps(out + c, m);
      }
      for (; c < a.C; ++c) {
        float m = first[c];
        for (int64_t iy = y0; iy < y1; ++iy) {
          for (int64_t ix = x0; ix < x1; ++ix) {
            const float v = a.x[((b * a.H + iy) * a.W + ix) * a.C + c];
            m = v > m ? v : m;
          }
        }
        out[c] = m;
      }
    }
  }
}

void global_avg_pool_avx2(const GlobalAvgPoolArgs& a, ThreadSlice ts) {
  const float count = static_cast<float>(a.pixels);
  const __m256 vcount = _mm256_set1_ps(count);
  global_avg_pool_runs(a.batch, a.C, ts, [&](int64_t b, int64_t c0, int64_t c1) {
    alignas(64) float acc[kPoolChannelsPerPass];
    const int64_t n = c1 - c0, nv = n / 8 * 8;
    for (int64_t c = 0; c < n; ++c) acc[c] = 0.0f;
    const float* x = a.x + b * a.pixels * a.C + c0;
    for (int64_t p = 0; p < a.pixels; ++p) {
      const float* row = x + p * a.C;
      for (int64_t c = 0; c < nv; c += 8)
        _mm256_storeu_ps(acc + c,
                         _mm256_add_ps(_mm256_loadu_ps(acc + c), _mm256_loadu_ps(row + c)));
      for (int64_t c = nv; c < n; ++c) acc[c] = acc[c] + row[c];
    }
    float* y = a.y + b * a.C + c0;
    for (int64_t c = 0; c < nv; c += 8)
      _mm256_storeu_ps(y + c, _mm256_div_ps(_mm256_loadu_ps(acc + c), vcount));
    for (int64_t c = nv; c < n; ++c) y[c] = acc[c] / count;
  });
}

}  // namespace dvr
