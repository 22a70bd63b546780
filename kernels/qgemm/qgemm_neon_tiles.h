#pragma once
// Internal to kernels/qgemm: the 128-bit register tile shared by qgemm_neon.cpp (vmull / vpadal)
// and qgemm_neon_dotprod.cpp (indexed sdot), each compiled with its own ISA flags. 4 output
// columns per vector, one int32 lane per column; the float chain of kernels/qgemm/qgemm.h runs
// lane-wise. Also the shared aarch64 pieces: compile-time unrolling (lane indices must be
// immediates), partial loads/stores and the activation-block loads.
//
// Integer block sums (all exact):
//   sdot, q8_0:   sdot(q_w, q_x by 4-byte lane) = sum q_w q_x, started at 0.
//   sdot, q4_0:   sdot(nibble, q_x)           = sum (q_w + 8) q_x, started at -8 s.
//   vmull, q8_0:  products of two groups added in int16 (|sum| <= 2 * 127 * 127 < 2^15), then
//                 pairwise into int32 (vpadal); one vpadd per block puts each column in its lane.
//   vmull, q4_0:  all 8 groups added in int16 (|sum| <= 8 * 15 * 127 < 2^15), started at -8 s.
#include <arm_neon.h>

#include <cstring>
#include <type_traits>
#include <utility>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_tiles.h"

namespace dvr::qgemm_detail {
// Internal linkage: each including file is compiled for its own ISA level.
namespace {

template <class F, int... I>
inline void unroll(F&& f, std::integer_sequence<int, I...>) {
  (f(std::integral_constant<int, I>{}), ...);
}
template <int N, class F>
inline void unroll(F&& f) {
  unroll(f, std::make_integer_sequence<int, N>());
}

inline int32_t load_i32(const uint8_t* p) {
  int32_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline float load_f32(const uint8_t* p) {
  float v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline float32x4_t load_cols(const float* p, int cols) {
  if (cols >= 4) return vld1q_f32(p);
  float tmp[4] = {0.0f, 0.0f, 0.0f, 0.0f};
  for (int i = 0; i < cols; ++i) tmp[i] = p[i];
  return vld1q_f32(tmp);
}

inline void store_cols(float* p, float32x4_t v, int cols) {
  if (cols >= 4) {
    vst1q_f32(p, v);
    return;
  }
  float tmp[4];
  vst1q_f32(tmp, v);
  for (int i = 0; i < cols; ++i) p[i] = tmp[i];
}

// fp16 scales of one vector (4 columns) for block b.
inline float32x4_t load_scales4(const uint8_t* ws, int64_t b) {
  uint16_t h[4];
  std::memcpy(h, ws + 32 * b, sizeof h);
  return vcvt_f32_f16(vreinterpret_f16_u16(vld1_u16(h)));
}

// Register tile: 4 rows x 1 vector (vmull, whose int16 products need more registers) or 4 rows x
// 2 vectors (sdot). Sized for the 32 NEON registers; not tuned on hardware.
template <QWeightType T, bool kDot>
struct NeonTiles {
  static constexpr QWeightType kType = T;
  static constexpr int kVecCols = 4;
  static constexpr int kMR = 4;
  static constexpr int kNV = kDot ? 2 : 1;
  static constexpr int kGemvNV = 4;

  template <int MR, int NV>
  static void tile(const Tile& t) {
    const int64_t nb = t.K / kQBlock;
    const uint8_t* x[MR];
    for (int r = 0; r < MR; ++r) x[r] = t.x + r * t.x_stride;
    int cols[NV];
    for (int v = 0; v < NV; ++v) cols[v] = t.ncols - 4 * v;

    float32x4_t acc[MR][NV];
    for (int r = 0; r < MR; ++r)
      for (int v = 0; v < NV; ++v) acc[r][v] = vdupq_n_f32(0.0f);

    for (int64_t b = 0; b < nb; ++b) {
      int32x4_t isum[MR][NV];
      block_sums<MR, NV>(t, x, nb, b, isum);
      float32x4_t dw[NV];
      for (int v = 0; v < NV; ++v) dw[v] = load_scales4(t.ws[v], b);
      for (int r = 0; r < MR; ++r) {
        const float32x4_t dx = vdupq_n_f32(load_f32(x[r] + t.K + 4 * b));
        for (int v = 0; v < NV; ++v)
          acc[r][v] = vfmaq_f32(acc[r][v], vcvtq_f32_s32(isum[r][v]), vmulq_f32(dx, dw[v]));
      }
    }

    for (int v = 0; v < NV; ++v) {
      const bool add_bias = t.bias != nullptr;
      const float32x4_t bias = add_bias ? load_cols(t.bias + 4 * v, cols[v]) : vdupq_n_f32(0.0f);
      for (int r = 0; r < MR; ++r)
        store_cols(t.y + r * t.ldy + 4 * v, add_bias ? vaddq_f32(acc[r][v], bias) : acc[r][v],
                   cols[v]);
    }
  }

  template <int MR, int NV>
  static inline void block_sums(const Tile& t, const uint8_t* const* x, int64_t nb, int64_t b,
                                int32x4_t (&isum)[MR][NV]) {
    int8x16_t a[MR][2];  // the block's 32 activation codes, groups 0-3 and 4-7
    for (int r = 0; r < MR; ++r) {
      a[r][0] = vld1q_s8(reinterpret_cast<const int8_t*>(x[r] + 32 * b));
      a[r][1] = vld1q_s8(reinterpret_cast<const int8_t*>(x[r] + 32 * b + 16));
    }
    for (int r = 0; r < MR; ++r) {
      const int32_t start = T == QWeightType::q4_0 ? -8 * load_i32(x[r] + t.K + 4 * nb + 4 * b) : 0;
      for (int v = 0; v < NV; ++v) isum[r][v] = vdupq_n_s32(start);
    }
    // Group g of vector v: codes of 4 columns x 4 k (signed q8_0 codes or q4_0 nibbles).
    auto group = [&](int v, int g) -> int8x16_t {
      if constexpr (T == QWeightType::q8_0) {
        return vld1q_s8(reinterpret_cast<const int8_t*>(t.wq[v] + 512 * b + 64 * g));
      } else {
        const uint8x16_t raw = vld1q_u8(t.wq[v] + 256 * b + 64 * (g % 4));
        return vreinterpretq_s8_u8(g < 4 ? vandq_u8(raw, vdupq_n_u8(0x0f)) : vshrq_n_u8(raw, 4));
      }
    };
    if constexpr (kDot) {
      unroll<8>([&](auto gc) {
        constexpr int g = decltype(gc)::value;
        int8x16_t w[NV];
        for (int v = 0; v < NV; ++v) w[v] = group(v, g);
        for (int r = 0; r < MR; ++r)
          for (int v = 0; v < NV; ++v) isum[r][v] = dot_lane<g % 4>(isum[r][v], w[v], a[r][g / 4]);
      });
    } else {
      // Group pairs (q8_0) or all 8 groups (q4_0) add up in int16, then widen pairwise.
      constexpr int kSpan = T == QWeightType::q8_0 ? 2 : 8;
      int32x4_t wide_lo[MR][NV], wide_hi[MR][NV];  // columns 0-1 and 2-3, two lanes each
      for (int r = 0; r < MR; ++r)
        for (int v = 0; v < NV; ++v) wide_lo[r][v] = wide_hi[r][v] = vdupq_n_s32(0);
      unroll<8 / kSpan>([&](auto pc) {
        constexpr int p = decltype(pc)::value;
        int16x8_t lo[MR][NV], hi[MR][NV];
        unroll<kSpan>([&](auto jc) {
          constexpr int j = decltype(jc)::value;
          constexpr int g = p * kSpan + j;
          int8x16_t w[NV];
          for (int v = 0; v < NV; ++v) w[v] = group(v, g);
          for (int r = 0; r < MR; ++r) {
            const int8x16_t ab =
                vreinterpretq_s8_s32(vdupq_laneq_s32(vreinterpretq_s32_s8(a[r][g / 4]), g % 4));
            for (int v = 0; v < NV; ++v) {
              if constexpr (j == 0) {
                lo[r][v] = vmull_s8(vget_low_s8(w[v]), vget_low_s8(ab));
                hi[r][v] = vmull_high_s8(w[v], ab);
              } else {
                lo[r][v] = vmlal_s8(lo[r][v], vget_low_s8(w[v]), vget_low_s8(ab));
                hi[r][v] = vmlal_high_s8(hi[r][v], w[v], ab);
              }
            }
          }
        });
        for (int r = 0; r < MR; ++r) {
          for (int v = 0; v < NV; ++v) {
            wide_lo[r][v] = vpadalq_s16(wide_lo[r][v], lo[r][v]);
            wide_hi[r][v] = vpadalq_s16(wide_hi[r][v], hi[r][v]);
          }
        }
      });
      for (int r = 0; r < MR; ++r)
        for (int v = 0; v < NV; ++v)
          isum[r][v] = vaddq_s32(isum[r][v], vpaddq_s32(wide_lo[r][v], wide_hi[r][v]));
    }
  }

  template <int L>
  static inline int32x4_t dot_lane(int32x4_t acc, int8x16_t w, int8x16_t a) {
#if defined(__ARM_FEATURE_DOTPROD)
    return vdotq_laneq_s32(acc, w, a, L);
#else
    static_assert(!kDot, "the sdot tile needs +dotprod");
    (void)w;
    (void)a;
    return acc;
#endif
  }
};

}  // namespace
}  // namespace dvr::qgemm_detail
