// Reference implementations: the canonical order of attention.h, one query row and head at a time.
#include <algorithm>
#include <cmath>

#include "kernels/attention/attention.h"
#include "kernels/math/math_scalar.h"

namespace dvr {

namespace {

float dot(const float* q, const float* k, int64_t dh) {
  float acc = 0.0f;
  for (int64_t d = 0; d < dh; ++d) acc = std::fma(q[d], k[d], acc);
  return acc;
}

// S of kernels/norm/norm.h: 32 interleaved partial sums, halving tree.
float lane_sum32(const float* v, int64_t n) {
  float s[32] = {};
  for (int64_t i = 0; i < n; ++i) s[i % 32] = s[i % 32] + v[i];
  for (int h = 16; h >= 1; h /= 2)
    for (int j = 0; j < h; ++j) s[j] = s[j] + s[j + h];
  return s[0];
}

// T of attention.h: halving tree over the 64 slots of a key tile.
float tile_sum(float* p) {
  for (int64_t h = kFlashKeyTile / 2; h >= 1; h /= 2)
    for (int64_t j = 0; j < h; ++j) p[j] = p[j] + p[j + h];
  return p[0];
}

}  // namespace

void mha_scalar(const MhaArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.Lq, ts);
  float* p = a.scratch + ts.ith * mha_scratch_floats_per_thread(a.Lk, a.heads, a.head_dim);
  const int64_t dh = a.head_dim;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* q = a.Q + i * a.ldq + h * dh;
      float* o = a.O + i * a.ldo + h * dh;
      float m = -INFINITY;
      for (int64_t j = 0; j < a.Lk; ++j) {
        float s = dot(q, a.K + j * a.ldk + h * dh, dh) * a.scale;
        if (a.mask) s = s + a.mask[i * a.ldmask + j];
        p[j] = s;
        m = s > m ? s : m;
      }
      if (m == -INFINITY) {
        for (int64_t d = 0; d < dh; ++d) o[d] = 0.0f;
        continue;
      }
      for (int64_t j = 0; j < a.Lk; ++j) p[j] = math::exp_f32(p[j] - m);
      const float inv = 1.0f / lane_sum32(p, a.Lk);
      for (int64_t d = 0; d < dh; ++d) {
        float acc = 0.0f;
        for (int64_t j = 0; j < a.Lk; ++j) acc = std::fma(p[j], a.V[j * a.ldv + h * dh + d], acc);
        o[d] = acc * inv;
      }
    }
  }
}

void flash_attention_scalar(const FlashAttentionArgs& a, ThreadSlice ts) {
  const int64_t dh = a.head_dim;
  const int64_t kv_heads = a.kv_heads > 0 ? a.kv_heads : a.heads;
  const int64_t group = a.heads / kv_heads;
  const int64_t query_tiles = (a.Lq + kFlashQueryTile - 1) / kFlashQueryTile;
  const Range units = split_range(a.heads * query_tiles, ts);
  float* o = a.scratch + ts.ith * flash_attention_scratch_floats_per_thread(a.Lk, dh);
  float p[kFlashKeyTile];
  for (int64_t u = units.begin; u < units.end; ++u) {
    const int64_t h = u / query_tiles, kvh = h / group;
    const int64_t i0 = (u % query_tiles) * kFlashQueryTile;
    const int64_t i1 = std::min(a.Lq, i0 + kFlashQueryTile);
    for (int64_t i = i0; i < i1; ++i) {
      const float* q = a.Q + i * a.ldq + h * dh;
      const int64_t visible = a.causal ? std::min(a.Lk, i + (a.Lk - a.Lq) + 1) : a.Lk;
      float m = -INFINITY, l = 0.0f;
      for (int64_t d = 0; d < dh; ++d) o[d] = 0.0f;
      for (int64_t j0 = 0; j0 < visible; j0 += kFlashKeyTile) {
        const int64_t j1 = std::min(visible, j0 + kFlashKeyTile);
        float m_new = m;
        for (int64_t t = 0; t < kFlashKeyTile; ++t) {
          const int64_t j = j0 + t;
          p[t] = j < j1 ? dot(q, a.K + j * a.ldk + kvh * dh, dh) * a.scale : -INFINITY;
          m_new = p[t] > m_new ? p[t] : m_new;
        }
        const float alpha = math::exp_f32(m - m_new);
        for (int64_t t = 0; t < kFlashKeyTile; ++t) p[t] = math::exp_f32(p[t] - m_new);
        for (int64_t d = 0; d < dh; ++d) {
          float acc = o[d] * alpha;
          for (int64_t j = j0; j < j1; ++j)
            acc = std::fma(p[j - j0], a.V[j * a.ldv + kvh * dh + d], acc);
          o[d] = acc;
        }
        l = std::fma(l, alpha, tile_sum(p));
        m = m_new;
      }
      float* out = a.O + i * a.ldo + h * dh;
      if (visible <= 0) {
        for (int64_t d = 0; d < dh; ++d) out[d] = 0.0f;
        continue;
      }
      const float inv = 1.0f / l;
      for (int64_t d = 0; d < dh; ++d) out[d] = o[d] * inv;
    }
  }
}

}  // namespace dvr
