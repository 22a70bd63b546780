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
// then out = acc + bias[n] (when a bias is given), then act(out) with relu(x) = x > 0 ? x : +0 (NaN
// and -0 give +0). SIMD lanes run over n, so blocking over M, N or K never changes a result: a
// K block continues the chain from the partial sums it left in C.
//
// Blocking (SIMD variants): each thread packs blocks of at most kGemmMc rows x kGemmKc columns of A
// into its share of the scratch (k-major micro-panels of the register tile's height) and runs the
// register tiles over the packed block and at most kGemmNcPanels weight panels at a time. Threads
// split the output statically: over column panels when M <= N (every thread reads only its share
// of W), otherwise over rows.
#include <algorithm>
#include <cstddef>
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int64_t kGemmNR = 16;
constexpr int64_t kGemmMc = 224;  // most rows of A packed at once per thread
constexpr int64_t kGemmKc = 512;  // most columns of A (reduction steps) packed at once
constexpr int64_t kGemmNcPanels = 128;  // most weight panels one pass over a block of A covers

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
  // gemm_f32_scratch_bytes(M, N, K, nth) bytes, 64-byte aligned; thread ith uses its own share. May
  // be nullptr: the SIMD variants then pack one register tile of A at a time on the stack, which
  // gives the same bytes but re-streams W for every row tile (slow for large M).
  float* scratch = nullptr;
};

using GemmF32Fn = void (*)(const GemmF32Args& args, ThreadSlice ts);

// Number of floats in the packed form of a K x N weight.
inline int64_t gemm_f32_packed_size(int64_t K, int64_t N) {
  return K * ((N + kGemmNR - 1) / kGemmNR) * kGemmNR;
}

// Floats of scratch one thread uses for an M x K operand A.
inline int64_t gemm_f32_scratch_floats_per_thread(int64_t M, int64_t K) {
  const int64_t rows = std::min(M, kGemmMc);
  const int64_t cols = std::min(std::max<int64_t>(K, 1), kGemmKc);
  return (std::max<int64_t>(rows, 0) * cols + 15) / 16 * 16;
}

// Scratch bytes for nth threads (the scalar reference needs none but accepts it).
inline size_t gemm_f32_scratch_bytes(int64_t M, int64_t N, int64_t K, int nth) {
  (void)N;
  return static_cast<size_t>(gemm_f32_scratch_floats_per_thread(M, K) * nth) * sizeof(float);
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
