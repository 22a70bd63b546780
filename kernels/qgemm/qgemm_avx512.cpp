// AVX-512 VNNI qgemm (q8_0 and q4_0): 512-bit vpdpbusd, 16 output columns per vector, one
// int32 lane per column, so the canonical per-element float chain of kernels/qgemm/qgemm.h runs
// lane-wise with no horizontal reduction.
//
// vpdpbusd multiplies unsigned by signed bytes: the weights are the unsigned operand (q8_0 codes
// xor 0x80 = q + 128; q4_0 nibbles = q + 8) and the activation codes the signed one, broadcast 4 at
// a time; the block sum starts at -128 s (q8_0) or -8 s (q4_0), s being the activation block sum
// stored by quantize_q8_rows, so isum is exact.
#include <immintrin.h>

#include <cstring>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_tiles.h"

// GCC 12 reports the self-initialised _mm512_undefined_ps() inside its own conversion intrinsics.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

namespace dvr {

namespace {

using qgemm_detail::Tile;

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

// Register tile: 3 rows x 4 vectors (64 columns, one column block): 12 int32 block sums and 12
// fp32 chains, 4 weight vectors per 4-k group shared by the 3 rows, one broadcast per row and
// group shared by the 4 vectors. Per block each accumulator takes 8 vpdpbusd and one canonical
// update (cvtdq2ps, mulps, fmadd) that competes with them for the same ports: run alone on
// L1-resident data, this tile's instructions reach about 75 % of the vpdpbusd peak on Zen 5
// (bench_peak BM_Ceiling/q8_0_tile_avx512, q4_0_tile_avx512).
template <QWeightType T>
struct Avx512Tiles {
  static constexpr QWeightType kType = T;
  static constexpr int kVecCols = 16;
  static constexpr int kMR = 3;
  static constexpr int kNV = 4;
  static constexpr int kGemvNV = 4;
  static constexpr int32_t kOffset = T == QWeightType::q8_0 ? 128 : 8;

  template <int MR, int NV>
  static void tile(const Tile& t) {
    const int64_t nb = t.K / kQBlock;
    const uint8_t* x[MR];
    for (int r = 0; r < MR; ++r) x[r] = t.x + r * t.x_stride;
    __mmask16 mask[NV];
    for (int v = 0; v < NV; ++v) {
      const int cols = t.ncols - 16 * v;
      mask[v] =
          cols >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << cols) - 1);
    }

    __m512 acc[MR][NV];
    for (int r = 0; r < MR; ++r)
      for (int v = 0; v < NV; ++v) acc[r][v] = _mm512_setzero_ps();

    const __m512i flip = _mm512_set1_epi8(static_cast<char>(0x80));
    const __m512i low4 = _mm512_set1_epi8(0x0f);
    for (int64_t b = 0; b < nb; ++b) {
      __m512i isum[MR][NV];
      for (int r = 0; r < MR; ++r) {
        const __m512i start = _mm512_set1_epi32(-kOffset * load_i32(x[r] + t.K + 4 * nb + 4 * b));
        for (int v = 0; v < NV; ++v) isum[r][v] = start;
      }
      if constexpr (T == QWeightType::q8_0) {
#pragma GCC unroll 8
        for (int g = 0; g < 8; ++g) {
          __m512i w[NV];
          for (int v = 0; v < NV; ++v)
            w[v] = _mm512_xor_si512(_mm512_loadu_si512(t.wq[v] + 512 * b + 64 * g), flip);
          for (int r = 0; r < MR; ++r) {
            const __m512i a = _mm512_set1_epi32(load_i32(x[r] + 32 * b + 4 * g));
            for (int v = 0; v < NV; ++v) isum[r][v] = _mm512_dpbusd_epi32(isum[r][v], w[v], a);
          }
        }
      } else {
#pragma GCC unroll 4
        for (int c = 0; c < 4; ++c) {
          __m512i lo[NV], hi[NV];
          for (int v = 0; v < NV; ++v) {
            const __m512i raw = _mm512_loadu_si512(t.wq[v] + 256 * b + 64 * c);
            lo[v] = _mm512_and_si512(raw, low4);
            hi[v] = _mm512_and_si512(_mm512_srli_epi16(raw, 4), low4);
          }
          for (int r = 0; r < MR; ++r) {
            const __m512i a_lo = _mm512_set1_epi32(load_i32(x[r] + 32 * b + 4 * c));
            const __m512i a_hi = _mm512_set1_epi32(load_i32(x[r] + 32 * b + 16 + 4 * c));
            for (int v = 0; v < NV; ++v) {
              isum[r][v] = _mm512_dpbusd_epi32(isum[r][v], lo[v], a_lo);
              isum[r][v] = _mm512_dpbusd_epi32(isum[r][v], hi[v], a_hi);
            }
          }
        }
      }
      __m512 dw[NV];
      for (int v = 0; v < NV; ++v)
        dw[v] =
            _mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(t.ws[v] + 32 * b)));
      for (int r = 0; r < MR; ++r) {
        const __m512 dx = _mm512_set1_ps(load_f32(x[r] + t.K + 4 * b));
        for (int v = 0; v < NV; ++v)
          acc[r][v] =
              _mm512_fmadd_ps(_mm512_cvtepi32_ps(isum[r][v]), _mm512_mul_ps(dx, dw[v]), acc[r][v]);
      }
    }

    for (int v = 0; v < NV; ++v) {
      const __m512 bias =
          t.bias ? _mm512_maskz_loadu_ps(mask[v], t.bias + 16 * v) : _mm512_setzero_ps();
      for (int r = 0; r < MR; ++r) {
        const __m512 out = t.bias ? _mm512_add_ps(acc[r][v], bias) : acc[r][v];
        _mm512_mask_storeu_ps(t.y + r * t.ldy + 16 * v, mask[v], out);
      }
    }
  }
};

}  // namespace

void qgemm_q8_0_avx512(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<Avx512Tiles<QWeightType::q8_0>>(a, ts);
}

void qgemm_q4_0_avx512(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<Avx512Tiles<QWeightType::q4_0>>(a, ts);
}

}  // namespace dvr
