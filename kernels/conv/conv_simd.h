#pragma once
// The SIMD form of conv2d_f32.h, written once over the lane traits of kernels/gemm/gemm_simd.h
// (gemm_simd::Avx2Lanes, Avx512Lanes, NeonLanes) and instantiated by conv2d_f32_avx2.cpp,
// conv2d_f32_avx512.cpp and conv2d_f32_neon.cpp, each with its own ISA flags (the traits live in
// anonymous namespaces, so every instantiation stays inside its file):
//   - depthwise (groups == C_in == C_out): SIMD lanes run over channels; every lane keeps the
//     reference chain acc = fma(x, w, acc) over the taps in (ky, kx) order, with +0 for taps
//     outside the input, then + bias, then act;
//   - every other convolution: one blocked GEMM per group over im2col rows
//     (conv2d_f32_im2col_gemm, on the level's gemm_f32_blocked_<level>), in the order of
//     gemm_f32.h, which is the reference's.
// The arithmetic of a lane never depends on W (the lane count), so every variant is bit-identical
// to the scalar reference.
//
// T provides: V, W, zero(), load / store (W lanes), load_cols(p, n) / store_cols(p, v, n) of the
// first n (>= 1) lanes (lanes past n read as 0), fmadd(x, w, acc) = x * w + acc rounded once,
// add(x, y), relu(x) = x > 0 ? x : +0 per lane.
#include <algorithm>

#include "kernels/conv/conv2d_f32.h"
#include "kernels/conv/conv2d_f32_gemm.h"

namespace dvr::conv_simd {

template <class T>
void depthwise(const Conv2dF32Args& a, ThreadSlice ts) {
  using V = typename T::V;
  constexpr int64_t kW = T::W;            // channels per vector
  constexpr int kVecs = 4;                // independent chains per step
  constexpr int64_t kBlock = kVecs * kW;  // channels per step
  const int64_t oh = conv2d_f32_out_h(a), ow = conv2d_f32_out_w(a), C = a.C_in;
  const Range pixels = split_range(a.batch * oh * ow, ts);
  for (int64_t p = pixels.begin; p < pixels.end; ++p) {
    const int64_t b = p / (oh * ow), oy = p / ow % oh, ox = p % ow;
    const int64_t iy0 = oy * a.stride_h - a.pad_h, ix0 = ox * a.stride_w - a.pad_w;
    float* out = a.output + p * C;
    int64_t c0 = 0;
    // Whole blocks of kVecs vectors: no lane masks, accumulators stay in registers.
    for (; c0 + kBlock <= C; c0 += kBlock) {
      V acc[kVecs];
#pragma GCC unroll 4
      for (int v = 0; v < kVecs; ++v) acc[v] = T::zero();
      for (int64_t ky = 0; ky < a.KH; ++ky) {
        for (int64_t kx = 0; kx < a.KW; ++kx) {
          const int64_t iy = iy0 + ky, ix = ix0 + kx;
          const float* w = a.weights + (ky * a.KW + kx) * C + c0;
          if (iy >= 0 && iy < a.H && ix >= 0 && ix < a.W) {
            const float* x = a.input + ((b * a.H + iy) * a.W + ix) * C + c0;
#pragma GCC unroll 4
            for (int v = 0; v < kVecs; ++v) {
              acc[v] = T::fmadd(T::load(x + v * kW), T::load(w + v * kW), acc[v]);
            }
          } else {
#pragma GCC unroll 4
            for (int v = 0; v < kVecs; ++v) {
              acc[v] = T::fmadd(T::zero(), T::load(w + v * kW), acc[v]);
            }
          }
        }
      }
#pragma GCC unroll 4
      for (int v = 0; v < kVecs; ++v) {
        V y = acc[v];
        if (a.bias) y = T::add(y, T::load(a.bias + c0 + v * kW));
        if (a.act == GemmAct::relu) y = T::relu(y);
        T::store(out + c0 + v * kW, y);
      }
    }
    // The last channels, one (possibly partial) vector at a time.
    for (; c0 < C; c0 += kW) {
      const int64_t n = std::min<int64_t>(kW, C - c0);
      V acc = T::zero();
      for (int64_t ky = 0; ky < a.KH; ++ky) {
        for (int64_t kx = 0; kx < a.KW; ++kx) {
          const int64_t iy = iy0 + ky, ix = ix0 + kx;
          const bool inside = iy >= 0 && iy < a.H && ix >= 0 && ix < a.W;
          const V x =
              inside ? T::load_cols(a.input + ((b * a.H + iy) * a.W + ix) * C + c0, n) : T::zero();
          acc = T::fmadd(x, T::load_cols(a.weights + (ky * a.KW + kx) * C + c0, n), acc);
        }
      }
      if (a.bias) acc = T::add(acc, T::load_cols(a.bias + c0, n));
      if (a.act == GemmAct::relu) acc = T::relu(acc);
      T::store_cols(out + c0, acc, n);
    }
  }
}

// conv2d_f32_<level>: `blocked` is the level's gemm_f32_blocked_<level>.
template <class T>
void conv2d_f32(const Conv2dF32Args& args, ThreadSlice ts, GemmF32BlockedFn blocked) {
  if (conv2d_f32_is_depthwise(args.C_in, args.C_out, args.groups)) {
    depthwise<T>(args, ts);
  } else {
    conv2d_f32_im2col_gemm(args, ts, blocked);
  }
}

}  // namespace dvr::conv_simd
