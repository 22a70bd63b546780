#pragma once
// The SIMD form of waypoint_pool, bev_waypoint_pool and traj_offset (planning.h), written once
// over a vector-traits type T (kernels/simd: V, M, W, load, store, zero, splat, add, mul, fmadd,
// greater, select and the primitives of math_simd::tanh) and instantiated by planning_avx2.cpp
// and planning_neon.cpp (T lives in an anonymous namespace there, so every instantiation stays
// inside its file). The other planning ops are cheap per-candidate work with the scalar reference
// only.
//
// Lanes run over channels (the pools) or over the flat [V * poses * 3] array (traj_offset).
// The pools take kPoolVecs vectors of channels per pass over the waypoints (4 W accumulators),
// then single vectors, then the last C % W channels with the scalar operations.
//
// Exactness: each lane performs planning.h's canonical arithmetic for its value in the same order
// (the fma chains over waypoints and corners, tanh from kernels/math), so the arithmetic of a lane
// never depends on W or on the block width, and every variant is bit-identical to the scalar
// reference.
#include <cmath>
#include <cstdint>

#include "kernels/math/math_scalar.h"
#include "kernels/math/math_simd.h"
#include "kernels/planning/planning.h"

namespace dvr::planning_simd {

constexpr int kPoolVecs = 4;

// out[c .. c + G W) of one candidate: acc = fma(w[k], s[k, c], acc) over the K waypoints.
template <class T, int G>
inline void waypoint_block(const float* w, const float* s, int64_t K, int64_t C, int64_t c,
                           float* out) {
  using V = typename T::V;
  V acc[G];
  for (int g = 0; g < G; ++g) acc[g] = T::zero();
  for (int64_t k = 0; k < K; ++k) {
    const V wk = T::splat(w[k]);
    for (int g = 0; g < G; ++g) acc[g] = T::fmadd(wk, T::load(s + k * C + c + T::W * g), acc[g]);
  }
  for (int g = 0; g < G; ++g) T::store(out + c + T::W * g, acc[g]);
}

template <class T>
void waypoint_pool(const WaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const int64_t C = a.channels, K = a.waypoints;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * K;
    const float* s = a.samples + i * K * C;
    float* out = a.out + i * C;
    int64_t c = 0;
    for (; c + kPoolVecs * T::W <= C; c += kPoolVecs * T::W)
      waypoint_block<T, kPoolVecs>(w, s, K, C, c, out);
    for (; c + T::W <= C; c += T::W) waypoint_block<T, 1>(w, s, K, C, c, out);
    for (; c < C; ++c) {
      float acc = 0.0f;
      for (int64_t k = 0; k < K; ++k) acc = std::fma(w[k], s[k * C + c], acc);
      out[c] = acc;
    }
  }
}

// out[c .. c + G W) of one candidate: per waypoint k, s = the fma chain over its corners j with
// index >= 0 of weight_j bev[index_j, c]; then acc = fma(w[k], s, acc).
template <class T, int G>
inline void bev_waypoint_block(const float* w, const BevSampleTableEntry* taps, int64_t K,
                               const float* bev, int64_t C, int64_t c, float* out) {
  using V = typename T::V;
  V acc[G];
  for (int g = 0; g < G; ++g) acc[g] = T::zero();
  for (int64_t k = 0; k < K; ++k) {
    V s[G];
    for (int g = 0; g < G; ++g) s[g] = T::zero();
    for (int j = 0; j < 4; ++j) {
      if (taps[k].index[j] < 0) continue;
      const V wj = T::splat(taps[k].weight[j]);
      const float* px = bev + static_cast<int64_t>(taps[k].index[j]) * C + c;
      for (int g = 0; g < G; ++g) s[g] = T::fmadd(wj, T::load(px + T::W * g), s[g]);
    }
    const V wk = T::splat(w[k]);
    for (int g = 0; g < G; ++g) acc[g] = T::fmadd(wk, s[g], acc[g]);
  }
  for (int g = 0; g < G; ++g) T::store(out + c + T::W * g, acc[g]);
}

template <class T>
void bev_waypoint_pool(const BevWaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const int64_t C = a.channels, K = a.waypoints;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * K;
    const BevSampleTableEntry* taps = a.table + i * K;
    float* out = a.out + i * C;
    int64_t c = 0;
    for (; c + kPoolVecs * T::W <= C; c += kPoolVecs * T::W)
      bev_waypoint_block<T, kPoolVecs>(w, taps, K, a.bev, C, c, out);
    for (; c + T::W <= C; c += T::W) bev_waypoint_block<T, 1>(w, taps, K, a.bev, C, c, out);
    for (; c < C; ++c) {
      float acc = 0.0f;
      for (int64_t k = 0; k < K; ++k) {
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

// 3 W values (W poses) per step, the heading lanes (flat index mod 3 == 2) chosen bit for bit by
// three lane masks; a thread's share starts at a multiple of kTrajOffsetGrain, so of 3.
template <class T>
void traj_offset(const TrajOffsetArgs& a, ThreadSlice ts) {
  using V = typename T::V;
  using M = typename T::M;
  constexpr int kStep = 3 * T::W;
  const Range r = split_range(a.values, ts, kTrajOffsetGrain);
  const V pi = T::splat(kPiF);
  M heading[3];
  for (int v = 0; v < 3; ++v) {
    alignas(64) float lane_is_heading[T::W];
    for (int l = 0; l < T::W; ++l) lane_is_heading[l] = (T::W * v + l) % 3 == 2 ? 1.0f : 0.0f;
    heading[v] = T::greater(T::load(lane_is_heading), T::zero());
  }
  int64_t j = r.begin;
  for (; j + kStep <= r.end; j += kStep) {
    for (int v = 0; v < 3; ++v) {
      const V o = T::load(a.offsets + j + T::W * v);
      const V h = T::mul(math_simd::tanh<T>(o), pi);
      const V d = T::select(heading[v], h, o);
      T::store(a.out + j + T::W * v, T::add(T::load(a.vocab + j + T::W * v), d));
    }
  }
  for (; j < r.end; ++j) {
    const float o = j % 3 == 2 ? math::tanh_f32(a.offsets[j]) * kPiF : a.offsets[j];
    a.out[j] = a.vocab[j] + o;
  }
}

}  // namespace dvr::planning_simd
