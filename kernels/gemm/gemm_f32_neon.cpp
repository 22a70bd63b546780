// fp32 GEMM, NEON (ARMv8-A): C = act(A * W + bias) in the canonical order of gemm_f32.h, on the
// shared blocking loops of gemm_simd.h with its own register tile (why: gemm_simd.h).
//
// Register tile: 6 rows x 16 columns (one weight panel) = 24 q accumulators, four weight vectors
// and the six A values of a step in one q and one d register (fused multiply-add by lane), 30 of
// the 32 vector registers. (8 x 16 would need 32 accumulators alone.) Each accumulator lane is
// one output's chain acc = fma(a[m,k], w[k,n], acc) over k in order, so the result equals the
// scalar reference. Leftover rows use 1 x 64, 2 x 32 and 3..5 x 16 tiles.
#include <arm_neon.h>

#include "kernels/gemm/gemm_simd.h"

namespace dvr {

namespace {

struct NeonGemm : gemm_simd::NeonLanes {
  static constexpr int kMR = 6;
  static constexpr int kPanels = 1;
  static constexpr int kMaxPanels = 4;
  static constexpr bool kPrefetchC = true;
  static constexpr bool kDirectA = false;  // not measured on arm64 hardware: packed
  static constexpr int64_t kMc = 222;
  static constexpr int64_t kKc = 256;
  static constexpr int tail_panels(int r) { return r == 1 ? 4 : r == 2 ? 2 : 1; }

  template <int R, int P>
  static void tile(const gemm_simd::GemmTileArgs& t) {
    constexpr int NV = 4 * P;  // q vectors per row
    // Keep every weight vector of a step in registers when they fit beside the accumulators;
    // otherwise walk the panels one at a time (re-reading A).
    constexpr int G = R * NV + NV + 2 <= kVectorRegs ? P : 1;  // panels per weight group
    const int64_t cols = t.cols;
    // The accumulators meet C only through `edge` (full vectors, in and out), which keeps the
    // tail handling away from the register-resident loop.
    float edge[R][4 * NV];
    float32x4_t acc[R][NV];
    if (t.accumulate) {
      for (int r = 0; r < R; ++r) {
        for (int64_t j = 0; j < 4 * NV; ++j) edge[r][j] = j < cols ? t.c[r * t.ldc + j] : 0.0f;
      }
    }
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 16
      for (int v = 0; v < NV; ++v) {
        acc[r][v] = t.accumulate ? vld1q_f32(&edge[r][4 * v]) : vdupq_n_f32(0.0f);
      }
    }
    const float* a = t.a;
    const float* w = t.w;
    const int64_t ws = t.w_panel_stride;
    for (int64_t k = 0; k < t.kc; ++k) {
#pragma GCC unroll 4
      for (int g = 0; g < P; g += G) {
        float32x4_t wv[4 * G];
#pragma GCC unroll 4
        for (int p = 0; p < G; ++p) {
#pragma GCC unroll 4
          for (int j = 0; j < 4; ++j) wv[4 * p + j] = vld1q_f32(w + (g + p) * ws + 4 * j);
        }
        // A values by lane from q (4 rows) and d (2 rows) registers; an odd last row broadcast.
#pragma GCC unroll 4
        for (int r = 0; r + 4 <= R; r += 4) {
          const float32x4_t q = vld1q_f32(a + r);
#pragma GCC unroll 16
          for (int v = 0; v < 4 * G; ++v) {
            acc[r][4 * g + v] = vfmaq_laneq_f32(acc[r][4 * g + v], wv[v], q, 0);
            acc[r + 1][4 * g + v] = vfmaq_laneq_f32(acc[r + 1][4 * g + v], wv[v], q, 1);
            acc[r + 2][4 * g + v] = vfmaq_laneq_f32(acc[r + 2][4 * g + v], wv[v], q, 2);
            acc[r + 3][4 * g + v] = vfmaq_laneq_f32(acc[r + 3][4 * g + v], wv[v], q, 3);
          }
        }
        if constexpr (R % 4 >= 2) {
          constexpr int r = R / 4 * 4;
          const float32x2_t d = vld1_f32(a + r);
#pragma GCC unroll 16
          for (int v = 0; v < 4 * G; ++v) {
            acc[r][4 * g + v] = vfmaq_lane_f32(acc[r][4 * g + v], wv[v], d, 0);
            acc[r + 1][4 * g + v] = vfmaq_lane_f32(acc[r + 1][4 * g + v], wv[v], d, 1);
          }
        }
        if constexpr (R % 2 == 1) {
          const float32x4_t b = vld1q_dup_f32(a + R - 1);
#pragma GCC unroll 16
          for (int v = 0; v < 4 * G; ++v) {
            acc[R - 1][4 * g + v] = vfmaq_f32(acc[R - 1][4 * g + v], wv[v], b);
          }
        }
      }
      a += R;
      w += kGemmNR;
    }
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 16
      for (int v = 0; v < NV; ++v) vst1q_f32(&edge[r][4 * v], acc[r][v]);
    }
    for (int r = 0; r < R; ++r) {
      float* crow = t.c + r * t.ldc;
      const float* add = t.add ? t.add + r * t.add_ld : nullptr;
      for (int v = 0; v < NV; ++v) {
        const int64_t n = cols - 4 * v;
        if (n <= 0) break;
        float32x4_t x = vld1q_f32(&edge[r][4 * v]);
        if (t.finish) {
          if (add) x = vaddq_f32(x, load_cols(add + 4 * v, n));
          if (t.act == GemmAct::relu) x = relu(x);
        }
        store_cols(crow + 4 * v, x, n);
      }
    }
  }
};

}  // namespace

void gemm_f32_blocked_neon(const GemmF32BlockedArgs& args, ThreadSlice ts) {
  gemm_simd::gemm_f32_blocked_driver<NeonGemm>(args, ts);
}

void gemm_f32_neon(const GemmF32Args& args, ThreadSlice ts) {
  gemm_simd::gemm_f32_matrix_driver<NeonGemm>(args, ts);
}

}  // namespace dvr
