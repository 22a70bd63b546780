// waypoint_pool, bev_waypoint_pool and traj_offset, NEON (see planning.h): lanes over channels /
// flat values.
#include <arm_neon.h>

#include <cmath>

#include "kernels/math/math_neon.h"
#include "kernels/math/math_scalar.h"
#include "kernels/planning/planning.h"

namespace dvr {

void waypoint_pool_neon(const WaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const int64_t C = a.channels;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * a.waypoints;
    const float* s = a.samples + i * a.waypoints * C;
    float* out = a.out + i * C;
    int64_t c = 0;
    for (; c + 16 <= C; c += 16) {
      float32x4_t acc[4];
      for (int v = 0; v < 4; ++v) acc[v] = vdupq_n_f32(0.0f);
      for (int64_t k = 0; k < a.waypoints; ++k) {
        const float32x4_t wk = vdupq_n_f32(w[k]);
        for (int v = 0; v < 4; ++v)
          acc[v] = vfmaq_f32(acc[v], wk, vld1q_f32(s + k * C + c + 4 * v));
      }
      for (int v = 0; v < 4; ++v) vst1q_f32(out + c + 4 * v, acc[v]);
    }
    for (; c + 4 <= C; c += 4) {
      float32x4_t acc = vdupq_n_f32(0.0f);
      for (int64_t k = 0; k < a.waypoints; ++k)
        acc = vfmaq_f32(acc, vdupq_n_f32(w[k]), vld1q_f32(s + k * C + c));
      vst1q_f32(out + c, acc);
    }
    for (; c < C; ++c) {
      float acc = 0.0f;
      for (int64_t k = 0; k < a.waypoints; ++k) acc = std::fma(w[k], s[k * C + c], acc);
      out[c] = acc;
    }
  }
}

void bev_waypoint_pool_neon(const BevWaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const int64_t C = a.channels;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * a.waypoints;
    const BevSampleTableEntry* taps = a.table + i * a.waypoints;
    float* out = a.out + i * C;
    int64_t c = 0;
    for (; c + 16 <= C; c += 16) {
      float32x4_t acc[4];
      for (int v = 0; v < 4; ++v) acc[v] = vdupq_n_f32(0.0f);
      for (int64_t k = 0; k < a.waypoints; ++k) {
        float32x4_t s[4];
        for (int v = 0; v < 4; ++v) s[v] = vdupq_n_f32(0.0f);
        for (int j = 0; j < 4; ++j) {
          if (taps[k].index[j] < 0) continue;
          const float32x4_t wj = vdupq_n_f32(taps[k].weight[j]);
          const float* px = a.bev + static_cast<int64_t>(taps[k].index[j]) * C + c;
          for (int v = 0; v < 4; ++v) s[v] = vfmaq_f32(s[v], wj, vld1q_f32(px + 4 * v));
        }
        const float32x4_t wk = vdupq_n_f32(w[k]);
        for (int v = 0; v < 4; ++v) acc[v] = vfmaq_f32(acc[v], wk, s[v]);
      }
      for (int v = 0; v < 4; ++v) vst1q_f32(out + c + 4 * v, acc[v]);
    }
    for (; c + 4 <= C; c += 4) {
      float32x4_t acc = vdupq_n_f32(0.0f);
      for (int64_t k = 0; k < a.waypoints; ++k) {
        float32x4_t s = vdupq_n_f32(0.0f);
        for (int j = 0; j < 4; ++j) {
          if (taps[k].index[j] < 0) continue;
          s = vfmaq_f32(s, vdupq_n_f32(taps[k].weight[j]),
                        vld1q_f32(a.bev + static_cast<int64_t>(taps[k].index[j]) * C + c));
        }
        acc = vfmaq_f32(acc, vdupq_n_f32(w[k]), s);
      }
      vst1q_f32(out + c, acc);
    }
    for (; c < C; ++c) {
      float acc = 0.0f;
      for (int64_t k = 0; k < a.waypoints; ++k) {
        float s = 0.0f;
        for (int j = 0; j < 4; ++j) {
          if (taps[k].index[j] >= 0)
            s = std::fma(taps[k].weight[j], a.bev[static_cast<int64_t>(taps[k].index[j]) * C + c],
                         s);
        }
        acc = std::fma(w[k], s, acc);
      }
      out[c] = acc;
    }
  }
}

void traj_offset_neon(const TrajOffsetArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.values, ts, kTrajOffsetGrain);  // starts at a multiple of 3
  const float32x4_t pi = vdupq_n_f32(kPiF);
  uint32x4_t heading[3];
  for (int v = 0; v < 3; ++v) {
    uint32_t m[4];
    for (int l = 0; l < 4; ++l) m[l] = (4 * v + l) % 3 == 2 ? 0xffffffffu : 0u;
    heading[v] = vld1q_u32(m);
  }
  int64_t j = r.begin;
  for (; j + 12 <= r.end; j += 12) {
    for (int v = 0; v < 3; ++v) {
      const float32x4_t o = vld1q_f32(a.offsets + j + 4 * v);
      const float32x4_t h = vmulq_f32(math::tanh_f32x4(o), pi);
      const float32x4_t d = vbslq_f32(heading[v], h, o);
      vst1q_f32(a.out + j + 4 * v, vaddq_f32(vld1q_f32(a.vocab + j + 4 * v), d));
    }
  }
  for (; j < r.end; ++j) {
    const float o = j % 3 == 2 ? math::tanh_f32(a.offsets[j]) * kPiF : a.offsets[j];
    a.out[j] = a.vocab[j] + o;
  }
}

}  // namespace dvr
