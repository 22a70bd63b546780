#pragma once
// fp32 GEMM with a pre-packed weight operand and a fused bias + activation epilogue.
//
//   C[m, n] = act( sum_k A[m, k] * W[k, n]  +  bias[n] )
//
// Layouts: A is row-major M x K with row stride lda; C is row-major M x N with row stride ldc;
// W (K x N, i.e. the transpose of a PyTorch Linear weight) is stored packed in column panels of
// kGemmNR = 16: panel p holds columns [16p, 16p + 16) as K consecutive groups of 16 floats
// (k-major inside the panel), columns beyond N zero-filled. The exporter writes this layout, so the
// packed size is K * round_up(N, 16) floats.
//
// Canonical order (exact profile): acc = +0.0f; for k = 0 .. K-1: acc = fma(A[m,k], W[k,n], acc);
// then out = acc + bias[n] (when a bias is given), then act(out). SIMD lanes run over n, so blocking
// over M, N or K never changes a result.
#include <cstddef>
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int64_t kGemmNR = 16;

enum class GemmAct : uint8_t { none, relu };

struct GemmF32Args {
  int64_t M = 0, N = 0, K = 0;
  const float* A = nullptr;
  int64_t lda = 0;
  const float* W_packed = nullptr;
  const float* bias = nullptr;  // N values or nullptr
  float* C = nullptr;
  int64_t ldc = 0;
  GemmAct act = GemmAct::none;
};

using GemmF32Fn = void (*)(const GemmF32Args& args, ThreadSlice ts);

// Number of floats in the packed form of a K x N weight.
inline int64_t gemm_f32_packed_size(int64_t K, int64_t N) {
  return K * ((N + kGemmNR - 1) / kGemmNR) * kGemmNR;
}

// Packs a row-major K x N matrix (row stride ldw) into `out` (gemm_f32_packed_size floats).
void gemm_f32_pack(const float* W, int64_t ldw, int64_t K, int64_t N, float* out);
// Packs a PyTorch Linear weight (row-major N x K, out_features x in_features).
void gemm_f32_pack_linear(const float* weight_nk, int64_t N, int64_t K, float* out);

// Variants. Threads split the M x N output into tiles; each tile belongs to one thread.
void gemm_f32_scalar(const GemmF32Args& args, ThreadSlice ts);
void gemm_f32_avx2(const GemmF32Args& args, ThreadSlice ts);
void gemm_f32_avx512(const GemmF32Args& args, ThreadSlice ts);
void gemm_f32_neon(const GemmF32Args& args, ThreadSlice ts);

}  // namespace dvr
