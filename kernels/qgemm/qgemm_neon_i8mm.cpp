// aarch64 i8mm (smmla) qgemm for q8_0 and q4_0 weights.
//
// smmla multiplies a 2 x 8 block of activation codes (two rows, 8 consecutive k) by the transpose
// of a 2 x 8 block of weight codes (two columns, the same k), accumulating the 2 x 2 int32 result
// with lanes [r0 c0, r0 c1, r1 c0, r1 c1]. Zipping two 128-bit rows (b, g) and (b, g + 1) of the
// x16 layout on 32 bits gives that operand for columns (0, 1) and (2, 3) of a 4-column vector;
// zipping two activation rows on 64 bits gives the other. The float chain of kernels/qgemm/qgemm.h
// runs lane-wise on the 2 x 2 layout (scales arranged to match), so each output element follows
// the canonical order; rows are restored (64-bit zips) only when y is loaded or stored.
// Integer sums: q8_0 signed x signed from 0; q4_0 nibbles (q + 8) started at -8 s. All exact.
#include <arm_neon.h>

#include <cstring>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_neon_tiles.h"
#include "kernels/qgemm/qgemm_tiles.h"

namespace dvr {

namespace {

using qgemm_detail::load_cols;
using qgemm_detail::load_f32;
using qgemm_detail::load_i32;
using qgemm_detail::load_scales4;
using qgemm_detail::store_cols;
using qgemm_detail::Tile;
using qgemm_detail::unroll;

inline float32x4_t zip_lo64(float32x4_t a, float32x4_t b) {
  return vreinterpretq_f32_f64(vzip1q_f64(vreinterpretq_f64_f32(a), vreinterpretq_f64_f32(b)));
}
inline float32x4_t zip_hi64(float32x4_t a, float32x4_t b) {
  return vreinterpretq_f32_f64(vzip2q_f64(vreinterpretq_f64_f32(a), vreinterpretq_f64_f32(b)));
}
inline int8x16_t zip_lo64(int8x16_t a, int8x16_t b) {
  return vreinterpretq_s8_s64(vzip1q_s64(vreinterpretq_s64_s8(a), vreinterpretq_s64_s8(b)));
}
inline int8x16_t zip_hi64(int8x16_t a, int8x16_t b) {
  return vreinterpretq_s8_s64(vzip2q_s64(vreinterpretq_s64_s8(a), vreinterpretq_s64_s8(b)));
}

template <QWeightType T>
struct I8mmTiles {
  static constexpr QWeightType kType = T;
  static constexpr int kVecCols = 4;
  static constexpr int kMR = 4;
  static constexpr int kNV = 2;
  static constexpr int kGemvNV = 4;

  template <int MR, int NV>
  static void tile(const Tile& t) {
    constexpr int kPairs = (MR + 1) / 2;
    const int64_t nb = t.K / kQBlock;
    const uint8_t* x[MR];
    for (int r = 0; r < MR; ++r) x[r] = t.x + r * t.x_stride;
    int cols[NV];
    for (int v = 0; v < NV; ++v) cols[v] = t.ncols - 4 * v;

    // acc[p][v][h]: rows 2p, 2p + 1 x columns 4v + 2h, 4v + 2h + 1.
    float32x4_t acc[kPairs][NV][2];
    for (int p = 0; p < kPairs; ++p)
      for (int v = 0; v < NV; ++v) acc[p][v][0] = acc[p][v][1] = vdupq_n_f32(0.0f);

    for (int64_t b = 0; b < nb; ++b) {
      int8x16_t A[kPairs][4];  // k chunk h = 8 codes of both rows
      int32x4_t isum[kPairs][NV][2];
      float32x4_t dx[kPairs];
      for (int p = 0; p < kPairs; ++p) {
        const int r0 = 2 * p, r1 = 2 * p + 1;
        const bool second = r1 < MR;
        const uint8_t* x0 = x[r0];
        const uint8_t* x1 = second ? x[r1] : nullptr;
        const int8x16_t z = vdupq_n_s8(0);
        const int8x16_t a00 = vld1q_s8(reinterpret_cast<const int8_t*>(x0 + 32 * b));
        const int8x16_t a01 = vld1q_s8(reinterpret_cast<const int8_t*>(x0 + 32 * b + 16));
        const int8x16_t a10 = second ? vld1q_s8(reinterpret_cast<const int8_t*>(x1 + 32 * b)) : z;
        const int8x16_t a11 =
            second ? vld1q_s8(reinterpret_cast<const int8_t*>(x1 + 32 * b + 16)) : z;
        A[p][0] = zip_lo64(a00, a10);
        A[p][1] = zip_hi64(a00, a10);
        A[p][2] = zip_lo64(a01, a11);
        A[p][3] = zip_hi64(a01, a11);
        int32_t s0 = 0, s1 = 0;
        if constexpr (T == QWeightType::q4_0) {
          s0 = -8 * load_i32(x0 + t.K + 4 * nb + 4 * b);
          s1 = second ? -8 * load_i32(x1 + t.K + 4 * nb + 4 * b) : 0;
        }
        const int32x4_t start = vcombine_s32(vdup_n_s32(s0), vdup_n_s32(s1));
        for (int v = 0; v < NV; ++v) isum[p][v][0] = isum[p][v][1] = start;
        const float d0 = load_f32(x0 + t.K + 4 * b);
        const float d1 = second ? load_f32(x1 + t.K + 4 * b) : 0.0f;
        dx[p] = vcombine_f32(vdup_n_f32(d0), vdup_n_f32(d1));
      }

      auto group = [&](int v, int g) -> int8x16_t {
        if constexpr (T == QWeightType::q8_0) {
          return vld1q_s8(reinterpret_cast<const int8_t*>(t.wq[v] + 512 * b + 64 * g));
        } else {
          const uint8x16_t raw = vld1q_u8(t.wq[v] + 256 * b + 64 * (g % 4));
          return vreinterpretq_s8_u8(g < 4 ? vandq_u8(raw, vdupq_n_u8(0x0f)) : vshrq_n_u8(raw, 4));
        }
      };
      unroll<4>([&](auto hc) {
        constexpr int h = decltype(hc)::value;
        for (int v = 0; v < NV; ++v) {
          const int32x4_t wa = vreinterpretq_s32_s8(group(v, 2 * h));
          const int32x4_t wb = vreinterpretq_s32_s8(group(v, 2 * h + 1));
          const int8x16_t cols01 = vreinterpretq_s8_s32(vzip1q_s32(wa, wb));
          const int8x16_t cols23 = vreinterpretq_s8_s32(vzip2q_s32(wa, wb));
          for (int p = 0; p < kPairs; ++p) {
            isum[p][v][0] = vmmlaq_s32(isum[p][v][0], A[p][h], cols01);
            isum[p][v][1] = vmmlaq_s32(isum[p][v][1], A[p][h], cols23);
          }
        }
      });

      for (int v = 0; v < NV; ++v) {
        const float64x2_t dw = vreinterpretq_f64_f32(load_scales4(t.ws[v], b));
        const float32x4_t dw_pair[2] = {vreinterpretq_f32_f64(vdupq_laneq_f64(dw, 0)),
                                        vreinterpretq_f32_f64(vdupq_laneq_f64(dw, 1))};
        for (int p = 0; p < kPairs; ++p)
          for (int h = 0; h < 2; ++h)
            acc[p][v][h] =
                vfmaq_f32(acc[p][v][h], vcvtq_f32_s32(isum[p][v][h]), vmulq_f32(dx[p], dw_pair[h]));
      }
    }

    const bool add_bias = t.bias != nullptr;
    for (int v = 0; v < NV; ++v) {
      const float32x4_t bias = add_bias ? load_cols(t.bias + 4 * v, cols[v]) : vdupq_n_f32(0.0f);
      for (int p = 0; p < kPairs; ++p) {
        float32x4_t row0 = zip_lo64(acc[p][v][0], acc[p][v][1]);
        float32x4_t row1 = zip_hi64(acc[p][v][0], acc[p][v][1]);
        if (add_bias) {
          row0 = vaddq_f32(row0, bias);
          row1 = vaddq_f32(row1, bias);
        }
        store_cols(t.y + 2 * p * t.ldy + 4 * v, row0, cols[v]);
        if (2 * p + 1 < MR) store_cols(t.y + (2 * p + 1) * t.ldy + 4 * v, row1, cols[v]);
      }
    }
  }
};

}  // namespace

void qgemm_q8_0_neon_i8mm(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<I8mmTiles<QWeightType::q8_0>>(a, ts);
}

void qgemm_q4_0_neon_i8mm(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<I8mmTiles<QWeightType::q4_0>>(a, ts);
}

}  // namespace dvr
