#pragma once
// Depthwise convolution (groups == C_in == C_out) written once over a vector type, instantiated
// by each ISA file with its own type from an anonymous namespace. SIMD lanes run over channels;
// every lane keeps the reference chain acc = fma(x, w, acc) over the taps in (ky, kx) order, with
// +0 for taps outside the input, then + bias, then act.
//
// A vector type V provides: kLanes; T (the register type); zero(); load(p, n) / store(p, v, n) of
// the first n (>= 1) lanes (lanes past n read as 0); fma(x, w, acc) = x * w + acc rounded once;
// add(x, y); relu(x) = x > 0 ? x : +0 per lane.
#include <algorithm>

#include "kernels/conv/conv2d_f32.h"

namespace dvr {

template <class V>
void conv2d_f32_depthwise(const Conv2dF32Args& a, ThreadSlice ts) {
  using T = typename V::T;
  constexpr int kVecs = 4;                       // independent chains per step
  constexpr int64_t kBlock = kVecs * V::kLanes;  // channels per step
  const int64_t oh = conv2d_f32_out_h(a), ow = conv2d_f32_out_w(a), C = a.C_in;
  const Range pixels = split_range(a.batch * oh * ow, ts);
  for (int64_t p = pixels.begin; p < pixels.end; ++p) {
    const int64_t b = p / (oh * ow), oy = p / ow % oh, ox = p % ow;
    const int64_t iy0 = oy * a.stride_h - a.pad_h, ix0 = ox * a.stride_w - a.pad_w;
    float* out = a.output + p * C;
    int64_t c0 = 0;
    // Whole blocks of kVecs vectors: no lane masks, accumulators stay in registers.
    for (; c0 + kBlock <= C; c0 += kBlock) {
      T acc[kVecs];
#pragma GCC unroll 4
      for (int v = 0; v < kVecs; ++v) acc[v] = V::zero();
      for (int64_t ky = 0; ky < a.KH; ++ky) {
        for (int64_t kx = 0; kx < a.KW; ++kx) {
          const int64_t iy = iy0 + ky, ix = ix0 + kx;
          const float* w = a.weights + (ky * a.KW + kx) * C + c0;
          if (iy >= 0 && iy < a.H && ix >= 0 && ix < a.W) {
            const float* x = a.input + ((b * a.H + iy) * a.W + ix) * C + c0;
#pragma GCC unroll 4
            for (int v = 0; v < kVecs; ++v) {
              acc[v] = V::fma(V::load(x + v * V::kLanes, V::kLanes),
                              V::load(w + v * V::kLanes, V::kLanes), acc[v]);
            }
          } else {
#pragma GCC unroll 4
            for (int v = 0; v < kVecs; ++v) {
              acc[v] = V::fma(V::zero(), V::load(w + v * V::kLanes, V::kLanes), acc[v]);
            }
          }
        }
      }
#pragma GCC unroll 4
      for (int v = 0; v < kVecs; ++v) {
        T y = acc[v];
        if (a.bias) y = V::add(y, V::load(a.bias + c0 + v * V::kLanes, V::kLanes));
        if (a.act == GemmAct::relu) y = V::relu(y);
        V::store(out + c0 + v * V::kLanes, y, V::kLanes);
      }
    }
    // The last channels, one (possibly partial) vector at a time.
    for (; c0 < C; c0 += V::kLanes) {
      const int64_t n = std::min<int64_t>(V::kLanes, C - c0);
      T acc = V::zero();
      for (int64_t ky = 0; ky < a.KH; ++ky) {
        for (int64_t kx = 0; kx < a.KW; ++kx) {
          const int64_t iy = iy0 + ky, ix = ix0 + kx;
          const bool inside = iy >= 0 && iy < a.H && ix >= 0 && ix < a.W;
          const T x =
              inside ? V::load(a.input + ((b * a.H + iy) * a.W + ix) * C + c0, n) : V::zero();
          acc = V::fma(x, V::load(a.weights + (ky * a.KW + kx) * C + c0, n), acc);
        }
      }
      if (a.bias) acc = V::add(acc, V::load(a.bias + c0, n));
      if (a.act == GemmAct::relu) acc = V::relu(acc);
      V::store(out + c0, acc, n);
    }
  }
}

}  // namespace dvr
