#pragma once
// The L1-resident operands of the qgemm tile ceilings (bench/peak_probes.h), laid out as the
// kernels read them: weight vectors 64 bytes apart within a group, 4 vector columns 512 bytes
// apart (q8_0; the q4_0 probe uses 256); 3 activation records 64 bytes apart (32 codes, then the
// block scale at byte 32 and the code sum at byte 36); 4 x 16 binary16 weight scales.
#include <immintrin.h>

#include <cstdint>
#include <cstring>

namespace dvr::bench::probe {

struct alignas(64) TileOperands {
  uint8_t w[2048];
  uint8_t x[3 * 64];
  uint16_t ws[4 * 16];
  TileOperands() {
    for (int i = 0; i < 2048; ++i) w[i] = static_cast<uint8_t>(i * 37 + 11);
    for (int i = 0; i < 3 * 64; ++i) x[i] = static_cast<uint8_t>((i * 13 + 5) & 0x7f);
    for (int r = 0; r < 3; ++r) {
      const float dx = 1e-3f;
      const int32_t sum = 100;
      std::memcpy(x + 64 * r + 32, &dx, 4);
      std::memcpy(x + 64 * r + 36, &sum, 4);
    }
    for (uint16_t& h : ws) h = 0x1c00;  // 2^-8 in binary16
  }
  float dx(int r) const {
    float v;
    std::memcpy(&v, x + 64 * r + 32, 4);
    return v;
  }
  int32_t code_sum(int r) const {
    int32_t v;
    std::memcpy(&v, x + 64 * r + 36, 4);
    return v;
  }
};

#if defined(__AVX2__)
// Internal linkage: the including files are compiled for different ISA levels.
namespace {

// The 256-bit tile (3 rows x 2 vectors): block sums started as the kernel starts them, and the
// canonical update of one block.
__attribute__((always_inline)) inline void tile_start_avx2(const TileOperands& t, int32_t offset,
                                                           __m256i (&isum)[3][2]) {
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r)
#pragma GCC unroll 2
    for (int v = 0; v < 2; ++v) isum[r][v] = _mm256_set1_epi32(-offset * t.code_sum(r));
}

__attribute__((always_inline)) inline void tile_update_avx2(const TileOperands& t,
                                                            const __m256i (&isum)[3][2],
                                                            __m256 (&acc)[3][2]) {
  __m256 dw[2];
#pragma GCC unroll 2
  for (int v = 0; v < 2; ++v)
    dw[v] = _mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(t.ws + 8 * v)));
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r) {
    const __m256 dx = _mm256_set1_ps(t.dx(r));
#pragma GCC unroll 2
    for (int v = 0; v < 2; ++v)
      acc[r][v] =
          _mm256_fmadd_ps(_mm256_cvtepi32_ps(isum[r][v]), _mm256_mul_ps(dx, dw[v]), acc[r][v]);
  }
}

__attribute__((always_inline)) inline float tile_fold_avx2(const __m256 (&acc)[3][2]) {
  __m256 s = _mm256_setzero_ps();
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r)
#pragma GCC unroll 2
    for (int v = 0; v < 2; ++v) s = _mm256_add_ps(s, acc[r][v]);
  return _mm256_cvtss_f32(s);
}

// Runs `iters` blocks of the tile: block sums started at -offset * (code sum), the integer part
// block_sums(operands, sums), the canonical update; returns a fold of the accumulators.
template <class BlockSums>
float run_tile_avx2(int64_t iters, int32_t offset, BlockSums block_sums) {
  static const TileOperands operands;
  __m256 acc[3][2];
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r)
#pragma GCC unroll 2
    for (int v = 0; v < 2; ++v) acc[r][v] = _mm256_setzero_ps();
  for (int64_t i = 0; i < iters; ++i) {
    // Opaque to the optimiser: the operands are re-read every block, as the kernel reads them.
    const TileOperands* tp = &operands;
    __asm__("" : "+r"(tp));
    __m256i s[3][2];
    tile_start_avx2(*tp, offset, s);
    block_sums(*tp, s);
    tile_update_avx2(*tp, s, acc);
  }
  return tile_fold_avx2(acc);
}

}  // namespace
#endif

}  // namespace dvr::bench::probe
