// fp32 GEMM, AVX-512: C = act(A * W + bias) in the canonical order of gemm_f32.h.
//
// Register tile: 14 rows x 32 columns (two weight panels) = 28 zmm accumulators; per reduction
// step two weight loads, fourteen broadcasts of A and 28 FMAs. Each accumulator lane is one
// output's chain acc = fma(a[m,k], w[k,n], acc) over k in order, so the result equals the scalar
// reference. Leftover rows of a block use 1..3 x 64 and 4..13 x 32 tiles, at least four independent
// chains per step. Packed A blocks are 224 x 512 (448 KiB, in L2) and a weight micro-panel pair of
// a block 64 KiB: measured against 128, 192, 256 and 384 reduction steps, 512 was fastest at large
// K (half the C reloads of 256) and within noise elsewhere.
#include <immintrin.h>

#include "kernels/gemm/gemm_f32_tiles.h"

namespace dvr {

namespace {

__mmask16 lane_mask(int64_t n) {
  return n >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << n) - 1u);
}

// The first n (1 .. 16 or more) floats at p; lanes beyond n read as 0 and are never stored.
__m512 load_cols(const float* p, int64_t n) {
  return n >= 16 ? _mm512_loadu_ps(p) : _mm512_maskz_loadu_ps(lane_mask(n), p);
}

void store_cols(float* p, __m512 v, int64_t n) {
  if (n >= 16) {
    _mm512_storeu_ps(p, v);
  } else {
    _mm512_mask_storeu_ps(p, lane_mask(n), v);
  }
}

struct Avx512 {
  static constexpr int kMR = 14;
  static constexpr int kPanels = 2;
  static constexpr int kMaxPanels = 4;
  static constexpr bool kPrefetchC = true;
  static constexpr bool kDirectA = false;  // measured slower with 14-row tiles
  static constexpr int64_t kMc = 224;
  static constexpr int64_t kKc = 512;
  static constexpr int tail_panels(int r) { return r <= 3 ? 4 : 2; }

  template <int R, int P>
  static void tile(const GemmTileArgs& t) {
    gemm_tiles::run_body<Avx512, R, P>(t);
  }

  template <int R, int P, bool kFull, bool kDirect>
  static void tile_body(const GemmTileArgs& t) {
    const int64_t cols = kFull ? kGemmNR * P : t.cols;
    __m512 acc[R][P];
#pragma GCC unroll 14
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 4
      for (int p = 0; p < P; ++p) {
        acc[r][p] = t.accumulate && cols > 16 * p
                        ? load_cols(t.c + r * t.ldc + 16 * p, cols - 16 * p)
                        : _mm512_setzero_ps();
      }
    }
    const float* a = t.a;
    const int64_t a_row = kDirect ? t.lda : 1, a_step = kDirect ? 1 : R;
    const float* w = t.w;
    const int64_t ws = t.w_panel_stride;
    for (int64_t k = 0; k < t.kc; ++k) {
      __m512 wv[P];
#pragma GCC unroll 4
      for (int p = 0; p < P; ++p) wv[p] = _mm512_loadu_ps(w + p * ws);
#pragma GCC unroll 14
      for (int r = 0; r < R; ++r) {
        const __m512 b = _mm512_set1_ps(a[r * a_row]);
#pragma GCC unroll 4
        for (int p = 0; p < P; ++p) acc[r][p] = _mm512_fmadd_ps(b, wv[p], acc[r][p]);
      }
      a += a_step;
      w += kGemmNR;
    }
    const __m512 zero = _mm512_setzero_ps();
#pragma GCC unroll 14
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 4
      for (int p = 0; p < P; ++p) {
        const int64_t n = cols - 16 * p;
        if (n <= 0) continue;
        __m512 x = acc[r][p];
        if (t.finish) {
          if (t.add) x = _mm512_add_ps(x, load_cols(t.add + r * t.add_ld + 16 * p, n));
          // max_ps(x, 0) returns its second operand unless x > 0: NaN and -0 give +0. (The
          // zero-masked form with a full mask is the same instruction without GCC 12's
          // uninitialised-source warning.)
          if (t.act == GemmAct::relu) x = _mm512_maskz_max_ps(0xffff, x, zero);
        }
        store_cols(t.c + r * t.ldc + 16 * p, x, n);
      }
    }
  }
};

}  // namespace

void gemm_f32_blocked_avx512(const GemmF32BlockedArgs& args, ThreadSlice ts) {
  gemm_f32_blocked_driver<Avx512>(args, ts);
}

void gemm_f32_avx512(const GemmF32Args& args, ThreadSlice ts) {
  gemm_f32_matrix_driver<Avx512>(args, ts);
}

}  // namespace dvr
