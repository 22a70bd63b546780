#pragma once
// 2-D convolution over NHWC (channel-last) fp32 tensors with a fused bias + activation epilogue:
//
//   out[b, oy, ox, g*Cog + j] = act( sum_{ky, kx, c} x(b, oy*sh - ph + ky, ox*sw - pw + kx, g*Cig +
//   c)
//                                                    * w_g[(ky*KW + kx)*Cig + c, j]  +  bias[g*Cog
//                                                    + j] )
//
// with Cig = C_in / groups, Cog = C_out / groups, OH = (H + 2 ph - KH) / sh + 1 (same for OW), and
// x(...) = +0 for taps outside the input (zero padding).
//
// Canonical order (exact profile): the GEMM's (gemm_f32.h) over the im2col reduction index
// k = (ky*KW + kx)*Cig + c: acc = +0; for k ascending: acc = fma(x_k, w_k, acc), padding taps
// included (their +0 enters the chain like any other value); then + bias[n]; then act.
//
// Layouts:
//   input   [batch][H][W][C_in], output [batch][OH][OW][C_out] (row strides are the channel
//   counts). weights, general case: for each group g in turn, the K_g x Cog matrix w_g (K_g =
//   KH*KW*Cig, rows
//           in (ky, kx, c) order, c fastest) packed with gemm_f32_pack (column panels of 16,
//           k-major), gemm_f32_packed_size(K_g, Cog) floats per group.
//   weights, depthwise (groups == C_in == C_out): [KH][KW][C], w[(ky*KW + kx)*C + c]; the chain
//           per channel runs over the KH*KW taps in (ky, kx) order.
//   conv2d_f32_pack_weights writes either form from a PyTorch weight [C_out][Cig][KH][KW].
//
// Threads: the general case splits each group's GEMM like gemm_f32 (rows = output pixels);
// depthwise splits the output pixels.
#include <cstddef>
#include <cstdint>

#include "kernels/core/slice.h"
#include "kernels/gemm/gemm_f32.h"

namespace dvr {

struct Conv2dF32Args {
  int64_t batch = 1, H = 0, W = 0, C_in = 0;
  int64_t C_out = 0, KH = 1, KW = 1;
  int64_t stride_h = 1, stride_w = 1, pad_h = 0, pad_w = 0;
  int64_t groups = 1;
  const float* input = nullptr;
  const float* weights = nullptr;  // conv2d_f32_pack_weights layout
  const float* bias = nullptr;     // C_out values or nullptr
  float* output = nullptr;
  GemmAct act = GemmAct::none;
  float* scratch = nullptr;  // conv2d_f32_scratch_bytes(args, nth) bytes, or nullptr (slower)
};

using Conv2dF32Fn = void (*)(const Conv2dF32Args& args, ThreadSlice ts);

inline int64_t conv2d_f32_out_h(const Conv2dF32Args& a) {
  return (a.H + 2 * a.pad_h - a.KH) / a.stride_h + 1;
}
inline int64_t conv2d_f32_out_w(const Conv2dF32Args& a) {
  return (a.W + 2 * a.pad_w - a.KW) / a.stride_w + 1;
}
inline bool conv2d_f32_is_depthwise(int64_t C_in, int64_t C_out, int64_t groups) {
  return groups > 1 && groups == C_in && groups == C_out;
}

// Floats of packed weights.
int64_t conv2d_f32_packed_size(int64_t C_in, int64_t C_out, int64_t KH, int64_t KW, int64_t groups);
// Packs a PyTorch weight [C_out][C_in / groups][KH][KW] into `out`.
void conv2d_f32_pack_weights(const float* w_oihw, int64_t C_in, int64_t C_out, int64_t KH,
                             int64_t KW, int64_t groups, float* out);
// Scratch for nth threads (0 for depthwise).
size_t conv2d_f32_scratch_bytes(const Conv2dF32Args& args, int nth);

void conv2d_f32_scalar(const Conv2dF32Args& args, ThreadSlice ts);
void conv2d_f32_avx2(const Conv2dF32Args& args, ThreadSlice ts);
void conv2d_f32_avx512(const Conv2dF32Args& args, ThreadSlice ts);
void conv2d_f32_neon(const Conv2dF32Args& args, ThreadSlice ts);

}  // namespace dvr
