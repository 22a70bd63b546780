// AVX-512 variant, the walk of the AVX2 one with 16 lanes: the taps of an item's samples are
// computed 16 at a time (the canonical tap formula, lane by lane, tails under a mask) into a table
// of corner weights and corner pointers, then each head's samples are accumulated with lanes over
// its channels: ceil(D / 16) accumulators (the last one half used when D % 16 = 8), samples in
// order, corners in canonical order. Unlike the AVX2 variant the accumulation has no branch: a
// corner outside the map points at kZeros with weight -0.0f, which leaves the sum unchanged bit
// for bit (msda_walk.h), and up to 8 heads' chains are interleaved. Measured on Zen 5, this was
// faster here and slower in the AVX2 variant (which has half the registers and keeps the
// per-sample branch).
#include <immintrin.h>

#include "kernels/msda/msda.h"
#include "kernels/msda/msda_walk.h"

// GCC 12 reports the self-initialised _mm512_undefined_ps() inside its own gather intrinsics.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

namespace dvr {

namespace {

// The taps of one item, per corner k: the weight and where the corner's channels are (-0.0f and
// kZeros for a corner outside the map, msda_walk.h).
struct TapTable {
  alignas(64) float w[4][kItemPad];
  alignas(64) const float* ptr[4][kItemPad];
};

inline __m512i load_i32(const int32_t* p) { return _mm512_load_si512(p); }

// Corner k of samples j .. j + 15: its weights (-0.0f where outside) and pointers.
inline void store_corner(TapTable* t, int k, int j, __mmask16 in, __m512 w, __m512i off,
                         __m512i base) {
  const __m512i zero = _mm512_set1_epi64(reinterpret_cast<intptr_t>(kZeros));
  _mm512_store_ps(t->w[k] + j, _mm512_mask_blend_ps(in, _mm512_set1_ps(-0.0f), w));
  const __m512i lo = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(off));
  const __m512i hi = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(off, 1));
  __m512i* p = reinterpret_cast<__m512i*>(t->ptr[k] + j);
  _mm512_store_si512(p, _mm512_mask_blend_epi64(static_cast<__mmask8>(in), zero,
                                                _mm512_add_epi64(base, _mm512_slli_epi64(lo, 2))));
  _mm512_store_si512(p + 1,
                     _mm512_mask_blend_epi64(static_cast<__mmask8>(in >> 8), zero,
                                             _mm512_add_epi64(base, _mm512_slli_epi64(hi, 2))));
}

// Taps of samples j .. j + 15 (the canonical formula of bilinear.h, lane by lane); value is the
// item's first head's channels of pixel row 0.
inline void taps16(const LevelTable& lt, int j, __m512 u, __m512 v, __m512 a, const float* value,
                   TapTable* t) {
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
  const __m512i ix = _mm512_cvttps_epi32(xf), iy = _mm512_cvttps_epi32(yf);
  const __m512i w = load_i32(lt.width_i + j), h = load_i32(lt.height_i + j);
  const __m512i m1 = _mm512_set1_epi32(-1), m2 = _mm512_set1_epi32(-2);
  const __mmask16 cx0 = _mm512_cmpgt_epi32_mask(ix, m1) & _mm512_cmpgt_epi32_mask(w, ix);
  const __mmask16 cx1 =
      _mm512_cmpgt_epi32_mask(ix, m2) & _mm512_cmpgt_epi32_mask(_mm512_add_epi32(w, m1), ix);
  const __mmask16 cy0 = _mm512_cmpgt_epi32_mask(iy, m1) & _mm512_cmpgt_epi32_mask(h, iy);
  const __mmask16 cy1 =
      _mm512_cmpgt_epi32_mask(iy, m2) & _mm512_cmpgt_epi32_mask(_mm512_add_epi32(h, m1), iy);

  // Offsets in floats from the item's value pointer: (start + y0 * W + x0) * ldv + head channels.
  const __m512i row0 =
      _mm512_add_epi32(load_i32(lt.start + j), _mm512_add_epi32(_mm512_mullo_epi32(iy, w), ix));
  const __m512i ldv = _mm512_set1_epi32(lt.ldv), head = load_i32(lt.head_off + j);
  const __m512i o0 = _mm512_add_epi32(_mm512_mullo_epi32(row0, ldv), head);
  const __m512i o1 = _mm512_add_epi32(_mm512_mullo_epi32(_mm512_add_epi32(row0, w), ldv), head);
  const __m512i base = _mm512_set1_epi64(reinterpret_cast<intptr_t>(value));
  store_corner(t, 0, j, cy0 & cx0, _mm512_mul_ps(ay0, gx), o0, base);
  store_corner(t, 1, j, cy0 & cx1, _mm512_mul_ps(ay0, fx), _mm512_add_epi32(o0, ldv), base);
  store_corner(t, 2, j, cy1 & cx0, _mm512_mul_ps(ay1, gx), o1, base);
  store_corner(t, 3, j, cy1 & cx1, _mm512_mul_ps(ay1, fx), _mm512_add_epi32(o1, ldv), base);
}

void build_taps(const LevelTable& lt, const Item& it, TapTable* t) {
  const int n = it.heads * lt.per_head;
  const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  const __m512i odd = _mm512_add_epi32(even, _mm512_set1_epi32(1));
  const __mmask16 ref_lanes =
      static_cast<__mmask16>(lt.anchors <= 8 ? (1u << (2 * lt.anchors)) - 1 : 0);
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
      if (lt.anchors <= 8) {
        // The pair's anchors fit one register: permutes instead of gathers.
        const __m512 ref = _mm512_maskz_loadu_ps(ref_lanes, it.ref);
        u = _mm512_add_ps(_mm512_permutexvar_ps(a2, ref), u);
        v = _mm512_add_ps(_mm512_permutexvar_ps(_mm512_add_epi32(a2, _mm512_set1_epi32(1)), ref),
                          v);
      } else {
        u = _mm512_add_ps(_mm512_i32gather_ps(a2, it.ref, 4), u);
        v = _mm512_add_ps(_mm512_i32gather_ps(a2, it.ref + 1, 4), v);
      }
    }
    taps16(lt, j, u, v, a, it.value, t);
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

// Heads h .. h + G - 1 of the item: each head's output (or running sum) += its samples in order,
// corners in canonical order (those outside add -0.0f * 0). The G heads' sums are independent
// chains interleaved sample by sample, which hides the FMA latency of one chain (4 corners x 4
// cycles per sample) and the loads' latency without changing any head's order.
template <int NV, int G>
inline void accumulate_heads(const TapTable& t, const Item& it, int h, int per_head) {
  using C = Channels<NV>;
  __m512 acc[G][C::kVectors];
  for (int g = 0; g < G; ++g) {
    const float* out = it.out + (h + g) * 8 * NV;
    for (int i = 0; i < C::kVectors; ++i)
      acc[g][i] = it.first ? _mm512_setzero_ps() : C::load(out, i);
  }
  const int j0 = h * per_head;
  for (int s = 0; s < per_head; ++s) {
#pragma GCC unroll 8
    for (int g = 0; g < G; ++g) {
      const int j = j0 + g * per_head + s;
#pragma GCC unroll 4
      for (int k = 0; k < 4; ++k) fma_corner<NV>(_mm512_set1_ps(t.w[k][j]), t.ptr[k][j], acc[g]);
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

// The item's heads from h on, in groups of G, G / 2, ..., 1.
template <int NV, int G>
inline void accumulate_rest(const TapTable& t, const Item& it, int h, int per_head) {
  if constexpr (G >= 1) {
    for (; h + G <= it.heads; h += G) accumulate_heads<NV, G>(t, it, h, per_head);
    accumulate_rest<NV, G / 2>(t, it, h, per_head);
  }
}

// About 16 accumulator registers of the 32.
template <int NV>
void accumulate_item(const LevelTable& lt, const TapTable& t, const Item& it) {
  constexpr int kVectors = Channels<NV>::kVectors;
  constexpr int G = kVectors >= 4 ? 4 : 8;
  accumulate_rest<NV, G>(t, it, 0, lt.per_head);
}

template <int NV>
struct Run {
  template <class Cursor>
  static void items(const LevelTable& lt, Cursor cursor) {
    TapTable taps;
    for (; cursor.valid(); cursor.advance()) {
      const Item it = cursor.item();
      build_taps(lt, it, &taps);
      accumulate_item<NV>(lt, taps, it);
    }
  }
};

}  // namespace

void msda_avx512(const MsdaArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, 0, a.ldv, &lt);
  const Range qs = split_range(a.queries, ts);
  with_head_dim<Run>(a.head_dim, lt,
                     PlainCursor{&a, qs.begin, qs.end, lt.per_head, lt.heads_per_item});
}

void msda_cameras_avx512(const MsdaCamerasArgs& a, ThreadSlice ts) {
  LevelTable lt;
  fill_level_table(a.level, a.heads, a.head_dim, a.levels, a.points, a.pairs.anchors, a.ldv, &lt);
  const Range qs = msda_cameras_query_range(a.pairs, ts);
  zero_unseen_rows(a, qs);
  with_head_dim<Run>(a.head_dim, lt, CamerasCursor(&a, qs, lt));
}

}  // namespace dvr
