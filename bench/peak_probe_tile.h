#pragma once
// The L1-resident operands of the qgemm tile ceilings (bench/peak_probes.h), laid out as the
// kernels read them: weight vectors 64 bytes apart within a group, 4 vector columns 512 bytes
// apart (q8_0; the q4_0 probe uses 256); 3 activation records 64 bytes apart (32 codes, then the
// block scale at byte 32 and the code sum at byte 36); 4 x 16 binary16 weight scales. And the
// loop around a probe's integer part (run_tile: the block sums started and the canonical update,
// as in the kernel), written once over the vector types of the 256-bit and 512-bit tiles.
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

// Internal linkage: the including files are compiled for different ISA levels.
namespace {

// The vector types of a tile: F (floats), I (int32 block sums) with kVecs vectors per row; and
// the few operations of the canonical update.
#if defined(__AVX2__)
// 256-bit: 3 rows x 2 vectors (16 columns).
struct TileAvx2 {
  using F = __m256;
  using I = __m256i;
  static constexpr int kVecs = 2;
  static I isplat(int32_t v) { return _mm256_set1_epi32(v); }
  static F zero() { return _mm256_setzero_ps(); }
  static F splat(float v) { return _mm256_set1_ps(v); }
  // The binary16 weight scales of vector v.
  static F scales(const uint16_t* ws, int v) {
    return _mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(ws + 8 * v)));
  }
  static F update(I isum, F dx, F dw, F acc) {
    return _mm256_fmadd_ps(_mm256_cvtepi32_ps(isum), _mm256_mul_ps(dx, dw), acc);
  }
  static F add(F a, F b) { return _mm256_add_ps(a, b); }
  static float first(F v) { return _mm256_cvtss_f32(v); }
};
#endif

#if defined(__AVX512F__)
// 512-bit: 3 rows x 4 vectors (64 columns).
struct TileAvx512 {
  using F = __m512;
  using I = __m512i;
  static constexpr int kVecs = 4;
  static I isplat(int32_t v) { return _mm512_set1_epi32(v); }
  static F zero() { return _mm512_setzero_ps(); }
  static F splat(float v) { return _mm512_set1_ps(v); }
  static F scales(const uint16_t* ws, int v) {
    return _mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(ws + 16 * v)));
  }
  static F update(I isum, F dx, F dw, F acc) {
    return _mm512_fmadd_ps(_mm512_cvtepi32_ps(isum), _mm512_mul_ps(dx, dw), acc);
  }
  static F add(F a, F b) { return _mm512_add_ps(a, b); }
  static float first(F v) { return _mm512_cvtss_f32(v); }
};
#endif

// The tile: block sums started as the kernel starts them, and the canonical update of one block.
template <class P>
__attribute__((always_inline)) inline void tile_start(const TileOperands& t, int32_t offset,
                                                      typename P::I (&isum)[3][P::kVecs]) {
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < P::kVecs; ++v) isum[r][v] = P::isplat(-offset * t.code_sum(r));
}

template <class P>
__attribute__((always_inline)) inline void tile_update(const TileOperands& t,
                                                       const typename P::I (&isum)[3][P::kVecs],
                                                       typename P::F (&acc)[3][P::kVecs]) {
  typename P::F dw[P::kVecs];
#pragma GCC unroll 4
  for (int v = 0; v < P::kVecs; ++v) dw[v] = P::scales(t.ws, v);
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r) {
    const typename P::F dx = P::splat(t.dx(r));
#pragma GCC unroll 4
    for (int v = 0; v < P::kVecs; ++v) acc[r][v] = P::update(isum[r][v], dx, dw[v], acc[r][v]);
  }
}

template <class P>
__attribute__((always_inline)) inline float tile_fold(const typename P::F (&acc)[3][P::kVecs]) {
  typename P::F s = P::zero();
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < P::kVecs; ++v) s = P::add(s, acc[r][v]);
  return P::first(s);
}

// Runs `iters` blocks of the tile: block sums started at -offset * (code sum), the integer part
// block_sums(operands, sums), the canonical update; returns a fold of the accumulators.
template <class P, class BlockSums>
float run_tile(int64_t iters, int32_t offset, BlockSums block_sums) {
  static const TileOperands operands;
  typename P::F acc[3][P::kVecs];
#pragma GCC unroll 3
  for (int r = 0; r < 3; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < P::kVecs; ++v) acc[r][v] = P::zero();
  for (int64_t i = 0; i < iters; ++i) {
    // Opaque to the optimiser: the operands are re-read every block, as the kernel reads them.
    const TileOperands* tp = &operands;
    __asm__("" : "+r"(tp));
    typename P::I s[3][P::kVecs];
    tile_start<P>(*tp, offset, s);
    block_sums(*tp, s);
    tile_update<P>(*tp, s, acc);
  }
  return tile_fold<P>(acc);
}

}  // namespace

}  // namespace dvr::bench::probe
