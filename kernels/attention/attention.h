#pragma once
// Scaled dot-product attention over already projected heads.
//
//   o[i, h] = sum_j p[i, h, j] v[j, h]
//   p[i, h, .] = softmax_j( scale <q[i, h], k[j, h]> + mask[i, j] )
//
// Two ops:
//   mha              short key sequences (agents: 32 queries x 32 keys; planning head: 8192
//                    trajectory queries x 32 agent keys, 8 heads of 32). Full softmax per
//                    query row, optional additive mask.
//   flash_attention  long sequences (LLM prefill: ~1100 tokens, 32 heads of 128, causal; CLIP:
//                    577 tokens, 16 heads of 64, not causal). Online softmax over key tiles of
//                    kFlashKeyTile keys; the score matrix is never materialised.
//
// Layouts (floats, row-major): Q [Lq][ldq], K [Lk][ldk], V [Lk][ldv], O [Lq][ldo]; head h of a row
// occupies columns [h dh, (h + 1) dh). For flash_attention, K and V may have fewer heads
// (kv_heads, grouped-query attention): query head h reads kv head h / (heads / kv_heads). The mha
// mask is [Lq][ldmask], shared by all heads (-inf = masked).
//
// Canonical order (identical in every variant and thread count):
//   dot(i, j)  acc = +0; for d = 0 .. dh-1: acc = fma(q[i, d], k[j, d], acc); s = acc * scale
//              (mha, with a mask: s = s + mask[i, j]).
//   mha        m = max_j s_j (order-free); p_j = exp(s_j - m) (kernels/math); l = S(p), the
//              32-lane canonical sum of kernels/norm/norm.h (p_j into lane j mod 32, halving tree
//              16, 8, 4, 2, 1); o[d]: acc = +0; for j = 0 .. Lk-1: acc = fma(p_j, v[j, d], acc);
//              o[d] = acc * (1 / l). A row whose maximum is -inf (fully masked) gives +0.
//   flash      key j is visible to query i when j < Lk and, if causal, j <= i + (Lk - Lq) (the
//              queries are the last Lq positions). State per query: m = -inf, l = +0, o[.] = +0.
//              Key tiles t = 0, 1, ... cover keys [64 t, 64 t + 64); every tile holding at least
//              one visible key is processed in increasing t:
//                s_j = dot(i, j) for visible j, -inf in the other slots of the tile
//                m' = max(m, max_j s_j); alpha = exp(m - m')   (exp(-inf) = 0 on the first tile)
//                p_j = exp(s_j - m')                           (0 in invisible slots)
//                l = fma(l, alpha, T(p)), T = halving tree over the 64 slots (32, 16, 8, 4, 2, 1)
//                o[d] = o[d] * alpha; then for visible j in increasing order:
//                  o[d] = fma(p_j, v[j, d], o[d])
//                m = m'
//              finally o[d] = o[d] * (1 / l); a query with no visible key gives +0.
// The tile size is part of the contract (it decides where the running maximum is refreshed); the
// query tiling is not (each query row's arithmetic depends only on the key tiles).
//
// SIMD layout: scores are computed with lanes over keys (each lane one sequential FMA chain over
// d, from a transposed copy of the key tile), p V with lanes over d (sequential over keys), so no
// horizontal reduction is needed except the order-free maximum and the fixed trees above.
//
// Threads: mha splits the query rows; flash_attention splits (head, tile of kFlashQueryTile
// queries) units, head-major. Scratch is required: <op>_scratch_bytes(..., nth) bytes, 64-byte
// aligned; thread ith uses the ith share.
//
// Bit-exactness across architectures holds for finite inputs (and -inf mask entries).
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int64_t kFlashKeyTile = 64;    // contract
constexpr int64_t kFlashQueryTile = 32;  // work unit only
constexpr int64_t kMhaRowBlock = 4;      // rows whose scores one call keeps at a time

// The usual scale 1 / sqrt(dh), as an IEEE sqrt followed by an IEEE division.
inline float attention_scale(int64_t head_dim) {
  return 1.0f / std::sqrt(static_cast<float>(head_dim));
}

struct MhaArgs {
  int64_t Lq = 0, Lk = 0, heads = 0, head_dim = 0;
  const float* Q = nullptr;
  int64_t ldq = 0;
  const float* K = nullptr;
  int64_t ldk = 0;
  const float* V = nullptr;
  int64_t ldv = 0;
  const float* mask = nullptr;  // [Lq][ldmask] or nullptr
  int64_t ldmask = 0;
  float scale = 1.0f;
  float* O = nullptr;
  int64_t ldo = 0;
  float* scratch = nullptr;  // mha_scratch_bytes(Lk, heads, head_dim, nth)
};

struct FlashAttentionArgs {
  int64_t Lq = 0, Lk = 0, heads = 0, kv_heads = 0, head_dim = 0;  // kv_heads 0 = heads
  bool causal = true;
  const float* Q = nullptr;
  int64_t ldq = 0;
  const float* K = nullptr;
  int64_t ldk = 0;
  const float* V = nullptr;
  int64_t ldv = 0;
  float scale = 1.0f;
  float* O = nullptr;
  int64_t ldo = 0;
  float* scratch = nullptr;  // flash_attention_scratch_bytes(Lk, head_dim, nth)
};

using MhaFn = void (*)(const MhaArgs& args, ThreadSlice ts);
using FlashAttentionFn = void (*)(const FlashAttentionArgs& args, ThreadSlice ts);

inline int64_t attention_round_up(int64_t v, int64_t m) { return (v + m - 1) / m * m; }

// One thread's share: K transposed for every head [heads][dh][Lk rounded up to 32], then the
// scores of kMhaRowBlock rows [kMhaRowBlock][Lk rounded up to 32].
inline int64_t mha_scratch_floats_per_thread(int64_t Lk, int64_t heads, int64_t head_dim) {
  const int64_t lk = attention_round_up(Lk, 32);
  return attention_round_up(heads * head_dim * lk + kMhaRowBlock * lk, 16);
}

inline size_t mha_scratch_bytes(int64_t Lk, int64_t heads, int64_t head_dim, int nth) {
  return static_cast<size_t>(mha_scratch_floats_per_thread(Lk, heads, head_dim) * nth) *
         sizeof(float);
}

// One thread's share: the keys of one kv head transposed [dh][Lk rounded up to 64] and its values
// copied contiguously [Lk rounded up][dh] (both kept while a thread works through the query tiles
// of that head), scores [32][64] and o [32][dh].
inline int64_t flash_attention_scratch_floats_per_thread(int64_t Lk, int64_t head_dim) {
  const int64_t lk = attention_round_up(Lk > 0 ? Lk : 1, kFlashKeyTile);
  return attention_round_up(
      2 * head_dim * lk + kFlashQueryTile * kFlashKeyTile + kFlashQueryTile * head_dim, 16);
}

inline size_t flash_attention_scratch_bytes(int64_t Lk, int64_t head_dim, int nth) {
  return static_cast<size_t>(flash_attention_scratch_floats_per_thread(Lk, head_dim) * nth) *
         sizeof(float);
}

void mha_scalar(const MhaArgs& args, ThreadSlice ts);
void mha_avx2(const MhaArgs& args, ThreadSlice ts);
void mha_avx512(const MhaArgs& args, ThreadSlice ts);
void mha_neon(const MhaArgs& args, ThreadSlice ts);

void flash_attention_scalar(const FlashAttentionArgs& args, ThreadSlice ts);
void flash_attention_avx2(const FlashAttentionArgs& args, ThreadSlice ts);
void flash_attention_avx512(const FlashAttentionArgs& args, ThreadSlice ts);
void flash_attention_neon(const FlashAttentionArgs& args, ThreadSlice ts);

}  // namespace dvr
