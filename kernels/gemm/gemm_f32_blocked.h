#pragma once
// The blocked fp32 GEMM drivers behind gemm_f32, open to ops whose A operand is not stored as a
// matrix (convolution's im2col rows, patch embedding's patches) and whose epilogue adds a matrix
// rather than a bias row:
//
//   C[m, n] = act( sum_k A[m, k] * W[k, n]  +  add[m * add_ld + n] )
//
// with the canonical order of gemm_f32.h (acc = +0, fma over k in order, then the addend, then
// act). A bias is the addend with add_ld = 0; add = nullptr adds nothing. A row source writes A in
// the packed micro-panel form directly, so gathering the rows costs one pass over each A block.
#include <cstdint>

#include "kernels/core/slice.h"
#include "kernels/gemm/gemm_f32.h"

namespace dvr {

class GemmF32RowSource {
 public:
  virtual ~GemmF32RowSource() = default;
  // Writes A[row0 + i, k0 + k] for i < rows, k < kc to dst[k * rows + i].
  virtual void pack(int64_t row0, int rows, int64_t k0, int64_t kc, float* dst) const = 0;
  // A stored row-major in memory (row i at result + i * *lda), or nullptr when rows must be
  // gathered through pack.
  virtual const float* in_place(int64_t* lda) const {
    (void)lda;
    return nullptr;
  }
};

struct GemmF32BlockedArgs {
  int64_t M = 0, N = 0, K = 0;
  const GemmF32RowSource* A = nullptr;
  const float* W_packed = nullptr;  // gemm_f32 packing
  const float* add = nullptr;
  int64_t add_ld = 0;
  float* C = nullptr;
  int64_t ldc = 0;
  GemmAct act = GemmAct::none;
  float* scratch = nullptr;  // as GemmF32Args::scratch (gemm_f32_scratch_bytes(M, N, K, nth))
};

// Each computes the share of C that `ts` owns (the split of gemm_f32.h).
void gemm_f32_blocked_avx2(const GemmF32BlockedArgs& args, ThreadSlice ts);
void gemm_f32_blocked_avx512(const GemmF32BlockedArgs& args, ThreadSlice ts);
void gemm_f32_blocked_neon(const GemmF32BlockedArgs& args, ThreadSlice ts);

}  // namespace dvr
