#include <cmath>

#include "kernels/msda/bilinear.h"
#include "kernels/msda/msda.h"

namespace dvr {

namespace {

// acc[c] += the sample's contribution for c in [0, D), corners in canonical order.
void accumulate_sample(const float* head_value, int64_t ldv, const MsdaLevel& lv, float u, float v,
                       float a, int32_t head_dim, float* acc) {
  const BilinearTap t = bilinear_tap(bilinear_pixel_coord(u, lv.width),
                                     bilinear_pixel_coord(v, lv.height), lv.width, lv.height, a);
  for (int k = 0; k < 4; ++k) {
    if (!(t.inside & (1u << k))) continue;
    const int64_t row =
        lv.start + static_cast<int64_t>(t.y0 + (k >> 1)) * lv.width + t.x0 + (k & 1);
    const float* px = head_value + row * ldv;
    for (int32_t c = 0; c < head_dim; ++c) acc[c] = std::fma(t.w[k], px[c], acc[c]);
  }
}

}  // namespace

// Reference: one (query, head) at a time in the canonical order. Threads split the queries.
void msda_scalar(const MsdaArgs& a, ThreadSlice ts) {
  const Range qs = split_range(a.queries, ts);
  const int64_t per_head = static_cast<int64_t>(a.levels) * a.points;
  for (int64_t q = qs.begin; q < qs.end; ++q) {
    for (int32_t h = 0; h < a.heads; ++h) {
      const int64_t s0 = (q * a.heads + h) * per_head;
      float acc[64];
      for (int32_t c = 0; c < a.head_dim; ++c) acc[c] = 0.0f;
      for (int32_t l = 0; l < a.levels; ++l) {
        for (int32_t p = 0; p < a.points; ++p) {
          const int64_t s = s0 + l * a.points + p;
          accumulate_sample(a.value + static_cast<int64_t>(h) * a.head_dim, a.ldv, a.level[l],
                            a.locations[2 * s], a.locations[2 * s + 1], a.weights[s], a.head_dim,
                            acc);
        }
      }
      float* o = a.out + q * a.ldo + static_cast<int64_t>(h) * a.head_dim;
      for (int32_t c = 0; c < a.head_dim; ++c) o[c] = acc[c];
    }
  }
}

void msda_cameras_scalar(const MsdaCamerasArgs& a, ThreadSlice ts) {
  const MsdaCameraPairs& pr = a.pairs;
  const Range qs = msda_cameras_query_range(pr, ts);
  const int64_t per_head = static_cast<int64_t>(a.levels) * a.points;
  for (int64_t q = qs.begin; q < qs.end; ++q) {
    const int32_t k0 = pr.query_begin[q], k1 = pr.query_begin[q + 1];
    for (int32_t h = 0; h < a.heads; ++h) {
      const int64_t s0 = (q * a.heads + h) * per_head;
      float acc[64];
      for (int32_t c = 0; c < a.head_dim; ++c) acc[c] = 0.0f;
      for (int32_t k = k0; k < k1; ++k) {
        const float* head_value =
            a.value + pr.pair_camera[k] * a.camera_stride + static_cast<int64_t>(h) * a.head_dim;
        const float* ref = pr.pair_ref + static_cast<int64_t>(k) * pr.anchors * 2;
        for (int32_t l = 0; l < a.levels; ++l) {
          for (int32_t p = 0; p < a.points; ++p) {
            const int64_t s = s0 + l * a.points + p;
            const float* r = ref + 2 * (p % pr.anchors);
            accumulate_sample(head_value, a.ldv, a.level[l], r[0] + a.offsets[2 * s],
                              r[1] + a.offsets[2 * s + 1], a.weights[s], a.head_dim, acc);
          }
        }
      }
      float* o = a.out + q * a.ldo + static_cast<int64_t>(h) * a.head_dim;
      const float count = static_cast<float>(k1 - k0);
      for (int32_t c = 0; c < a.head_dim; ++c) o[c] = k1 > k0 ? acc[c] / count : 0.0f;
    }
  }
}

}  // namespace dvr
