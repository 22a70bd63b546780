#pragma once
// Internal to kernels/qgemm: the 256-bit register tile shared by qgemm_avx2.cpp (vpmaddubsw) and
// qgemm_avx2_vnni.cpp (vpdpbusd), each compiled with its own ISA flags. 8 output columns per
// vector, one int32 lane per column; the float chain of kernels/qgemm/qgemm.h runs lane-wise.
//
// Integer block sums (all exact):
//   vpdpbusd, q8_0:  dpbusd(q_w xor 0x80, q_x) = sum (q_w + 128) q_x, started at -128 s.
//   vpdpbusd, q4_0:  dpbusd(nibble, q_x)       = sum (q_w + 8) q_x,   started at -8 s.
//   vpmaddubsw, q8_0: maddubs(|q_x|, sign(q_w, q_x)) pairs |sum| <= 2 * 127 * 127 < 2^15 (no
//     saturation: neither code is ever -128), widened by vpmaddwd with ones, added in int32. The
//     sign step is a fourth instruction per 32 products: on L1-resident data this tile reaches
//     about 68 % of the maddubs peak on Zen 5 (bench_peak BM_Ceiling/q8_0_tile_avx2_maddubs).
//   vpmaddubsw, q4_0: maddubs(nibble, q_x) pairs |sum| <= 2 * 15 * 127; the 8 groups of a block
//     add up in int16 (|sum| <= 30480 < 2^15), one vpmaddwd per block, started at -8 s.
#include <immintrin.h>

#include <cstring>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_tiles.h"

namespace dvr::qgemm_detail {
// Internal linkage: each including file is compiled for its own ISA level, so nothing here may be
// merged across files by the linker.
namespace {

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

// Lane mask for the first `cols` (1..8) of 8 columns.
inline __m256i avx2_column_mask(int cols) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(cols), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// Register tile: 3 rows x 2 vectors (16 columns, one panel): 6 int32 block sums and 6 fp32 chains,
// which with the weight vectors, a broadcast and the constants fit the 16 ymm registers.
// Single-row tiles (GEMV) are 8 vectors wide: 64 columns, a whole work unit, so four weight panels
// stream at once. Their speed is set by how many cache lines are in flight: measured on Zen 5 at
// M = 1, the 64-column tile took 25-37 % less time than the 32-column one (two panels). Its eight
// fp32 chains are spilled once per block, which costs little beside the block's weight loads.
template <QWeightType T, bool kVnni>
struct Avx2Tiles {
  static constexpr QWeightType kType = T;
  static constexpr int kVecCols = 8;
  static constexpr int kMR = 3;
  static constexpr int kNV = 2;
  static constexpr int kGemvNV = 8;

  template <int MR, int NV>
  static void tile(const Tile& t) {
    const int64_t nb = t.K / kQBlock;
    const uint8_t* x[MR];
    for (int r = 0; r < MR; ++r) x[r] = t.x + r * t.x_stride;
    const int tail_cols = t.ncols - 8 * (NV - 1);  // valid columns of the last vector
    const __m256i tail_mask = avx2_column_mask(tail_cols);

    __m256 acc[MR][NV];
    for (int r = 0; r < MR; ++r)
      for (int v = 0; v < NV; ++v) acc[r][v] = _mm256_setzero_ps();

    for (int64_t b = 0; b < nb; ++b) {
      __m256i isum[MR][NV];
      block_sums<MR, NV>(t, x, nb, b, isum);
      __m256 dw[NV];
      for (int v = 0; v < NV; ++v)
        dw[v] =
            _mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(t.ws[v] + 32 * b)));
      for (int r = 0; r < MR; ++r) {
        const __m256 dx = _mm256_set1_ps(load_f32(x[r] + t.K + 4 * b));
        for (int v = 0; v < NV; ++v)
          acc[r][v] =
              _mm256_fmadd_ps(_mm256_cvtepi32_ps(isum[r][v]), _mm256_mul_ps(dx, dw[v]), acc[r][v]);
      }
    }

    for (int v = 0; v < NV; ++v) {
      const bool partial = v == NV - 1 && tail_cols < 8;
      const bool add_bias = t.bias != nullptr;
      __m256 bias = _mm256_setzero_ps();
      if (add_bias)
        bias = partial ? _mm256_maskload_ps(t.bias + 8 * v, tail_mask)
                       : _mm256_loadu_ps(t.bias + 8 * v);
      for (int r = 0; r < MR; ++r) {
        const __m256 out = add_bias ? _mm256_add_ps(acc[r][v], bias) : acc[r][v];
        float* y = t.y + r * t.ldy + 8 * v;
        if (partial)
          _mm256_maskstore_ps(y, tail_mask, out);
        else
          _mm256_storeu_ps(y, out);
      }
    }
  }

  // Single-row tiles (GEMV): each weight vector is loaded, used and dropped column vector by column
  // vector, so only the sums, the broadcasts and a few temporaries are live. (The prefill order
  // below keeps all NV weight vectors of a group live for the MR rows, which at MR = 1 and wide
  // tiles spilled the block sums to the stack.)
  template <int NV>
  static inline void block_sums_row(const Tile& t, const uint8_t* x, int64_t nb, int64_t b,
                                    __m256i (&isum)[1][NV]) {
    if constexpr (T == QWeightType::q8_0) {
      const __m256i start = kVnni ? _mm256_set1_epi32(-128 * load_i32(x + t.K + 4 * nb + 4 * b))
                                  : _mm256_setzero_si256();
      for (int v = 0; v < NV; ++v) isum[0][v] = start;
#pragma GCC unroll 2
      for (int g = 0; g < 8; ++g) {
        const __m256i a = _mm256_set1_epi32(load_i32(x + 32 * b + 4 * g));
        if constexpr (kVnni) {
          const __m256i flip = _mm256_set1_epi8(static_cast<char>(0x80));
          for (int v = 0; v < NV; ++v) {
            const __m256i w = _mm256_xor_si256(
                _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t.wq[v] + 512 * b + 64 * g)),
                flip);
            isum[0][v] = dot_u8s8(isum[0][v], w, a);
          }
        } else {
          const __m256i a_abs = _mm256_abs_epi8(a);
          for (int v = 0; v < NV; ++v) {
            const __m256i w =
                _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t.wq[v] + 512 * b + 64 * g));
            const __m256i pairs = _mm256_maddubs_epi16(a_abs, _mm256_sign_epi8(w, a));
            isum[0][v] =
                _mm256_add_epi32(isum[0][v], _mm256_madd_epi16(pairs, _mm256_set1_epi16(1)));
          }
        }
      }
    } else {
      const __m256i low4 = _mm256_set1_epi8(0x0f);
      const __m256i start = _mm256_set1_epi32(-8 * load_i32(x + t.K + 4 * nb + 4 * b));
      __m256i part[NV];  // int16 partial sums (vpmaddubsw)
      for (int v = 0; v < NV; ++v) {
        isum[0][v] = start;
        part[v] = _mm256_setzero_si256();
      }
#pragma GCC unroll 2
      for (int c = 0; c < 4; ++c) {
        const __m256i a_lo = _mm256_set1_epi32(load_i32(x + 32 * b + 4 * c));
        const __m256i a_hi = _mm256_set1_epi32(load_i32(x + 32 * b + 16 + 4 * c));
        for (int v = 0; v < NV; ++v) {
          const __m256i raw =
              _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t.wq[v] + 256 * b + 64 * c));
          const __m256i lo = _mm256_and_si256(raw, low4);
          const __m256i hi = _mm256_and_si256(_mm256_srli_epi16(raw, 4), low4);
          if constexpr (kVnni) {
            isum[0][v] = dot_u8s8(isum[0][v], lo, a_lo);
            isum[0][v] = dot_u8s8(isum[0][v], hi, a_hi);
          } else {
            part[v] = _mm256_add_epi16(part[v], _mm256_maddubs_epi16(lo, a_lo));
            part[v] = _mm256_add_epi16(part[v], _mm256_maddubs_epi16(hi, a_hi));
          }
        }
      }
      if constexpr (!kVnni) {
        for (int v = 0; v < NV; ++v)
          isum[0][v] =
              _mm256_add_epi32(isum[0][v], _mm256_madd_epi16(part[v], _mm256_set1_epi16(1)));
      }
    }
  }

  // isum[r][v] = exact int32 block sums of block b for every (row, column) of the tile.
  template <int MR, int NV>
  static inline void block_sums(const Tile& t, const uint8_t* const* x, int64_t nb, int64_t b,
                                __m256i (&isum)[MR][NV]) {
    if constexpr (MR == 1) {
      block_sums_row<NV>(t, x[0], nb, b, isum);
    } else if constexpr (T == QWeightType::q8_0 && kVnni) {
      const __m256i flip = _mm256_set1_epi8(static_cast<char>(0x80));
      for (int r = 0; r < MR; ++r) {
        const __m256i start = _mm256_set1_epi32(-128 * load_i32(x[r] + t.K + 4 * nb + 4 * b));
        for (int v = 0; v < NV; ++v) isum[r][v] = start;
      }
#pragma GCC unroll 8
      for (int g = 0; g < 8; ++g) {
        __m256i w[NV];
        for (int v = 0; v < NV; ++v)
          w[v] = _mm256_xor_si256(
              _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t.wq[v] + 512 * b + 64 * g)),
              flip);
        for (int r = 0; r < MR; ++r) {
          const __m256i a = _mm256_set1_epi32(load_i32(x[r] + 32 * b + 4 * g));
          for (int v = 0; v < NV; ++v) isum[r][v] = dot_u8s8(isum[r][v], w[v], a);
        }
      }
    } else if constexpr (T == QWeightType::q8_0) {
      const __m256i ones = _mm256_set1_epi16(1);
      for (int r = 0; r < MR; ++r)
        for (int v = 0; v < NV; ++v) isum[r][v] = _mm256_setzero_si256();
#pragma GCC unroll 8
      for (int g = 0; g < 8; ++g) {
        __m256i w[NV];
        for (int v = 0; v < NV; ++v)
          w[v] = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t.wq[v] + 512 * b + 64 * g));
        for (int r = 0; r < MR; ++r) {
          const __m256i a = _mm256_set1_epi32(load_i32(x[r] + 32 * b + 4 * g));
          const __m256i a_abs = _mm256_abs_epi8(a);
          for (int v = 0; v < NV; ++v) {
            const __m256i pairs = _mm256_maddubs_epi16(a_abs, _mm256_sign_epi8(w[v], a));
            isum[r][v] = _mm256_add_epi32(isum[r][v], _mm256_madd_epi16(pairs, ones));
          }
        }
      }
    } else {
      const __m256i low4 = _mm256_set1_epi8(0x0f);
      __m256i part[MR][NV];  // int32 (vpdpbusd) or int16 (vpmaddubsw) partial sums
      for (int r = 0; r < MR; ++r) {
        const __m256i start = _mm256_set1_epi32(-8 * load_i32(x[r] + t.K + 4 * nb + 4 * b));
        for (int v = 0; v < NV; ++v) {
          isum[r][v] = start;
          part[r][v] = _mm256_setzero_si256();
        }
      }
#pragma GCC unroll 4
      for (int c = 0; c < 4; ++c) {
        __m256i lo[NV], hi[NV];
        for (int v = 0; v < NV; ++v) {
          const __m256i raw =
              _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t.wq[v] + 256 * b + 64 * c));
          lo[v] = _mm256_and_si256(raw, low4);
          hi[v] = _mm256_and_si256(_mm256_srli_epi16(raw, 4), low4);
        }
        for (int r = 0; r < MR; ++r) {
          const __m256i a_lo = _mm256_set1_epi32(load_i32(x[r] + 32 * b + 4 * c));
          const __m256i a_hi = _mm256_set1_epi32(load_i32(x[r] + 32 * b + 16 + 4 * c));
          for (int v = 0; v < NV; ++v) {
            if constexpr (kVnni) {
              isum[r][v] = dot_u8s8(isum[r][v], lo[v], a_lo);
              isum[r][v] = dot_u8s8(isum[r][v], hi[v], a_hi);
            } else {
              part[r][v] = _mm256_add_epi16(part[r][v], _mm256_maddubs_epi16(lo[v], a_lo));
              part[r][v] = _mm256_add_epi16(part[r][v], _mm256_maddubs_epi16(hi[v], a_hi));
            }
          }
        }
      }
      if constexpr (!kVnni) {
        const __m256i ones = _mm256_set1_epi16(1);
        for (int r = 0; r < MR; ++r)
          for (int v = 0; v < NV; ++v)
            isum[r][v] = _mm256_add_epi32(isum[r][v], _mm256_madd_epi16(part[r][v], ones));
      }
    }
  }

  // Only instantiated by the AVX-VNNI tiles.
  static inline __m256i dot_u8s8(__m256i acc, __m256i u, __m256i s) {
#if defined(__AVXVNNI__)
    return _mm256_dpbusd_avx_epi32(acc, u, s);
#else
    static_assert(!kVnni, "the AVX-VNNI tile needs -mavxvnni");
    (void)u;
    (void)s;
    return acc;
#endif
  }
};

}  // namespace
}  // namespace dvr::qgemm_detail
