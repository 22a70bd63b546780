#pragma once
// The SIMD form of broadcast.h, written once over a vector-traits type T and instantiated by
// broadcast_avx2.cpp and broadcast_neon.cpp (T lives in an anonymous namespace there). T is the
// shared float traits of kernels/simd (V, W, load, store, splat, add, mul, div, greater,
// select(mask, t, f) bit for bit) plus one family primitive, pair(u, v) = (u, v, u, v, ...).
//
// Exactness: lane by lane, and in the scalar tails, the operations are those of broadcast.h in its
// order, so the arithmetic of a lane never depends on W and every variant is bit-identical to the
// scalar reference. The clamps stay compare-and-select (not max/min): relu and hsigmoid must send
// NaN and -0 to +0 as the reference does.
#include <algorithm>
#include <cstdint>

#include "kernels/broadcast/broadcast.h"

namespace dvr::broadcast_simd {

template <class T>
inline void add_rows(const AddRowsArgs& a, ThreadSlice ts) {
  using V = typename T::V;
  const Range rows = split_range(a.rows, ts);
  const V zero = T::splat(0.0f);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const float* x = a.x + r * a.n;
    float* y = a.y + r * a.n;
    int64_t j = 0;
    for (; j + T::W <= a.n; j += T::W) {
      V t = T::add(T::load(x + j), T::load(a.e + j));
      if (a.e2) t = T::add(t, T::load(a.e2 + j));
      if (a.relu) t = T::select(T::greater(t, zero), t, zero);
      T::store(y + j, t);
    }
    for (; j < a.n; ++j) {
      float t = x[j] + a.e[j];
      if (a.e2) t = t + a.e2[j];
      if (a.relu) t = t > 0.0f ? t : 0.0f;
      y[j] = t;
    }
  }
}

template <class T>
inline void channel_gate(const ChannelGateArgs& a, ThreadSlice ts) {
  using V = typename T::V;
  const Range px = split_range(a.batch * a.pixels, ts);
  const V zero = T::splat(0.0f), three = T::splat(3.0f), six = T::splat(6.0f);
  alignas(64) float h[kGateChannelChunk];
  for (int64_t p0 = px.begin; p0 < px.end;) {
    const int64_t b = p0 / a.pixels;
    const int64_t p1 = std::min(px.end, (b + 1) * a.pixels);
    for (int64_t c0 = 0; c0 < a.C; c0 += kGateChannelChunk) {
      const int64_t n = std::min(kGateChannelChunk, a.C - c0), nv = n / T::W * T::W;
      const float* g = a.gate + b * a.C + c0;
      for (int64_t c = 0; c < nv; c += T::W) {
        V t = T::add(T::load(g + c), three);
        t = T::select(T::greater(t, zero), t, zero);
        t = T::select(T::greater(six, t), t, six);
        T::store(h + c, T::div(t, six));
      }
      for (int64_t c = nv; c < n; ++c) {
        float t = g[c] + 3.0f;
        t = t > 0.0f ? t : 0.0f;
        t = t < 6.0f ? t : 6.0f;
        h[c] = t / 6.0f;
      }
      for (int64_t p = p0; p < p1; ++p) {
        const float* x = a.x + p * a.C + c0;
        const float* r = a.residual ? a.residual + p * a.C + c0 : nullptr;
        float* y = a.y + p * a.C + c0;
        for (int64_t c = 0; c < nv; c += T::W) {
          V v = T::mul(T::load(x + c), T::load(h + c));
          if (r) v = T::add(v, T::load(r + c));
          T::store(y + c, v);
        }
        for (int64_t c = nv; c < n; ++c) {
          float v = x[c] * h[c];
          if (r) v = v + r[c];
          y[c] = v;
        }
      }
    }
    p0 = p1;
  }
}

template <class T>
inline void sampling_locations(const SamplingLocationsArgs& a, ThreadSlice ts) {
  using V = typename T::V;
  const Range rows = split_range(a.rows, ts);
  for (int64_t q = rows.begin; q < rows.end; ++q) {
    const float* off = a.offsets + q * a.n;
    float* y = a.y + q * a.n;
    const V ref = a.ref ? T::pair(a.ref[2 * q], a.ref[2 * q + 1]) : T::splat(0.0f);
    int64_t j = 0;  // W is even, so every vector starts at a u
    for (; j + T::W <= a.n; j += T::W) {
      const V d = T::div(T::load(off + j), T::load(a.norm + j));
      T::store(y + j, a.ref ? T::add(ref, d) : d);
    }
    for (; j < a.n; ++j) {
      const float d = off[j] / a.norm[j];
      y[j] = a.ref ? a.ref[2 * q + (j & 1)] + d : d;
    }
  }
}

}  // namespace dvr::broadcast_simd
