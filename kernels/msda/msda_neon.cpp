// NEON variant, the structure of the AVX2 one with 4 lanes: the taps of an item's samples are
// computed 4 at a time (the canonical tap formula, lane by lane), then each head's samples are
// accumulated with lanes over its channels: D / 4 accumulators, samples in order, corners in
// canonical order, several heads' independent sums interleaved.
#include <arm_neon.h>

#include "kernels/msda/msda.h"
#include "kernels/msda/msda_walk.h"

namespace dvr {

namespace {

// The taps of one item: the four corner weights of sample s at w[4 s .. 4 s + 3], the offsets (in
// floats, from the head's pixel row 0) of corners (y0, x0) and (y0 + 1, x0), and the inside mask.
struct TapTable {
  alignas(16) float w[4 * kItemPad];
  alignas(16) int32_t off0[kItemPad], off1[kItemPad], inside[kItemPad];
};

// Taps of samples j .. j + 3 (the canonical formula of bilinear.h, lane by lane).
inline void taps4(const LevelTable& lt, int j, float32x4_t u, float32x4_t v, float32x4_t a,
                  TapTable* t) {
  const float32x4_t half = vdupq_n_f32(-0.5f);
  float32x4_t x = vfmaq_f32(half, u, vld1q_f32(lt.width + j));
  float32x4_t y = vfmaq_f32(half, v, vld1q_f32(lt.height + j));
  // Compare-and-select keeps the scalar NaN rule ((x > lo) ? x : lo); vmaxq would return NaN.
  const float32x4_t lo = vdupq_n_f32(-2.0f);
  const float32x4_t x_hi = vld1q_f32(lt.width_hi + j), y_hi = vld1q_f32(lt.height_hi + j);
  x = vbslq_f32(vcgtq_f32(x, lo), x, lo);
  x = vbslq_f32(vcltq_f32(x, x_hi), x, x_hi);
  y = vbslq_f32(vcgtq_f32(y, lo), y, lo);
  y = vbslq_f32(vcltq_f32(y, y_hi), y, y_hi);
  const float32x4_t xf = vrndmq_f32(x), yf = vrndmq_f32(y);
  const float32x4_t fx = vsubq_f32(x, xf), fy = vsubq_f32(y, yf);
  const float32x4_t one = vdupq_n_f32(1.0f);
  const float32x4_t gx = vsubq_f32(one, fx), gy = vsubq_f32(one, fy);
  const float32x4_t ay0 = vmulq_f32(a, gy), ay1 = vmulq_f32(a, fy);
  float32x4x4_t w;
  w.val[0] = vmulq_f32(ay0, gx);
  w.val[1] = vmulq_f32(ay0, fx);
  w.val[2] = vmulq_f32(ay1, gx);
  w.val[3] = vmulq_f32(ay1, fx);
  vst4q_f32(t->w + 4 * j, w);

  const int32x4_t ix = vcvtq_s32_f32(xf), iy = vcvtq_s32_f32(yf);
  const int32x4_t wi = vld1q_s32(lt.width_i + j), hi = vld1q_s32(lt.height_i + j);
  const int32x4_t m1 = vdupq_n_s32(-1), m2 = vdupq_n_s32(-2);
  const uint32x4_t cx0 = vandq_u32(vcgtq_s32(ix, m1), vcltq_s32(ix, wi));
  const uint32x4_t cx1 = vandq_u32(vcgtq_s32(ix, m2), vcltq_s32(ix, vaddq_s32(wi, m1)));
  const uint32x4_t cy0 = vandq_u32(vcgtq_s32(iy, m1), vcltq_s32(iy, hi));
  const uint32x4_t cy1 = vandq_u32(vcgtq_s32(iy, m2), vcltq_s32(iy, vaddq_s32(hi, m1)));
  uint32x4_t inside = vandq_u32(vandq_u32(cy0, cx0), vdupq_n_u32(1));
  inside = vorrq_u32(inside, vandq_u32(vandq_u32(cy0, cx1), vdupq_n_u32(2)));
  inside = vorrq_u32(inside, vandq_u32(vandq_u32(cy1, cx0), vdupq_n_u32(4)));
  inside = vorrq_u32(inside, vandq_u32(vandq_u32(cy1, cx1), vdupq_n_u32(8)));
  vst1q_s32(t->inside + j, vreinterpretq_s32_u32(inside));

  const int32x4_t row0 = vaddq_s32(vld1q_s32(lt.start + j), vmlaq_s32(ix, iy, wi));
  const int32x4_t ldv = vdupq_n_s32(lt.ldv);
  vst1q_s32(t->off0 + j, vmulq_s32(row0, ldv));
  vst1q_s32(t->off1 + j, vmulq_s32(vaddq_s32(row0, wi), ldv));
}

void build_taps(const LevelTable& lt, const Item& it, TapTable* t) {
  const int n = it.heads * lt.per_head;
  for (int j = 0; j < n; j += 4) {
    const int count = n - j;
    float32x4x2_t uv;
    float32x4_t a;
    if (count >= 4) {
      uv = vld2q_f32(it.loc + 2 * j);
      a = vld1q_f32(it.weights + j);
    } else {
      float tail_uv[8] = {0, 0, 0, 0, 0, 0, 0, 0}, tail_a[4] = {0, 0, 0, 0};
      for (int i = 0; i < count; ++i) {
        tail_uv[2 * i] = it.loc[2 * (j + i)];
        tail_uv[2 * i + 1] = it.loc[2 * (j + i) + 1];
        tail_a[i] = it.weights[j + i];
      }
      uv = vld2q_f32(tail_uv);
      a = vld1q_f32(tail_a);
    }
    if (it.ref) {
      float ru[4], rv[4];
      for (int i = 0; i < 4; ++i) {
        ru[i] = it.ref[lt.anchor2[j + i]];
        rv[i] = it.ref[lt.anchor2[j + i] + 1];
      }
      uv.val[0] = vaddq_f32(vld1q_f32(ru), uv.val[0]);
      uv.val[1] = vaddq_f32(vld1q_f32(rv), uv.val[1]);
    }
    taps4(lt, j, uv.val[0], uv.val[1], a, t);
  }
}

template <int NV, int K>
inline void fma_corner(float32x4_t w, const float* px, float32x4_t* acc) {
  for (int i = 0; i < NV; ++i) acc[i] = vfmaq_laneq_f32(acc[i], vld1q_f32(px + 4 * i), w, K);
}

// acc += sample s, corners in canonical order.
template <int NV>
inline void accumulate_sample(const TapTable& t, int s, const float* hv, int64_t ldv,
                              float32x4_t* acc) {
  const int32_t inside = t.inside[s];
  if (inside == 0) return;
  const float32x4_t w = vld1q_f32(t.w + 4 * s);
  const int64_t o0 = t.off0[s], o1 = t.off1[s];
  if (inside == 15) {
    fma_corner<NV, 0>(w, hv + o0, acc);
    fma_corner<NV, 1>(w, hv + (o0 + ldv), acc);
    fma_corner<NV, 2>(w, hv + o1, acc);
    fma_corner<NV, 3>(w, hv + (o1 + ldv), acc);
  } else {
    if (inside & 1) fma_corner<NV, 0>(w, hv + o0, acc);
    if (inside & 2) fma_corner<NV, 1>(w, hv + (o0 + ldv), acc);
    if (inside & 4) fma_corner<NV, 2>(w, hv + o1, acc);
    if (inside & 8) fma_corner<NV, 3>(w, hv + (o1 + ldv), acc);
  }
}

// Heads h .. h + G - 1 of the item, their independent sums interleaved sample by sample (hides
// the FMA latency of one chain without changing any head's order).
template <int NV, int G>
inline void accumulate_heads(const LevelTable& lt, const TapTable& t, const Item& it, int h,
                             int64_t ldv) {
  float32x4_t acc[G][NV];
  for (int g = 0; g < G; ++g) {
    const float* out = it.out + (h + g) * 4 * NV;
    for (int i = 0; i < NV; ++i) acc[g][i] = it.first ? vdupq_n_f32(0.0f) : vld1q_f32(out + 4 * i);
  }
  for (int s = 0; s < lt.per_head; ++s) {
#pragma GCC unroll 4
    for (int g = 0; g < G; ++g) {
      accumulate_sample<NV>(t, (h + g) * lt.per_head + s, it.value + (h + g) * 4 * NV, ldv, acc[g]);
    }
  }
  for (int g = 0; g < G; ++g) {
    float* out = it.out + (h + g) * 4 * NV;
    if (it.divide) {
      const float32x4_t count = vdupq_n_f32(it.count);
      for (int i = 0; i < NV; ++i) acc[g][i] = vdivq_f32(acc[g][i], count);
    }
    for (int i = 0; i < NV; ++i) vst1q_f32(out + 4 * i, acc[g][i]);
  }
}

// About 16 accumulator registers of the 32.
template <int NV>
void accumulate_item(const LevelTable& lt, const TapTable& t, const Item& it, int64_t ldv) {
  constexpr int G = NV >= 16 ? 1 : NV >= 8 ? 2 : 4;
  int h = 0;
  for (; h + G <= it.heads; h += G) accumulate_heads<NV, G>(lt, t, it, h, ldv);
  for (; h < it.heads; ++h) accumulate_heads<NV, 1>(lt, t, it, h, ldv);
}

// V = D / 8; NEON vectors hold 4 channels.
template <int V>
struct Run {
  template <class Cursor>
  static void items(const LevelTable& lt, int64_t ldv, Cursor cursor) {
    TapTable taps;
    for (; cursor.valid(); cursor.advance()) {
      const Item it = cursor.item();
      build_taps(lt, it, &taps);
      accumulate_item<2 * V>(lt, taps, it, ldv);
    }
  }
};

}  // namespace

void msda_neon(const MsdaArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, 0, a.ldv, &lt);
  const Range qs = split_range(a.queries, ts);
  with_head_dim<Run>(a.head_dim, lt, a.ldv,
                     PlainCursor{&a, qs.begin, qs.end, lt.per_head, lt.heads_per_item});
}

void msda_cameras_neon(const MsdaCamerasArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, a.pairs.anchors, a.ldv, &lt);
  const Range qs = msda_cameras_query_range(a.pairs, ts);
  zero_unseen_rows(a, qs);
  with_head_dim<Run>(a.head_dim, lt, a.ldv, CamerasCursor(&a, qs, lt));
}

}  // namespace dvr
