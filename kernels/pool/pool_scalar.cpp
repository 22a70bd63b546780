// Reference pooling (see pool.h).
#include <algorithm>

#include "kernels/pool/pool.h"

namespace dvr {

void max_pool2d_scalar(const MaxPool2dArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.batch * a.OH, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const int64_t b = r / a.OH, oy = r % a.OH;
    const int64_t y0 = oy * a.stride, y1 = std::min(y0 + a.kernel, a.H);
    for (int64_t ox = 0; ox < a.OW; ++ox) {
      const int64_t x0 = ox * a.stride, x1 = std::min(x0 + a.kernel, a.W);
      float* out = a.y + (r * a.OW + ox) * a.C;
      for (int64_t c = 0; c < a.C; ++c) {
        float m = a.x[((b * a.H + y0) * a.W + x0) * a.C + c];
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

void global_avg_pool_scalar(const GlobalAvgPoolArgs& a, ThreadSlice ts) {
  const float count = static_cast<float>(a.pixels);
  global_avg_pool_runs(a.batch, a.C, ts, [&](int64_t b, int64_t c0, int64_t c1) {
    float acc[kPoolChannelsPerPass];
    const int64_t n = c1 - c0;
    for (int64_t c = 0; c < n; ++c) acc[c] = 0.0f;
    const float* x = a.x + b * a.pixels * a.C + c0;
    for (int64_t p = 0; p < a.pixels; ++p)
      for (int64_t c = 0; c < n; ++c) acc[c] = acc[c] + x[p * a.C + c];
    for (int64_t c = 0; c < n; ++c) a.y[b * a.C + c0 + c] = acc[c] / count;
  });
}

}  // namespace dvr
