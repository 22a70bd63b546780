// Weight packing, scratch size and the im2col GEMM path of conv2d_f32 (see conv2d_f32.h).
#include <algorithm>

#include "kernels/conv/conv2d_f32_gemm.h"
#include "kernels/core/error.h"
#include "kernels/core/zeros.h"
#include "kernels/gemm/gemm_pack_simd.h"

namespace dvr {

namespace {

// Rows of the im2col matrix: output pixel p = (b, oy, ox), column k = (ky*KW + kx)*Cig + c; taps
// outside the input are +0 (read from kZeros, kernels/core/zeros.h).


class Im2colRows final : public GemmF32RowSource {
 public:
  Im2colRows(const Conv2dF32Args& a, int64_t group)
      : a_(a),
        oh_(conv2d_f32_out_h(a)),
        ow_(conv2d_f32_out_w(a)),
        cig_(a.C_in / a.groups),
        c0_(group * cig_) {}

  // Tap by tap: the rows' source pixels for the tap (nullptr where it falls in the padding),
  // then the tap's channel run with the rows innermost, so that the packed block is written in
  // order (the k-major micro-panel layout of gemm_f32_blocked.h).
  void pack(int64_t row0, int rows, int64_t k0, int64_t kc, float* dst) const override {
    constexpr int kMaxRows = 64;
    int64_t iy0[kMaxRows], ix0[kMaxRows], base[kMaxRows];
    const float* src[kMaxRows];
    if (rows > kMaxRows) throw Error("conv2d_f32: im2col pack of more than 64 rows");
    for (int i = 0; i < rows; ++i) {
      const int64_t p = row0 + i;
      const int64_t b = p / (oh_ * ow_);
      const int64_t oy = p / ow_ % oh_;
      const int64_t ox = p % ow_;
      iy0[i] = oy * a_.stride_h - a_.pad_h;
      ix0[i] = ox * a_.stride_w - a_.pad_w;
      base[i] = b * a_.H;
    }
    int64_t tap = k0 / cig_, c = k0 % cig_;
    for (int64_t k = 0; k < kc;) {
      const int64_t run = std::min(cig_ - c, kc - k);
      const int64_t ty = tap / a_.KW, tx = tap % a_.KW;
      // Taps in the padding read zeros (a static block when the run fits in it).
      const bool zeros_fit = run <= kZeroFloats;
      bool any_pad = false;
      for (int i = 0; i < rows; ++i) {
        const int64_t iy = iy0[i] + ty, ix = ix0[i] + tx;
        const bool inside = iy >= 0 && iy < a_.H && ix >= 0 && ix < a_.W;
        any_pad = any_pad || !inside;
        src[i] = inside ? a_.input + ((base[i] + iy) * a_.W + ix) * a_.C_in + c0_ + c
                        : (zeros_fit ? kZeros : nullptr);
      }
      float* d = dst + k * rows;
      if (!any_pad || zeros_fit) {
        int64_t j = 0;
#if defined(DVR_PACK_TRANSPOSE)
        // kPackBlock channels x kPackBlock rows at a time through a register transpose.
        const float* padded[kMaxRows + kPackBlock];
        for (int i = 0; i < rows; ++i) padded[i] = src[i];
        for (int i = rows; i < rows + kPackBlock; ++i) padded[i] = kZeros;
        if (run <= kZeroFloats) {
          for (; j + kPackBlock <= run; j += kPackBlock)
            for (int i0 = 0; i0 < rows; i0 += kPackBlock)
              transpose_block(padded + i0, j, d + j * rows + i0, rows,
                              std::min(kPackBlock, rows - i0));
        }
#endif
        for (float* dj = d + j * rows; j < run; ++j, dj += rows)
          for (int i = 0; i < rows; ++i) dj[i] = src[i][j];
      } else {
        for (int64_t j = 0; j < run; ++j, d += rows)
          for (int i = 0; i < rows; ++i) d[i] = src[i] ? src[i][j] : 0.0f;
      }
      k += run;
      c = 0;
      ++tap;
    }
  }

 private:
  const Conv2dF32Args& a_;
  int64_t oh_, ow_, cig_, c0_;
};

}  // namespace

int64_t conv2d_f32_packed_size(int64_t C_in, int64_t C_out, int64_t KH, int64_t KW,
                               int64_t groups) {
  if (conv2d_f32_is_depthwise(C_in, C_out, groups)) return KH * KW * C_in;
  return groups * gemm_f32_packed_size(KH * KW * (C_in / groups), C_out / groups);
}

void conv2d_f32_pack_weights(const float* w_oihw, int64_t C_in, int64_t C_out, int64_t KH,
                             int64_t KW, int64_t groups, float* out) {
  const int64_t cig = C_in / groups;
  if (conv2d_f32_is_depthwise(C_in, C_out, groups)) {
    for (int64_t t = 0; t < KH * KW; ++t) {
      for (int64_t c = 0; c < C_in; ++c) out[t * C_in + c] = w_oihw[c * KH * KW + t];
    }
    return;
  }
  const int64_t cog = C_out / groups;
  const int64_t kg = KH * KW * cig;
  const int64_t panels = (cog + kGemmNR - 1) / kGemmNR;
  for (int64_t g = 0; g < groups; ++g) {
    float* dst = out + g * gemm_f32_packed_size(kg, cog);
    for (int64_t p = 0; p < panels; ++p) {
      for (int64_t k = 0; k < kg; ++k) {
        const int64_t tap = k / cig, c = k % cig;
        for (int64_t j = 0; j < kGemmNR; ++j) {
          const int64_t n = p * kGemmNR + j;
          dst[(p * kg + k) * kGemmNR + j] =
              n < cog ? w_oihw[((g * cog + n) * cig + c) * KH * KW + tap] : 0.0f;
        }
      }
    }
  }
}

size_t conv2d_f32_scratch_bytes(const Conv2dF32Args& a, int nth) {
  if (conv2d_f32_is_depthwise(a.C_in, a.C_out, a.groups)) return 0;
  const int64_t rows = a.batch * conv2d_f32_out_h(a) * conv2d_f32_out_w(a);
  return gemm_f32_scratch_bytes(rows, a.C_out / a.groups, a.KH * a.KW * (a.C_in / a.groups), nth);
}

void conv2d_f32_im2col_gemm(const Conv2dF32Args& a, ThreadSlice ts, GemmF32BlockedFn blocked) {
  const int64_t cig = a.C_in / a.groups, cog = a.C_out / a.groups;
  const int64_t kg = a.KH * a.KW * cig;
  for (int64_t g = 0; g < a.groups; ++g) {
    const Im2colRows rows(a, g);
    GemmF32BlockedArgs b;
    b.M = a.batch * conv2d_f32_out_h(a) * conv2d_f32_out_w(a);
    b.N = cog;
    b.K = kg;
    b.A = &rows;
    b.W_packed = a.weights + g * gemm_f32_packed_size(kg, cog);
    b.add = a.bias ? a.bias + g * cog : nullptr;
    b.add_ld = 0;
    b.C = a.output + g * cog;
    b.ldc = a.C_out;
    b.act = a.act;
    b.scratch = a.scratch;
    blocked(b, ts);
  }
}

}  // namespace dvr
