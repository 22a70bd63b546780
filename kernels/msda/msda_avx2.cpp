// AVX2 + FMA variant. Work goes query by query (msda_cameras: (query, camera) pair by pair): the
// taps of all the item's heads * L * P samples are computed 8 at a time into a table (the canonical
// tap formula, lane by lane), then the heads' samples are accumulated with lanes over the channels:
// D / 8 accumulators per head, samples in order, corners in canonical order, the sums of 2-4 heads
// interleaved. (Prefetching the next item's value rows was tried: no measurable gain, about 10
// more instructions per sample.)
#include <immintrin.h>

#include "kernels/msda/msda.h"
#include "kernels/msda/msda_walk.h"

namespace dvr {

namespace {

// The taps of one item: corner weights, the offsets (in floats, from the head's pixel row 0) of
// corners (y0, x0) and (y0 + 1, x0), and the inside mask.
struct TapTable {
  alignas(32) float w[4][kItemPad];
  alignas(32) int32_t off0[kItemPad], off1[kItemPad], inside[kItemPad];
};

inline __m256i lanes_below(int count) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(count), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// Deinterleaves 8 (u, v) pairs starting at loc; only the first `count` pairs are read.
inline void load_uv(const float* loc, int count, __m256* u, __m256* v) {
  __m256 lo, hi;
  if (count >= 8) {
    lo = _mm256_loadu_ps(loc);
    hi = _mm256_loadu_ps(loc + 8);
  } else {
    lo = _mm256_maskload_ps(loc, lanes_below(2 * count));
    hi = _mm256_maskload_ps(loc + 8, lanes_below(2 * count - 8));
  }
  // lo = u0 v0 u1 v1 | u2 v2 u3 v3,  hi = u4 v4 u5 v5 | u6 v6 u7 v7
  const __m256 us =
      _mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(2, 0, 2, 0));  // u0 u1 u4 u5 | u2 u3 u6 u7
  const __m256 vs = _mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(3, 1, 3, 1));
  *u = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(us), _MM_SHUFFLE(3, 1, 2, 0)));
  *v = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(vs), _MM_SHUFFLE(3, 1, 2, 0)));
}

inline __m256 load_partial(const float* p, int count) {
  return count >= 8 ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, lanes_below(count));
}

inline __m256i load_i32(const int32_t* p) {
  return _mm256_load_si256(reinterpret_cast<const __m256i*>(p));
}

inline void store_i32(int32_t* p, __m256i v) {
  _mm256_store_si256(reinterpret_cast<__m256i*>(p), v);
}

// Taps of samples j .. j + 7 (the canonical formula of bilinear.h, lane by lane).
inline void taps8(const LevelTable& lt, int j, __m256 u, __m256 v, __m256 a, TapTable* t) {
  __m256 x = _mm256_fmadd_ps(u, _mm256_load_ps(lt.width + j), _mm256_set1_ps(-0.5f));
  __m256 y = _mm256_fmadd_ps(v, _mm256_load_ps(lt.height + j), _mm256_set1_ps(-0.5f));
  const __m256 lo = _mm256_set1_ps(-2.0f);
  // max_ps(x, lo) is (x > lo) ? x : lo and min_ps(x, hi) is (x < hi) ? x : hi, NaN included.
  x = _mm256_min_ps(_mm256_max_ps(x, lo), _mm256_load_ps(lt.width_hi + j));
  y = _mm256_min_ps(_mm256_max_ps(y, lo), _mm256_load_ps(lt.height_hi + j));
  const __m256 xf = _mm256_round_ps(x, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  const __m256 yf = _mm256_round_ps(y, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  const __m256 fx = _mm256_sub_ps(x, xf), fy = _mm256_sub_ps(y, yf);
  const __m256 one = _mm256_set1_ps(1.0f);
  const __m256 gx = _mm256_sub_ps(one, fx), gy = _mm256_sub_ps(one, fy);
  const __m256 ay0 = _mm256_mul_ps(a, gy), ay1 = _mm256_mul_ps(a, fy);
  _mm256_store_ps(t->w[0] + j, _mm256_mul_ps(ay0, gx));
  _mm256_store_ps(t->w[1] + j, _mm256_mul_ps(ay0, fx));
  _mm256_store_ps(t->w[2] + j, _mm256_mul_ps(ay1, gx));
  _mm256_store_ps(t->w[3] + j, _mm256_mul_ps(ay1, fx));

  const __m256i ix = _mm256_cvttps_epi32(xf), iy = _mm256_cvttps_epi32(yf);
  const __m256i w = load_i32(lt.width_i + j), h = load_i32(lt.height_i + j);
  const __m256i m1 = _mm256_set1_epi32(-1), m2 = _mm256_set1_epi32(-2);
  const __m256i cx0 = _mm256_and_si256(_mm256_cmpgt_epi32(ix, m1), _mm256_cmpgt_epi32(w, ix));
  const __m256i cx1 =
      _mm256_and_si256(_mm256_cmpgt_epi32(ix, m2), _mm256_cmpgt_epi32(_mm256_add_epi32(w, m1), ix));
  const __m256i cy0 = _mm256_and_si256(_mm256_cmpgt_epi32(iy, m1), _mm256_cmpgt_epi32(h, iy));
  const __m256i cy1 =
      _mm256_and_si256(_mm256_cmpgt_epi32(iy, m2), _mm256_cmpgt_epi32(_mm256_add_epi32(h, m1), iy));
  __m256i inside = _mm256_and_si256(_mm256_and_si256(cy0, cx0), _mm256_set1_epi32(1));
  inside =
      _mm256_or_si256(inside, _mm256_and_si256(_mm256_and_si256(cy0, cx1), _mm256_set1_epi32(2)));
  inside =
      _mm256_or_si256(inside, _mm256_and_si256(_mm256_and_si256(cy1, cx0), _mm256_set1_epi32(4)));
  inside =
      _mm256_or_si256(inside, _mm256_and_si256(_mm256_and_si256(cy1, cx1), _mm256_set1_epi32(8)));
  store_i32(t->inside + j, inside);

  const __m256i row0 =
      _mm256_add_epi32(load_i32(lt.start + j), _mm256_add_epi32(_mm256_mullo_epi32(iy, w), ix));
  const __m256i ldv = _mm256_set1_epi32(lt.ldv);
  store_i32(t->off0 + j, _mm256_mullo_epi32(row0, ldv));
  store_i32(t->off1 + j, _mm256_mullo_epi32(_mm256_add_epi32(row0, w), ldv));
}

void build_taps(const LevelTable& lt, const Item& it, TapTable* t) {
  const int n = it.heads * lt.per_head;
  for (int j = 0; j < n; j += 8) {
    const int count = n - j;
    __m256 u, v;
    load_uv(it.loc + 2 * j, count, &u, &v);
    if (it.ref) {
      const __m256i a2 = load_i32(lt.anchor2 + j);
      if (lt.anchors <= 4) {
        // The pair's anchors fit one register: permutes instead of gathers.
        const __m256 ref = _mm256_maskload_ps(it.ref, lanes_below(2 * lt.anchors));
        u = _mm256_add_ps(_mm256_permutevar8x32_ps(ref, a2), u);
        v = _mm256_add_ps(_mm256_permutevar8x32_ps(ref, _mm256_add_epi32(a2, _mm256_set1_epi32(1))),
                          v);
      } else {
        u = _mm256_add_ps(_mm256_i32gather_ps(it.ref, a2, 4), u);
        v = _mm256_add_ps(_mm256_i32gather_ps(it.ref + 1, a2, 4), v);
      }
    }
    taps8(lt, j, u, v, load_partial(it.weights + j, count), t);
  }
}

template <int NV>
inline void fma_corner(__m256 w, const float* px, __m256* acc) {
  for (int i = 0; i < NV; ++i) acc[i] = _mm256_fmadd_ps(w, _mm256_loadu_ps(px + 8 * i), acc[i]);
}

// acc += sample s, corners in canonical order.
template <int NV>
inline void accumulate_sample(const TapTable& t, int s, const float* hv, int64_t ldv, __m256* acc) {
  const int32_t inside = t.inside[s];
  if (inside == 0) return;
  const int64_t o0 = t.off0[s], o1 = t.off1[s];
  if (inside == 15) {
    fma_corner<NV>(_mm256_set1_ps(t.w[0][s]), hv + o0, acc);
    fma_corner<NV>(_mm256_set1_ps(t.w[1][s]), hv + (o0 + ldv), acc);
    fma_corner<NV>(_mm256_set1_ps(t.w[2][s]), hv + o1, acc);
    fma_corner<NV>(_mm256_set1_ps(t.w[3][s]), hv + (o1 + ldv), acc);
  } else {
    if (inside & 1) fma_corner<NV>(_mm256_set1_ps(t.w[0][s]), hv + o0, acc);
    if (inside & 2) fma_corner<NV>(_mm256_set1_ps(t.w[1][s]), hv + (o0 + ldv), acc);
    if (inside & 4) fma_corner<NV>(_mm256_set1_ps(t.w[2][s]), hv + o1, acc);
    if (inside & 8) fma_corner<NV>(_mm256_set1_ps(t.w[3][s]), hv + (o1 + ldv), acc);
  }
}

// Heads h .. h + G - 1 of the item: each head's output (or running sum) += its samples in order.
// The G heads' sums are independent chains interleaved sample by sample, which hides the FMA
// latency of one chain (4 corners x 4 cycles per sample) without changing any head's order.
template <int NV, int G>
inline void accumulate_heads(const LevelTable& lt, const TapTable& t, const Item& it, int h,
                             int64_t ldv) {
  __m256 acc[G][NV];
  for (int g = 0; g < G; ++g) {
    const float* out = it.out + (h + g) * 8 * NV;
    for (int i = 0; i < NV; ++i)
      acc[g][i] = it.first ? _mm256_setzero_ps() : _mm256_loadu_ps(out + 8 * i);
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
      const __m256 count = _mm256_set1_ps(it.count);
      for (int i = 0; i < NV; ++i) acc[g][i] = _mm256_div_ps(acc[g][i], count);
    }
    for (int i = 0; i < NV; ++i) _mm256_storeu_ps(out + 8 * i, acc[g][i]);
  }
}

// About 8 accumulator registers of the 16.
template <int NV>
void accumulate_item(const LevelTable& lt, const TapTable& t, const Item& it, int64_t ldv) {
  constexpr int G = NV >= 8 ? 1 : NV >= 4 ? 2 : 4;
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

void msda_avx2(const MsdaArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, 0, a.ldv, &lt);
  const Range qs = split_range(a.queries, ts);
  with_head_dim<Run>(a.head_dim, lt, a.ldv,
                     PlainCursor{&a, qs.begin, qs.end, lt.per_head, lt.heads_per_item});
}

void msda_cameras_avx2(const MsdaCamerasArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, a.pairs.anchors, a.ldv, &lt);
  const Range qs = msda_cameras_query_range(a.pairs, ts);
  zero_unseen_rows(a, qs);
  with_head_dim<Run>(a.head_dim, lt, a.ldv, CamerasCursor(&a, qs, lt));
}

}  // namespace dvr
