#include <cmath>

#include "kernels/bev_sample/bev_sample.h"

namespace dvr {

namespace {

// out[c] = sum over the inside corners, in corner order, of weight * bev[index, c].
void weighted_sum(const float* bev, int32_t channels, const BevSampleTableEntry& e, float* out) {
  for (int32_t c = 0; c < channels; ++c) out[c] = 0.0f;
  for (int k = 0; k < 4; ++k) {
    if (e.index[k] < 0) continue;
    const float* px = bev + static_cast<int64_t>(e.index[k]) * channels;
    for (int32_t c = 0; c < channels; ++c) out[c] = std::fma(e.weight[k], px[c], out[c]);
  }
}

}  // namespace

void bev_sample_table_build(int32_t height, int32_t width, float half_extent_m, int64_t points,
                            const float* xy, BevSampleTableEntry* table) {
  const BevAxis ax = bev_sample_axis(width, half_extent_m);
  const BevAxis ay = bev_sample_axis(height, half_extent_m);
  for (int64_t n = 0; n < points; ++n) {
    table[n] = bev_sample_entry(xy[2 * n], xy[2 * n + 1], height, width, ax, ay);
  }
}

void bev_sample_scalar(const BevSampleArgs& a, ThreadSlice ts) {
  const BevAxis ax = bev_sample_axis(a.width, a.half_extent_m);
  const BevAxis ay = bev_sample_axis(a.height, a.half_extent_m);
  const Range pts = split_range(a.points, ts);
  for (int64_t n = pts.begin; n < pts.end; ++n) {
    const BevSampleTableEntry e =
        bev_sample_entry(a.xy[2 * n], a.xy[2 * n + 1], a.height, a.width, ax, ay);
    weighted_sum(a.bev, a.channels, e, a.out + n * a.ldo);
  }
}

void bev_sample_table_scalar(const BevSampleTableArgs& a, ThreadSlice ts) {
  const Range pts = split_range(a.points, ts);
  for (int64_t n = pts.begin; n < pts.end; ++n) {
    weighted_sum(a.bev, a.channels, a.table[n], a.out + n * a.ldo);
  }
}

}  // namespace dvr
