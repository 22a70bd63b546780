// waypoint_pool, bev_waypoint_pool and traj_offset, AVX2 (see planning.h): lanes over channels /
// flat values.
#include <immintrin.h>

#include <cmath>

#include "kernels/math/math_avx2.h"
#include "kernels/math/math_scalar.h"
#include "kernels/planning/planning.h"

namespace dvr {

void waypoint_pool_avx2(const WaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const int64_t C = a.channels;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * a.waypoints;
    const float* s = a.samples + i * a.waypoints * C;
    float* out = a.out + i * C;
    int64_t c = 0;
    for (; c + 32 <= C; c += 32) {
      __m256 acc[4];
      for (int v = 0; v < 4; ++v) acc[v] = _mm256_setzero_ps();
      for (int64_t k = 0; k < a.waypoints; ++k) {
        const __m256 wk = _mm256_set1_ps(w[k]);
        for (int v = 0; v < 4; ++v)
          acc[v] = _mm256_fmadd_ps(wk, _mm256_loadu_ps(s + k * C + c + 8 * v), acc[v]);
      }
      for (int v = 0; v < 4; ++v) _mm256_storeu_ps(out + c + 8 * v, acc[v]);
    }
    for (; c + 8 <= C; c += 8) {
      __m256 acc = _mm256_setzero_ps();
      for (int64_t k = 0; k < a.waypoints; ++k)
        acc = _mm256_fmadd_ps(_mm256_set1_ps(w[k]), _mm256_loadu_ps(s + k * C + c), acc);
      _mm256_storeu_ps(out + c, acc);
    }
    for (; c < C; ++c) {
      float acc = 0.0f;
      for (int64_t k = 0; k < a.waypoints; ++k) acc = std::fma(w[k], s[k * C + c], acc);
      out[c] = acc;
    }
  }
}

void bev_waypoint_pool_avx2(const BevWaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const int64_t C = a.channels;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * a.waypoints;
    const BevSampleTableEntry* taps = a.table + i * a.waypoints;
    float* out = a.out + i * C;
    int64_t c = 0;
    for (; c + 32 <= C; c += 32) {
      __m256 acc[4];
      for (int v = 0; v < 4; ++v) acc[v] = _mm256_setzero_ps();
      for (int64_t k = 0; k < a.waypoints; ++k) {
        __m256 s[4];
        for (int v = 0; v < 4; ++v) s[v] = _mm256_setzero_ps();
        for (int j = 0; j < 4; ++j) {
          if (taps[k].index[j] < 0) continue;
          const __m256 wj = _mm256_set1_ps(taps[k].weight[j]);
          const float* px = a.bev + static_cast<int64_t>(taps[k].index[j]) * C + c;
          for (int v = 0; v < 4; ++v) s[v] = _mm256_fmadd_ps(wj, _mm256_loadu_ps(px + 8 * v), s[v]);
        }
        const __m256 wk = _mm256_set1_ps(w[k]);
        for (int v = 0; v < 4; ++v) acc[v] = _mm256_fmadd_ps(wk, s[v], acc[v]);
      }
      for (int v = 0; v < 4; ++v) _mm256_storeu_ps(out + c + 8 * v, acc[v]);
    }
    for (; c + 8 <= C; c += 8) {
      __m256 acc = _mm256_setzero_ps();
      for (int64_t k = 0; k < a.waypoints; ++k) {
        __m256 s = _mm256_setzero_ps();
        for (int j = 0; j < 4; ++j) {
          if (taps[k].index[j] < 0) continue;
          s = _mm256_fmadd_ps(
              _mm256_set1_ps(taps[k].weight[j]),
              _mm256_loadu_ps(a.bev + static_cast<int64_t>(taps[k].index[j]) * C + c), s);
        }
        acc = _mm256_fmadd_ps(_mm256_set1_ps(w[k]), s, acc);
      }
      _mm256_storeu_ps(out + c, acc);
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

void traj_offset_avx2(const TrajOffsetArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.values, ts, kTrajOffsetGrain);  // starts at a multiple of 3
  const __m256 pi = _mm256_set1_ps(kPiF);
  __m256 heading[3];
  for (int v = 0; v < 3; ++v) {
    alignas(32) int32_t m[8];
    for (int l = 0; l < 8; ++l) m[l] = (8 * v + l) % 3 == 2 ? -1 : 0;
    heading[v] = _mm256_castsi256_ps(_mm256_load_si256(reinterpret_cast<const __m256i*>(m)));
  }
  int64_t j = r.begin;
  for (; j + 24 <= r.end; j += 24) {
    for (int v = 0; v < 3; ++v) {
      const __m256 o = _mm256_loadu_ps(a.offsets + j + 8 * v);
      const __m256 h = _mm256_mul_ps(math::tanh_f32x8(o), pi);
      const __m256 d = _mm256_blendv_ps(o, h, heading[v]);
      _mm256_storeu_ps(a.out + j + 8 * v, _mm256_add_ps(_mm256_loadu_ps(a.vocab + j + 8 * v), d));
    }
  }
  for (; j < r.end; ++j) {
    const float o = j % 3 == 2 ? math::tanh_f32(a.offsets[j]) * kPiF : a.offsets[j];
    a.out[j] = a.vocab[j] + o;
  }
}

}  // namespace dvr
