// fp32 GEMM, AVX-512: C = act(A * W + bias) in the canonical order of gemm_f32.h, on the shared
// blocking loops and lane-masked register tile of gemm_simd.h.
//
// Register tile: 14 rows x 32 columns (two weight panels) = 28 zmm accumulators; per reduction
// step two weight loads, fourteen broadcasts of A and 28 FMAs. Leftover rows of a block use 1..3 x
// 64 and 4..13 x 32 tiles, at least four independent chains per step. Packed A blocks are 224 x
// 512 (448 KiB, in L2) and a weight micro-panel pair of a block 64 KiB: measured against 128, 192,
// 256 and 384 reduction steps, 512 was fastest at large K (half the C reloads of 256) and within
// noise elsewhere.
#include "kernels/gemm/gemm_simd.h"

namespace dvr {

namespace {

struct Avx512Gemm : gemm_simd::Avx512Lanes {
  static constexpr int kMR = 14;
  static constexpr int kPanels = 2;
  static constexpr int kMaxPanels = 4;
  static constexpr bool kPrefetchC = true;
  static constexpr bool kDirectA = false;  // measured slower with 14-row tiles
  static constexpr bool kUnrollK = false;
  static constexpr int64_t kMc = 224;
  static constexpr int64_t kKc = 512;
  static constexpr int tail_panels(int r) { return r <= 3 ? 4 : 2; }

  template <int R, int P>
  static void tile(const gemm_simd::GemmTileArgs& t) {
    gemm_simd::masked_tile<Avx512Gemm, R, P>(t);
  }
};

}  // namespace

void gemm_f32_blocked_avx512(const GemmF32BlockedArgs& args, ThreadSlice ts) {
  gemm_simd::gemm_f32_blocked_driver<Avx512Gemm>(args, ts);
}

void gemm_f32_avx512(const GemmF32Args& args, ThreadSlice ts) {
  gemm_simd::gemm_f32_matrix_driver<Avx512Gemm>(args, ts);
}

}  // namespace dvr
