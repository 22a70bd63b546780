#pragma once
// The SIMD form of attention.h, written once over a vector-traits type T and instantiated by
// attention_avx2.cpp, attention_avx512.cpp and attention_neon.cpp (each with its own ISA flags;
// T lives in an anonymous namespace there, so every instantiation stays inside its file).
//
// T is the ISA's float traits (kernels/simd/vec_*.h: V, W, load, store, zero, splat, fmadd,
// mul, add, sub, max, lane_max, lane_halving_sum) extended with the tile shapes (score tiles of
// kScoreRows x kScoreVecs vectors, p V tiles of kPvRows x kPvVecs) and exp (math_simd.h). Each
// helper below performs, lane by lane, the canonical order of attention.h; the arithmetic of a
// lane never depends on W or on the tile shapes.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "kernels/attention/attention.h"
#include "kernels/core/zeros.h"
#include "kernels/gemm/gemm_pack_simd.h"
#include "kernels/math/math_scalar.h"

namespace dvr::attention_simd {

// s[r][slot0 + g W + lane] = scale * dot(q_r, key of that slot) for NR rows and G vectors of
// slots; kt is the transposed keys [d][kt_stride].
template <class T, int NR, int G>
inline void score_tile(const float* const* q, const float* kt, int64_t kt_stride, int64_t dh,
                       int64_t slot0, float scale, float* const* s) {
  using V = typename T::V;
  V acc[NR][G];
#pragma GCC unroll 16
  for (int r = 0; r < NR; ++r)
#pragma GCC unroll 16
    for (int g = 0; g < G; ++g) acc[r][g] = T::zero();
  const float* k = kt + slot0;
  for (int64_t d = 0; d < dh; ++d, k += kt_stride) {
    V kv[G];
#pragma GCC unroll 16
    for (int g = 0; g < G; ++g) kv[g] = T::load(k + g * T::W);
#pragma GCC unroll 16
    for (int r = 0; r < NR; ++r) {
      const V qv = T::splat(q[r][d]);
#pragma GCC unroll 16
      for (int g = 0; g < G; ++g) acc[r][g] = T::fmadd(qv, kv[g], acc[r][g]);
    }
  }
  const V vs = T::splat(scale);
#pragma GCC unroll 16
  for (int r = 0; r < NR; ++r)
#pragma GCC unroll 16
    for (int g = 0; g < G; ++g) T::store(s[r] + slot0 + g * T::W, T::mul(acc[r][g], vs));
}

template <class T, int NR>
inline void score_rows(const float* const* q, const float* kt, int64_t kt_stride, int64_t dh,
                       int64_t slots, float scale, float* const* s) {
  constexpr int G = T::kScoreVecs;
  int64_t j = 0;
  for (; j + G * T::W <= slots; j += G * T::W)
    score_tile<T, NR, G>(q, kt, kt_stride, dh, j, scale, s);
  for (; j < slots; j += T::W) score_tile<T, NR, 1>(q, kt, kt_stride, dh, j, scale, s);
}

// Scores of `rows` query rows against `slots` transposed keys (slots a multiple of W).
template <class T>
inline void scores(const float* const* q, int64_t rows, const float* kt, int64_t kt_stride,
                   int64_t dh, int64_t slots, float scale, float* const* s) {
  constexpr int NR = T::kScoreRows;
  int64_t r = 0;
  for (; r + NR <= rows; r += NR) score_rows<T, NR>(q + r, kt, kt_stride, dh, slots, scale, s + r);
  for (; r < rows; ++r) score_rows<T, 1>(q + r, kt, kt_stride, dh, slots, scale, s + r);
}

// Order-free maximum of n floats (n a multiple of W), the lanes reduced in registers (T::lane_max).
template <class T>
inline float max_of(const float* v, int64_t n) {
  typename T::V m = T::load(v);
  for (int64_t j = T::W; j < n; j += T::W) m = T::max(m, T::load(v + j));
  return T::lane_max(m);
}

// p[j] = exp(p[j] - m) for n floats (n a multiple of W).
template <class T>
inline void exp_shifted(float* p, int64_t n, float m) {
  const typename T::V vm = T::splat(m);
  for (int64_t j = 0; j < n; j += T::W) T::store(p + j, T::exp(T::sub(T::load(p + j), vm)));
}

// Halving tree over `slots` values (a power of two >= W): distances slots/2 .. W across vectors,
// then W/2 .. 1 across lanes.
template <class T, int64_t Slots>
inline float halving_tree(const float* p) {
  constexpr int64_t NV = Slots / T::W;
  typename T::V t[NV];
  for (int64_t k = 0; k < NV; ++k) t[k] = T::load(p + k * T::W);
  for (int64_t h = NV / 2; h >= 1; h /= 2)
    for (int64_t k = 0; k < h; ++k) t[k] = T::add(t[k], t[k + h]);
  return T::lane_halving_sum(t[0]);
}

// The 32-lane canonical sum of norm.h over n values padded with +0 to a multiple of 32 (all
// values are >= +0, so the padding leaves every partial sum unchanged).
template <class T>
inline float lane_sum32(const float* p, int64_t n_padded) {
  constexpr int NV = 32 / T::W;
  typename T::V s[NV];
  for (int k = 0; k < NV; ++k) s[k] = T::zero();
  for (int64_t c = 0; c < n_padded; c += 32)
    for (int k = 0; k < NV; ++k) s[k] = T::add(s[k], T::load(p + c + k * T::W));
  alignas(64) float lanes[32];
  for (int k = 0; k < NV; ++k) T::store(lanes + k * T::W, s[k]);
  return halving_tree<T, 32>(lanes);
}

// o_r[d0 + c W + lane] = fma chain over keys j of p_r[j] v_j for NR rows and C vectors of d.
// Keys [j0, j_common) are shared by all rows, then row r continues alone to j_end[r]. acc starts
// from o_r (already scaled by alpha) or from +0.
template <class T, int NR, int C>
inline void pv_tile(float* const* o, bool accumulate, const float* const* p, const float* v,
                    int64_t ldv, int64_t j0, int64_t j_common, const int64_t* j_end, int64_t d0) {
  using V = typename T::V;
  V acc[NR][C];
#pragma GCC unroll 16
  for (int r = 0; r < NR; ++r)
#pragma GCC unroll 16
    for (int c = 0; c < C; ++c) acc[r][c] = accumulate ? T::load(o[r] + d0 + c * T::W) : T::zero();
  for (int64_t j = j0; j < j_common; ++j) {
    const float* vj = v + j * ldv + d0;
    V vv[C];
#pragma GCC unroll 16
    for (int c = 0; c < C; ++c) vv[c] = T::load(vj + c * T::W);
#pragma GCC unroll 16
    for (int r = 0; r < NR; ++r) {
      const V pv = T::splat(p[r][j - j0]);
#pragma GCC unroll 16
      for (int c = 0; c < C; ++c) acc[r][c] = T::fmadd(pv, vv[c], acc[r][c]);
    }
  }
#pragma GCC unroll 16
  for (int r = 0; r < NR; ++r) {
    for (int64_t j = j_common; j < j_end[r]; ++j) {
      const V pv = T::splat(p[r][j - j0]);
      const float* vj = v + j * ldv + d0;
#pragma GCC unroll 16
      for (int c = 0; c < C; ++c) acc[r][c] = T::fmadd(pv, T::load(vj + c * T::W), acc[r][c]);
    }
  }
#pragma GCC unroll 16
  for (int r = 0; r < NR; ++r)
#pragma GCC unroll 16
    for (int c = 0; c < C; ++c) T::store(o[r] + d0 + c * T::W, acc[r][c]);
}

// The same for the last dh % W values of d, one at a time with scalar FMAs.
template <int NR>
inline void pv_tail(float* const* o, bool accumulate, const float* const* p, const float* v,
                    int64_t ldv, int64_t j0, const int64_t* j_end, int64_t d0, int64_t d1) {
  for (int r = 0; r < NR; ++r) {
    for (int64_t d = d0; d < d1; ++d) {
      float acc = accumulate ? o[r][d] : 0.0f;
      for (int64_t j = j0; j < j_end[r]; ++j) acc = std::fma(p[r][j - j0], v[j * ldv + d], acc);
      o[r][d] = acc;
    }
  }
}

template <class T, int NR>
inline void pv_rows(float* const* o, bool accumulate, const float* const* p, const float* v,
                    int64_t ldv, int64_t dh, int64_t j0, const int64_t* j_end) {
  int64_t j_common = j_end[0];
  for (int r = 1; r < NR; ++r) j_common = std::min(j_common, j_end[r]);
  constexpr int C = T::kPvVecs;
  int64_t d = 0;
  for (; d + C * T::W <= dh; d += C * T::W)
    pv_tile<T, NR, C>(o, accumulate, p, v, ldv, j0, j_common, j_end, d);
  for (; d + T::W <= dh; d += T::W)
    pv_tile<T, NR, 1>(o, accumulate, p, v, ldv, j0, j_common, j_end, d);
  if (d < dh) pv_tail<NR>(o, accumulate, p, v, ldv, j0, j_end, d, dh);
}

// p V for `rows` rows (row r uses keys [j0, j_end[r])).
template <class T>
inline void pv(float* const* o, bool accumulate, const float* const* p, int64_t rows,
               const float* v, int64_t ldv, int64_t dh, int64_t j0, const int64_t* j_end) {
  constexpr int NR = T::kPvRows;
  int64_t r = 0;
  for (; r + NR <= rows; r += NR)
    pv_rows<T, NR>(o + r, accumulate, p + r, v, ldv, dh, j0, j_end + r);
  for (; r < rows; ++r) pv_rows<T, 1>(o + r, accumulate, p + r, v, ldv, dh, j0, j_end + r);
}

template <class T>
inline void scale_row(float* o, int64_t dh, float factor) {
  const typename T::V f = T::splat(factor);
  int64_t d = 0;
  for (; d + T::W <= dh; d += T::W) T::store(o + d, T::mul(T::load(o + d), f));
  for (; d < dh; ++d) o[d] = o[d] * factor;
}

template <class T>
void mha(const MhaArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.Lq, ts);
  if (rows.empty()) return;
  const int64_t dh = a.head_dim, lk = attention_round_up(a.Lk, 32);
  float* kt = a.scratch + ts.ith * mha_scratch_floats_per_thread(a.Lk, a.heads, dh);
  float* sc = kt + a.heads * dh * lk;
  // Keys transposed per head, zero beyond Lk.
  for (int64_t h = 0; h < a.heads; ++h) {
    float* kth = kt + h * dh * lk;
    for (int64_t d = 0; d < dh; ++d)
      for (int64_t j = 0; j < lk; ++j)
        kth[d * lk + j] = j < a.Lk ? a.K[j * a.ldk + h * dh + d] : 0.0f;
  }
  for (int64_t i0 = rows.begin; i0 < rows.end; i0 += kMhaRowBlock) {
    const int64_t nr = std::min(kMhaRowBlock, rows.end - i0);
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* q[kMhaRowBlock];
      float* s[kMhaRowBlock];
      float* o[kMhaRowBlock];
      const float* p[kMhaRowBlock];
      int64_t j_end[kMhaRowBlock];
      for (int64_t r = 0; r < nr; ++r) {
        q[r] = a.Q + (i0 + r) * a.ldq + h * dh;
        s[r] = sc + r * lk;
        p[r] = s[r];
        o[r] = a.O + (i0 + r) * a.ldo + h * dh;
        j_end[r] = a.Lk;
      }
      scores<T>(q, nr, kt + h * dh * lk, lk, dh, lk, a.scale, s);
      int64_t live = 0;  // rows with at least one unmasked key, packed to the front
      float inv[kMhaRowBlock];
      float* o_live[kMhaRowBlock];
      const float* p_live[kMhaRowBlock];
      for (int64_t r = 0; r < nr; ++r) {
        if (a.mask) {
          const float* mrow = a.mask + (i0 + r) * a.ldmask;
          for (int64_t j = 0; j < a.Lk; ++j) s[r][j] = s[r][j] + mrow[j];
        }
        for (int64_t j = a.Lk; j < lk; ++j) s[r][j] = -INFINITY;
        const float m = max_of<T>(s[r], lk);
        if (m == -INFINITY) {
          for (int64_t d = 0; d < dh; ++d) o[r][d] = 0.0f;
          continue;
        }
        exp_shifted<T>(s[r], lk, m);
        inv[live] = 1.0f / lane_sum32<T>(s[r], lk);
        o_live[live] = o[r];
        p_live[live] = p[r];
        ++live;
      }
      pv<T>(o_live, false, p_live, live, a.V + h * dh, a.ldv, dh, 0, j_end);
      for (int64_t r = 0; r < live; ++r) scale_row<T>(o_live[r], dh, inv[r]);
    }
  }
}

// kt[d * lkp + j] = keys j of k (rows kld apart) for j in [j_begin, j_end) (multiples of 8),
// +0 for j >= lk: blocks of keys x d through the register transposes of gemm_pack_simd.h where
// the file has them, each key row read contiguously.
inline void transpose_keys(const float* k, int64_t kld, int64_t lk, int64_t dh, int64_t j_begin,
                           int64_t j_end, float* kt, int64_t lkp) {
  int64_t j0 = j_begin;
#if defined(DVR_PACK_TRANSPOSE)
  constexpr int B = kPackBlock;
  if (dh <= kZeroFloats) {
    for (; j0 + B <= j_end; j0 += B) {
      const float* rows[B];
      for (int r = 0; r < B; ++r) rows[r] = j0 + r < lk ? k + (j0 + r) * kld : kZeros;
      int64_t d = 0;
      for (; d + B <= dh; d += B) transpose_block(rows, d, kt + d * lkp + j0, lkp, B);
      for (; d < dh; ++d)
        for (int r = 0; r < B; ++r) kt[d * lkp + j0 + r] = rows[r][d];
    }
  }
#endif
  for (; j0 < j_end; j0 += 8) {
    const int64_t j1 = std::min(j_end, j0 + 8);
    for (int64_t d = 0; d < dh; ++d)
      for (int64_t j = j0; j < j1; ++j) kt[d * lkp + j] = j < lk ? k[j * kld + d] : 0.0f;
  }
}

template <class T>
void flash_attention(const FlashAttentionArgs& a, ThreadSlice ts) {
  const int64_t dh = a.head_dim;
  const int64_t kv_heads = a.kv_heads > 0 ? a.kv_heads : a.heads;
  const int64_t group = a.heads / kv_heads;
  const int64_t query_tiles = (a.Lq + kFlashQueryTile - 1) / kFlashQueryTile;
  const Range units = split_range(a.heads * query_tiles, ts);
  if (units.empty()) return;
  const int64_t lkp = attention_round_up(std::max<int64_t>(a.Lk, 1), kFlashKeyTile);
  float* kt = a.scratch + ts.ith * flash_attention_scratch_floats_per_thread(a.Lk, dh);
  float* vb = kt + dh * lkp;
  float* sc = vb + dh * lkp;
  float* ob = sc + kFlashQueryTile * kFlashKeyTile;
  const int64_t offset = a.Lk - a.Lq;
  int64_t kt_head = -1, kt_keys = 0;  // kv head and number of keys already transposed
  for (int64_t u = units.begin; u < units.end; ++u) {
    const int64_t h = u / query_tiles, kvh = h / group;
    const int64_t i0 = (u % query_tiles) * kFlashQueryTile;
    const int64_t nq = std::min(kFlashQueryTile, a.Lq - i0);
    int64_t vis[kFlashQueryTile];
    for (int64_t r = 0; r < nq; ++r)
      vis[r] = a.causal ? std::max<int64_t>(0, std::min(a.Lk, i0 + r + offset + 1)) : a.Lk;
    const int64_t vis_max = vis[nq - 1];
    // Transposed keys and contiguous values of this kv head, extended tile by tile as far as
    // this unit needs. Rows of K and V are a whole token apart (ldk, ldv): read in place, every
    // key of a p V tile would sit on its own page.
    if (kvh != kt_head) {
      kt_head = kvh;
      kt_keys = 0;
    }
    const int64_t need = std::min(lkp, attention_round_up(vis_max, kFlashKeyTile));
    transpose_keys(a.K + kvh * dh, a.ldk, a.Lk, dh, kt_keys, need, kt, lkp);
    for (int64_t j = kt_keys; j < std::min(need, a.Lk); ++j)
      std::copy(a.V + j * a.ldv + kvh * dh, a.V + j * a.ldv + kvh * dh + dh, vb + j * dh);
    kt_keys = std::max(kt_keys, need);

    float m[kFlashQueryTile], l[kFlashQueryTile];
    for (int64_t r = 0; r < nq; ++r) {
      m[r] = -INFINITY;
      l[r] = 0.0f;
    }
    for (int64_t j0 = 0; j0 < vis_max; j0 += kFlashKeyTile) {
      // Rows seeing at least one key of this tile: a suffix of the tile's rows (vis grows with r).
      int64_t r0 = 0;
      while (vis[r0] <= j0) ++r0;
      const int64_t rows = nq - r0;
      const float* q[kFlashQueryTile];
      float* s[kFlashQueryTile];
      float* o[kFlashQueryTile];
      const float* p[kFlashQueryTile];
      int64_t j_end[kFlashQueryTile];
      for (int64_t r = 0; r < rows; ++r) {
        q[r] = a.Q + (i0 + r0 + r) * a.ldq + h * dh;
        s[r] = sc + r * kFlashKeyTile;
        p[r] = s[r];
        o[r] = ob + (r0 + r) * dh;
        j_end[r] = std::min(vis[r0 + r], j0 + kFlashKeyTile);
      }
      scores<T>(q, rows, kt + j0, lkp, dh, kFlashKeyTile, a.scale, s);
      bool first[kFlashQueryTile];
      // New running maxima first, then every row's alpha = exp(m - m_new) in one vector pass
      // (the same function lane by lane as math::exp_f32), then the rows' updates.
      alignas(64) float m_new[kFlashQueryTile], alpha[kFlashQueryTile];
      for (int64_t r = 0; r < rows; ++r) {
        const int64_t rr = r0 + r;
        for (int64_t t = j_end[r] - j0; t < kFlashKeyTile; ++t) s[r][t] = -INFINITY;
        const float tile_max = max_of<T>(s[r], kFlashKeyTile);
        m_new[r] = tile_max > m[rr] ? tile_max : m[rr];
        alpha[r] = m[rr] - m_new[r];
      }
      for (int64_t r = rows; r < attention_round_up(rows, T::W); ++r) alpha[r] = 0.0f;
      for (int64_t r = 0; r < rows; r += T::W) T::store(alpha + r, T::exp(T::load(alpha + r)));
      for (int64_t r = 0; r < rows; ++r) {
        const int64_t rr = r0 + r;
        exp_shifted<T>(s[r], kFlashKeyTile, m_new[r]);
        l[rr] = std::fma(l[rr], alpha[r], halving_tree<T, kFlashKeyTile>(s[r]));
        first[r] = m[rr] == -INFINITY;
        // o * alpha; o * 1 == o, and the first tile starts the chain from +0 instead.
        if (!first[r] && alpha[r] != 1.0f) scale_row<T>(o[r], dh, alpha[r]);
        m[rr] = m_new[r];
      }
      // Rows starting their chain in this tile come first in causal order only when r0 moves;
      // run the two groups separately so each row's accumulator starts where the contract says.
      int64_t split = 0;
      while (split < rows && first[split]) ++split;
      if (split > 0) pv<T>(o, false, p, split, vb, dh, dh, j0, j_end);
      if (split < rows)
        pv<T>(o + split, true, p + split, rows - split, vb, dh, dh, j0, j_end + split);
    }
    for (int64_t r = 0; r < nq; ++r) {
      float* out = a.O + (i0 + r) * a.ldo + h * dh;
      if (vis[r] <= 0) {
        for (int64_t d = 0; d < dh; ++d) out[d] = 0.0f;
        continue;
      }
      const float inv = 1.0f / l[r];
      const typename T::V vinv = T::splat(inv);
      int64_t d = 0;
      for (; d + T::W <= dh; d += T::W) T::store(out + d, T::mul(T::load(ob + r * dh + d), vinv));
      for (; d < dh; ++d) out[d] = ob[r * dh + d] * inv;
    }
  }
}

}  // namespace dvr::attention_simd
