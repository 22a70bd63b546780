// Reference broadcast ops (see broadcast.h), one element at a time.
#include <algorithm>

#include "kernels/broadcast/broadcast.h"

namespace dvr {

void add_rows_scalar(const AddRowsArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.n;
    float* y = a.y + r * a.n;
    for (int64_t j = 0; j < a.n; ++j) {
      float t = x[j] + a.e[j];
      if (a.e2) t = t + a.e2[j];
      if (a.relu) t = t > 0.0f ? t : 0.0f;
      y[j] = t;
    }
  }
}

void channel_gate_scalar(const ChannelGateArgs& a, ThreadSlice ts) {
  const Range px = split_range(a.batch * a.pixels, ts);
  float h[kGateChannelChunk];
  for (int64_t p0 = px.begin; p0 < px.end;) {
    const int64_t b = p0 / a.pixels;
    const int64_t p1 = std::min(px.end, (b + 1) * a.pixels);
    for (int64_t c0 = 0; c0 < a.C; c0 += kGateChannelChunk) {
      const int64_t n = std::min(kGateChannelChunk, a.C - c0);
      const float* g = a.gate + b * a.C + c0;
      for (int64_t c = 0; c < n; ++c) {
        float t = g[c] + 3.0f;
        t = t > 0.0f ? t : 0.0f;
        t = t < 6.0f ? t : 6.0f;
        h[c] = t / 6.0f;
      }
      for (int64_t p = p0; p < p1; ++p) {
        const float* x = a.x + p * a.C + c0;
        const float* r = a.residual ? a.residual + p * a.C + c0 : nullptr;
        float* y = a.y + p * a.C + c0;
        for (int64_t c = 0; c < n; ++c) {
          float v = x[c] * h[c];
          if (r) v = v + r[c];
          y[c] = v;
        }
      }
    }
    p0 = p1;
  }
}

void sampling_locations_scalar(const SamplingLocationsArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t q = rows.begin; q < rows.end; ++q) {
    const float* off = a.offsets + q * a.n;
    float* y = a.y + q * a.n;
    for (int64_t j = 0; j < a.n; ++j) {
      const float d = off[j] / a.norm[j];
      y[j] = a.ref ? a.ref[2 * q + (j & 1)] + d : d;
    }
  }
}

}  // namespace dvr
