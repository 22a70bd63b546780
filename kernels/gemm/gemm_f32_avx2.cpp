// fp32 GEMM, AVX2 + FMA: C = act(A * W + bias) in the canonical order of gemm_f32.h, on the shared
// blocking loops and lane-masked register tile of gemm_simd.h.
//
// Register tile: 6 rows x 16 columns (one weight panel) = 12 ymm accumulators; per reduction step
// two weight loads, six broadcasts of A and twelve FMAs. The leftover rows of a block use shorter
// tiles that span more panels (1 x 64, 2 x 32, 3 x 32, 4 x 16, 5 x 16) so that at least six
// independent FMA chains hide the FMA latency. A is packed per thread into k-major micro-panels,
// except a matrix whose rows are at most kGemmDirectMaxLda floats apart, which the tiles read in
// place; blocks of 222 x 256 keep the A block in L2 and one 16 KiB weight micro-panel in L1 across
// all row tiles of the block.
#include "kernels/gemm/gemm_simd.h"

namespace dvr {

namespace {

struct Avx2Gemm : gemm_simd::Avx2Lanes {
  static constexpr int kMR = 6;
  static constexpr int kPanels = 1;
  static constexpr int kMaxPanels = 4;
  static constexpr bool kPrefetchC = false;
  static constexpr bool kDirectA = true;
  static constexpr bool kUnrollK = true;
  static constexpr int64_t kMc = 222;
  static constexpr int64_t kKc = 256;
  static constexpr int tail_panels(int r) { return r == 1 ? 4 : r <= 3 ? 2 : 1; }

  template <int R, int P>
  static void tile(const gemm_simd::GemmTileArgs& t) {
    gemm_simd::masked_tile<Avx2Gemm, R, P>(t);
  }
};

}  // namespace

void gemm_f32_blocked_avx2(const GemmF32BlockedArgs& args, ThreadSlice ts) {
  gemm_simd::gemm_f32_blocked_driver<Avx2Gemm>(args, ts);
}

void gemm_f32_avx2(const GemmF32Args& args, ThreadSlice ts) {
  gemm_simd::gemm_f32_matrix_driver<Avx2Gemm>(args, ts);
}

}  // namespace dvr
