#pragma once
// Internal to kernels/qgemm: the walk every SIMD variant shares. A variant supplies one register
// tile (rows x vectors of columns, over all of K); this file cuts a slice's work units into such
// tiles. Each output element is computed by one tile call in the canonical order of qgemm.h.
#include <array>
#include <cstdint>
#include <cstring>
#include <utility>

#include "kernels/qgemm/qgemm.h"

namespace dvr::qgemm_detail {

constexpr int kMaxTileVectors = 8;
// One register tile: rows [0, mr) x columns [0, ncols), the whole K.
struct Tile {
  const uint8_t* x = nullptr;  // activation record of the tile's first row
  int64_t x_stride = 0;        // bytes between records
  int64_t K = 0;
  const uint8_t* wq[kMaxTileVectors] = {};  // codes of vector v at block 0, column offset applied
  const uint8_t* ws[kMaxTileVectors] = {};  // fp16 scales of vector v at block 0
  const float* bias = nullptr;              // at the tile's first column, or nullptr
  float* y = nullptr;                       // at the tile's (row 0, column 0)
  int64_t ldy = 0;
  int ncols = 0;  // valid columns
};

using TileFn = void (*)(const Tile&);

// Rounds |y| <= 2^22 to the nearest integer, ties to even: adding 1.5 * 2^23 leaves the integer
// part in the low mantissa bits (the addition itself rounds to nearest even).
inline int32_t round_half_even_small(float y) {
  const float t = y + 12582912.0f;
  int32_t bits;
  std::memcpy(&bits, &t, sizeof bits);
  return bits - 0x4B400000;
}

template <class P, int MR, int NV>
void tile_entry(const Tile& t) {
  P::template tile<MR, NV>(t);
}

template <class P, size_t... I>
constexpr std::array<TileFn, sizeof...(I)> make_tile_table(std::index_sequence<I...>) {
  return {{&tile_entry<P, static_cast<int>(I) / P::kNV + 1, static_cast<int>(I) % P::kNV + 1>...}};
}

template <class P, size_t... I>
constexpr std::array<TileFn, sizeof...(I)> make_gemv_table(std::index_sequence<I...>) {
  return {{&tile_entry<P, 1, static_cast<int>(I) + 1>...}};
}

// Policy P provides: kType (QWeightType), kVecCols (columns per vector: 4, 8 or 16, dividing
// 16), kMR and kNV (largest prefill tile), kGemvNV (vectors per tile for single-row units) and
// template <int MR, int NV> static void tile(const Tile&).
//
// Cache use (unit order: qgemm.h): one column block's weights (4 panels, 278 KB of q8_0 at
// K = 4096) stay in L2 while the row tiles of a row group pass over them; the group's activations
// (384 rows, 1.9 MB at K = 4096) stay in L3 while the column blocks pass. Hardware prefetch
// follows the weight panels and activation rows (software prefetch measured no gain).

template <class P>
void run_tiles(const QGemmArgs& a, ThreadSlice ts) {
  static_assert(P::kNV <= kMaxTileVectors && P::kGemvNV <= kMaxTileVectors, "tile too wide");
  static constexpr auto prefill = make_tile_table<P>(std::make_index_sequence<P::kMR * P::kNV>());
  static constexpr auto gemv = make_gemv_table<P>(std::make_index_sequence<P::kGemvNV>());
  const int64_t panel_bytes = qgemm_panel_bytes(P::kType, a.K);
  const int64_t scales_offset = qgemm_panel_scales_offset(P::kType, a.K);
  const Range mine = qgemm_unit_range(a.M, a.N, ts);

  Tile t;
  t.x_stride = q8_rows_stride(a.K);
  t.K = a.K;
  t.ldy = a.ldy;
  for (int64_t u = mine.begin; u < mine.end; ++u) {
    const QGemmUnit unit = qgemm_unit(a.M, a.N, u);
    const int64_t r0 = unit.r0, r1 = unit.r1, c0 = unit.c0, c1 = unit.c1;
    const bool single_row = r1 - r0 == 1;
    const int64_t tile_cols = (single_row ? P::kGemvNV : P::kNV) * P::kVecCols;
    for (int64_t n = c0; n < c1; n += tile_cols) {
      t.ncols = static_cast<int>(c1 - n < tile_cols ? c1 - n : tile_cols);
      const int nv = (t.ncols + P::kVecCols - 1) / P::kVecCols;
      for (int v = 0; v < nv; ++v) {
        const int64_t col = n + v * P::kVecCols;
        const uint8_t* panel = a.w + (col / kQPanelCols) * panel_bytes;
        t.wq[v] = panel + (col % kQPanelCols) * 4;
        t.ws[v] = panel + scales_offset + (col % kQPanelCols) * 2;
      }
      t.bias = a.bias ? a.bias + n : nullptr;
      for (int64_t m = r0; m < r1; m += P::kMR) {
        const int mr = static_cast<int>(r1 - m < P::kMR ? r1 - m : P::kMR);
        t.x = a.x + m * t.x_stride;
        t.y = a.y + m * a.ldy + n;
        if (single_row)
          gemv[nv - 1](t);
        else
          prefill[(mr - 1) * P::kNV + (nv - 1)](t);
      }
    }
  }
}

}  // namespace dvr::qgemm_detail
