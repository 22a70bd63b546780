// fp32 GEMM, AVX2 + FMA: C = act(A * W + bias) in the canonical order of gemm_f32.h.
//
// Register tile: 6 rows x 16 columns (one weight panel) = 12 ymm accumulators; per reduction step
// two weight loads, six broadcasts of A and twelve FMAs. Each accumulator lane is one output's
// chain acc = fma(a[m,k], w[k,n], acc) over k in order, so the result equals the scalar reference.
// The leftover rows of a block use shorter tiles that span more panels (1 x 64, 2 x 32, 3 x 32, 4 x
// 16, 5 x 16) so that at least six independent FMA chains hide the FMA latency. A is packed per
// thread into k-major micro-panels (gemm_f32_tiles.h), except a matrix whose rows are at most
// kGemmDirectMaxLda floats apart, which the tiles read in place; blocks of 222 x 256 keep the A
// block in L2 and one 16 KiB weight micro-panel in L1 across all row tiles of the block.
#include <immintrin.h>

#include "kernels/gemm/gemm_f32_tiles.h"

namespace dvr {

namespace {

__m256i lane_mask(int64_t n) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)),
                            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// The first n (1 .. 8 or more) floats at p; lanes beyond n read as 0 and are never stored.
__m256 load_cols(const float* p, int64_t n) {
  return n >= 8 ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, lane_mask(n));
}

void store_cols(float* p, __m256 v, int64_t n) {
  if (n >= 8) {
    _mm256_storeu_ps(p, v);
  } else {
    _mm256_maskstore_ps(p, lane_mask(n), v);
  }
}

struct Avx2 {
  static constexpr int kMR = 6;
  static constexpr int kPanels = 1;
  static constexpr int kMaxPanels = 4;
  static constexpr bool kPrefetchC = false;
  static constexpr bool kDirectA = true;
  static constexpr int64_t kMc = 222;
  static constexpr int64_t kKc = 256;
  static constexpr int tail_panels(int r) { return r == 1 ? 4 : r <= 3 ? 2 : 1; }

  template <int R, int P>
  static void tile(const GemmTileArgs& t) {
    gemm_tiles::run_body<Avx2, R, P>(t);
  }

  template <int R, int P, bool kFull, bool kDirect>
  static void tile_body(const GemmTileArgs& t) {
    constexpr int V = 2 * P;  // ymm vectors per row
    // Keep every weight vector of a step in registers when they fit beside the accumulators;
    // otherwise walk the panels one at a time (re-broadcasting A).
    constexpr int G = R * V + V + 1 <= 16 ? P : 1;  // panels per weight group
    const int64_t cols = kFull ? kGemmNR * P : t.cols;
    __m256 acc[R][V];
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 8
      for (int v = 0; v < V; ++v) {
        acc[r][v] = t.accumulate && cols > 8 * v ? load_cols(t.c + r * t.ldc + 8 * v, cols - 8 * v)
                                                 : _mm256_setzero_ps();
      }
    }
    const float* a = t.a;
    const int64_t a_row = kDirect ? t.lda : 1, a_step = kDirect ? 1 : R;
    const float* w = t.w;
    const int64_t ws = t.w_panel_stride;
    const int64_t kc = t.kc;
#pragma GCC unroll 4
    for (int64_t k = 0; k < kc; ++k) {
#pragma GCC unroll 4
      for (int g = 0; g < P; g += G) {
        __m256 wv[2 * G];
#pragma GCC unroll 4
        for (int p = 0; p < G; ++p) {
          wv[2 * p] = _mm256_loadu_ps(w + (g + p) * ws);
          wv[2 * p + 1] = _mm256_loadu_ps(w + (g + p) * ws + 8);
        }
#pragma GCC unroll 8
        for (int r = 0; r < R; ++r) {
          const __m256 b = _mm256_broadcast_ss(a + r * a_row);
#pragma GCC unroll 8
          for (int v = 0; v < 2 * G; ++v) {
            acc[r][2 * g + v] = _mm256_fmadd_ps(b, wv[v], acc[r][2 * g + v]);
          }
        }
      }
      a += a_step;
      w += kGemmNR;
    }
    const __m256 zero = _mm256_setzero_ps();
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 8
      for (int v = 0; v < V; ++v) {
        const int64_t n = cols - 8 * v;
        if (n <= 0) continue;
        __m256 x = acc[r][v];
        if (t.finish) {
          if (t.add) x = _mm256_add_ps(x, load_cols(t.add + r * t.add_ld + 8 * v, n));
          // max_ps(x, 0) returns its second operand unless x > 0: NaN and -0 give +0.
          if (t.act == GemmAct::relu) x = _mm256_max_ps(x, zero);
        }
        store_cols(t.c + r * t.ldc + 8 * v, x, n);
      }
    }
  }
};

}  // namespace

void gemm_f32_blocked_avx2(const GemmF32BlockedArgs& args, ThreadSlice ts) {
  gemm_f32_blocked_driver<Avx2>(args, ts);
}

void gemm_f32_avx2(const GemmF32Args& args, ThreadSlice ts) {
  gemm_f32_matrix_driver<Avx2>(args, ts);
}

}  // namespace dvr
