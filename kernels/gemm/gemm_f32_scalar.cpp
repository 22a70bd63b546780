#include <cmath>

#include "kernels/gemm/gemm_f32.h"

namespace dvr {

void gemm_f32_pack(const float* W, int64_t ldw, int64_t K, int64_t N, float* out) {
  const int64_t panels = (N + kGemmNR - 1) / kGemmNR;
  for (int64_t p = 0; p < panels; ++p) {
    float* dst = out + p * K * kGemmNR;
    for (int64_t k = 0; k < K; ++k) {
      for (int64_t j = 0; j < kGemmNR; ++j) {
        const int64_t n = p * kGemmNR + j;
        dst[k * kGemmNR + j] = n < N ? W[k * ldw + n] : 0.0f;
      }
    }
  }
}

void gemm_f32_pack_linear(const float* weight_nk, int64_t N, int64_t K, float* out) {
  const int64_t panels = (N + kGemmNR - 1) / kGemmNR;
  for (int64_t p = 0; p < panels; ++p) {
    float* dst = out + p * K * kGemmNR;
    for (int64_t k = 0; k < K; ++k) {
      for (int64_t j = 0; j < kGemmNR; ++j) {
        const int64_t n = p * kGemmNR + j;
        dst[k * kGemmNR + j] = n < N ? weight_nk[n * K + k] : 0.0f;
      }
    }
  }
}

// Reference: one output at a time in the canonical order. Threads split the rows of C.
void gemm_f32_scalar(const GemmF32Args& a, ThreadSlice ts) {
  const Range rows = split_range(a.M, ts);
  for (int64_t m = rows.begin; m < rows.end; ++m) {
    const float* arow = a.A + m * a.lda;
    for (int64_t n = 0; n < a.N; ++n) {
      const float* wcol = a.W_packed + (n / kGemmNR) * a.K * kGemmNR + (n % kGemmNR);
      float acc = 0.0f;
      for (int64_t k = 0; k < a.K; ++k) acc = std::fma(arow[k], wcol[k * kGemmNR], acc);
      if (a.bias) acc = acc + a.bias[n];
      if (a.act == GemmAct::relu) acc = acc > 0.0f ? acc : 0.0f;
      a.C[m * a.ldc + n] = acc;
    }
  }
}

}  // namespace dvr
