// Reference convolution: one output at a time in the canonical order of conv2d_f32.h. Threads
// split the output pixels.
#include <cmath>

#include "kernels/conv/conv2d_f32.h"

namespace dvr {

void conv2d_f32_scalar(const Conv2dF32Args& a, ThreadSlice ts) {
  const int64_t oh = conv2d_f32_out_h(a), ow = conv2d_f32_out_w(a);
  const int64_t cig = a.C_in / a.groups, cog = a.C_out / a.groups;
  const int64_t kg = a.KH * a.KW * cig;
  const bool depthwise = conv2d_f32_is_depthwise(a.C_in, a.C_out, a.groups);
  const Range pixels = split_range(a.batch * oh * ow, ts);
  for (int64_t p = pixels.begin; p < pixels.end; ++p) {
    const int64_t b = p / (oh * ow), oy = p / ow % oh, ox = p % ow;
    for (int64_t n = 0; n < a.C_out; ++n) {
      const int64_t g = n / cog, j = n % cog;
      const float* wg = a.weights + g * gemm_f32_packed_size(kg, cog);
      float acc = 0.0f;
      for (int64_t ky = 0; ky < a.KH; ++ky) {
        for (int64_t kx = 0; kx < a.KW; ++kx) {
          const int64_t iy = oy * a.stride_h - a.pad_h + ky, ix = ox * a.stride_w - a.pad_w + kx;
          const bool inside = iy >= 0 && iy < a.H && ix >= 0 && ix < a.W;
          const float* px =
              inside ? a.input + ((b * a.H + iy) * a.W + ix) * a.C_in + g * cig : nullptr;
          for (int64_t c = 0; c < cig; ++c) {
            const float x = inside ? px[c] : 0.0f;
            const int64_t k = (ky * a.KW + kx) * cig + c;
            const float w = depthwise ? a.weights[k * a.C_in + n]
                                      : wg[(j / kGemmNR * kg + k) * kGemmNR + j % kGemmNR];
            acc = std::fma(x, w, acc);
          }
        }
      }
      if (a.bias) acc = acc + a.bias[n];
      if (a.act == GemmAct::relu) acc = acc > 0.0f ? acc : 0.0f;
      a.output[p * a.C_out + n] = acc;
    }
  }
}

}  // namespace dvr
