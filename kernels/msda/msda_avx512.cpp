// AVX-512 variant, the structure of the AVX2 one with 16 lanes: the taps of an item's samples are
// computed 16 at a time (the canonical tap formula, lane by lane, tails under a mask), then each
// head's samples are accumulated with lanes over its channels: ceil(D / 16) accumulators (the last
// one half used when D % 16 = 8), samples in order, corners in canonical order.
#include <immintrin.h>

#include "kernels/msda/msda.h"
#include "kernels/msda/msda_walk.h"

// GCC 12 reports the self-initialised _mm512_undefined_ps() inside its own gather intrinsics.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

namespace dvr {

namespace {

struct TapTable {
  alignas(64) float w[4][kItemPad];
  alignas(64) int32_t off0[kItemPad], off1[kItemPad], inside[kItemPad];
};

inline __m512i load_i32(const int32_t* p) { return _mm512_load_si512(p); }
inline void store_i32(int32_t* p, __m512i v) { _mm512_store_si512(p, v); }

// Taps of samples j .. j + 15 (the canonical formula of bilinear.h, lane by lane).
inline void taps16(const LevelTable& lt, int j, __m512 u, __m512 v, __m512 a, TapTable* t) {
  __m512 x = _mm512_fmadd_ps(u, _mm512_load_ps(lt.width + j), _mm512_set1_ps(-0.5f));
  __m512 y = _mm512_fmadd_ps(v, _mm512_load_ps(lt.height + j), _mm512_set1_ps(-0.5f));
  const __m512 lo = _mm512_set1_ps(-2.0f);
  const __m512 x_hi = _mm512_load_ps(lt.width_hi + j), y_hi = _mm512_load_ps(lt.height_hi + j);
  // Explicit compare-and-blend: (x > lo) ? x : lo, then (x < hi) ? x : hi, NaN included.
  x = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(x, lo, _CMP_GT_OQ), lo, x);
  x = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(x, x_hi, _CMP_LT_OQ), x_hi, x);
  y = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(y, lo, _CMP_GT_OQ), lo, y);
  y = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(y, y_hi, _CMP_LT_OQ), y_hi, y);
  const __m512 xf = _mm512_roundscale_ps(x, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  const __m512 yf = _mm512_roundscale_ps(y, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  const __m512 fx = _mm512_sub_ps(x, xf), fy = _mm512_sub_ps(y, yf);
  const __m512 one = _mm512_set1_ps(1.0f);
  const __m512 gx = _mm512_sub_ps(one, fx), gy = _mm512_sub_ps(one, fy);
  const __m512 ay0 = _mm512_mul_ps(a, gy), ay1 = _mm512_mul_ps(a, fy);
  _mm512_store_ps(t->w[0] + j, _mm512_mul_ps(ay0, gx));
  _mm512_store_ps(t->w[1] + j, _mm512_mul_ps(ay0, fx));
  _mm512_store_ps(t->w[2] + j, _mm512_mul_ps(ay1, gx));
  _mm512_store_ps(t->w[3] + j, _mm512_mul_ps(ay1, fx));

  const __m512i ix = _mm512_cvttps_epi32(xf), iy = _mm512_cvttps_epi32(yf);
  const __m512i w = load_i32(lt.width_i + j), h = load_i32(lt.height_i + j);
  const __m512i m1 = _mm512_set1_epi32(-1), m2 = _mm512_set1_epi32(-2);
  const __mmask16 cx0 = _mm512_cmpgt_epi32_mask(ix, m1) & _mm512_cmpgt_epi32_mask(w, ix);
  const __mmask16 cx1 =
      _mm512_cmpgt_epi32_mask(ix, m2) & _mm512_cmpgt_epi32_mask(_mm512_add_epi32(w, m1), ix);
  const __mmask16 cy0 = _mm512_cmpgt_epi32_mask(iy, m1) & _mm512_cmpgt_epi32_mask(h, iy);
  const __mmask16 cy1 =
      _mm512_cmpgt_epi32_mask(iy, m2) & _mm512_cmpgt_epi32_mask(_mm512_add_epi32(h, m1), iy);
  __m512i inside = _mm512_maskz_mov_epi32(cy0 & cx0, _mm512_set1_epi32(1));
  inside = _mm512_mask_or_epi32(inside, cy0 & cx1, inside, _mm512_set1_epi32(2));
  inside = _mm512_mask_or_epi32(inside, cy1 & cx0, inside, _mm512_set1_epi32(4));
  inside = _mm512_mask_or_epi32(inside, cy1 & cx1, inside, _mm512_set1_epi32(8));
  store_i32(t->inside + j, inside);

  const __m512i row0 =
      _mm512_add_epi32(load_i32(lt.start + j), _mm512_add_epi32(_mm512_mullo_epi32(iy, w), ix));
  const __m512i ldv = _mm512_set1_epi32(lt.ldv);
  store_i32(t->off0 + j, _mm512_mullo_epi32(row0, ldv));
  store_i32(t->off1 + j, _mm512_mullo_epi32(_mm512_add_epi32(row0, w), ldv));
}

void build_taps(const LevelTable& lt, const Item& it, TapTable* t) {
  const int n = it.heads * lt.per_head;
  const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  const __m512i odd = _mm512_add_epi32(even, _mm512_set1_epi32(1));
  for (int j = 0; j < n; j += 16) {
    const int count = n - j;
    __m512 lo, hi, a;
    if (count >= 16) {
      lo = _mm512_loadu_ps(it.loc + 2 * j);
      hi = _mm512_loadu_ps(it.loc + 2 * j + 16);
      a = _mm512_loadu_ps(it.weights + j);
    } else {
      // Lanes below count (pairs: 2 * count floats) are read, the others are zero.
      const __mmask32 pairs = static_cast<__mmask32>((uint64_t{1} << (2 * count)) - 1);
      lo = _mm512_maskz_loadu_ps(static_cast<__mmask16>(pairs), it.loc + 2 * j);
      hi = _mm512_maskz_loadu_ps(static_cast<__mmask16>(pairs >> 16), it.loc + 2 * j + 16);
      a = _mm512_maskz_loadu_ps(static_cast<__mmask16>((1u << count) - 1), it.weights + j);
    }
    __m512 u = _mm512_permutex2var_ps(lo, even, hi);
    __m512 v = _mm512_permutex2var_ps(lo, odd, hi);
    if (it.ref) {
      const __m512i a2 = load_i32(lt.anchor2 + j);
      u = _mm512_add_ps(_mm512_i32gather_ps(a2, it.ref, 4), u);
      v = _mm512_add_ps(_mm512_i32gather_ps(a2, it.ref + 1, 4), v);
    }
    taps16(lt, j, u, v, a, t);
  }
}

// NV = D / 8 eight-channel groups: NV / 2 full vectors, plus one half vector when NV is odd.
template <int NV>
struct Channels {
  static constexpr int kVectors = (NV + 1) / 2;
  static constexpr __mmask16 kLastMask = NV % 2 ? 0x00FF : 0xFFFF;
  static __m512 load(const float* p, int i) {
    return NV % 2 && i == kVectors - 1 ? _mm512_maskz_loadu_ps(kLastMask, p + 16 * i)
                                       : _mm512_loadu_ps(p + 16 * i);
  }
  static void store(float* p, int i, __m512 v) {
    if (NV % 2 && i == kVectors - 1)
      _mm512_mask_storeu_ps(p + 16 * i, kLastMask, v);
    else
      _mm512_storeu_ps(p + 16 * i, v);
  }
};

template <int NV>
inline void fma_corner(__m512 w, const float* px, __m512* acc) {
  using C = Channels<NV>;
  for (int i = 0; i < C::kVectors; ++i) acc[i] = _mm512_fmadd_ps(w, C::load(px, i), acc[i]);
}

// acc += sample s, corners in canonical order.
template <int NV>
inline void accumulate_sample(const TapTable& t, int s, const float* hv, int64_t ldv, __m512* acc) {
  const int32_t inside = t.inside[s];
  if (inside == 0) return;
  const int64_t o0 = t.off0[s], o1 = t.off1[s];
  if (inside == 15) {
    fma_corner<NV>(_mm512_set1_ps(t.w[0][s]), hv + o0, acc);
    fma_corner<NV>(_mm512_set1_ps(t.w[1][s]), hv + (o0 + ldv), acc);
    fma_corner<NV>(_mm512_set1_ps(t.w[2][s]), hv + o1, acc);
    fma_corner<NV>(_mm512_set1_ps(t.w[3][s]), hv + (o1 + ldv), acc);
  } else {
    if (inside & 1) fma_corner<NV>(_mm512_set1_ps(t.w[0][s]), hv + o0, acc);
    if (inside & 2) fma_corner<NV>(_mm512_set1_ps(t.w[1][s]), hv + (o0 + ldv), acc);
    if (inside & 4) fma_corner<NV>(_mm512_set1_ps(t.w[2][s]), hv + o1, acc);
    if (inside & 8) fma_corner<NV>(_mm512_set1_ps(t.w[3][s]), hv + (o1 + ldv), acc);
  }
}

// Heads h .. h + G - 1 of the item: each head's output (or running sum) += its samples in order.
// The G heads' sums are independent chains interleaved sample by sample, which hides the FMA
// latency of one chain (4 corners x 4 cycles per sample) without changing any head's order.
template <int NV, int G>
inline void accumulate_heads(const LevelTable& lt, const TapTable& t, const Item& it, int h,
                             int64_t ldv) {
  using C = Channels<NV>;
  __m512 acc[G][C::kVectors];
  for (int g = 0; g < G; ++g) {
    const float* out = it.out + (h + g) * 8 * NV;
    for (int i = 0; i < C::kVectors; ++i)
      acc[g][i] = it.first ? _mm512_setzero_ps() : C::load(out, i);
  }
  for (int s = 0; s < lt.per_head; ++s) {
#pragma GCC unroll 4
    for (int g = 0; g < G; ++g) {
      accumulate_sample<NV>(t, (h + g) * lt.per_head + s, it.value + (h + g) * 8 * NV, ldv, acc[g]);
    }
  }
  for (int g = 0; g < G; ++g) {
    float* out = it.out + (h + g) * 8 * NV;
    if (it.divide) {
      const __m512 count = _mm512_set1_ps(it.count);
      for (int i = 0; i < C::kVectors; ++i) acc[g][i] = _mm512_div_ps(acc[g][i], count);
    }
    for (int i = 0; i < C::kVectors; ++i) C::store(out, i, acc[g][i]);
  }
}

// About 8 accumulator registers of the 32.
template <int NV>
void accumulate_item(const LevelTable& lt, const TapTable& t, const Item& it, int64_t ldv) {
  constexpr int kVectors = Channels<NV>::kVectors;
  constexpr int G = kVectors >= 4 ? 2 : 4;
  int h = 0;
  for (; h + G <= it.heads; h += G) accumulate_heads<NV, G>(lt, t, it, h, ldv);
  for (; h < it.heads; ++h) accumulate_heads<NV, 1>(lt, t, it, h, ldv);
}

template <int NV>
struct Run {
  template <class Cursor>
  static void items(const LevelTable& lt, int64_t ldv, Cursor cursor) {
    TapTable taps;
    for (; cursor.valid(); cursor.advance()) {
      const Item it = cursor.item();
      build_taps(lt, it, &taps);
      accumulate_item<NV>(lt, taps, it, ldv);
    }
  }
};

}  // namespace

void msda_avx512(const MsdaArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.levels, a.points, 0, a.ldv, &lt);
  const Range qs = split_range(a.queries, ts);
  with_head_dim<Run>(a.head_dim, lt, a.ldv,
                     PlainCursor{&a, qs.begin, qs.end, lt.per_head, lt.heads_per_item});
}

void msda_cameras_avx512(const MsdaCamerasArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.levels, a.points, a.pairs.anchors, a.ldv, &lt);
  const Range qs = msda_cameras_query_range(a.pairs, ts);
  zero_unseen_rows(a, qs);
  with_head_dim<Run>(a.head_dim, lt, a.ldv, CamerasCursor(&a, qs, lt));
}

}  // namespace dvr
