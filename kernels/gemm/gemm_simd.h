#pragma once
// The SIMD form of gemm_f32.h / gemm_f32_blocked.h, written once and instantiated by
// gemm_f32_avx2.cpp, gemm_f32_avx512.cpp and gemm_f32_neon.cpp (each with its own ISA flags; the
// ISA types live in anonymous namespaces, so every instantiation stays inside its file). It holds
//   - the lane traits of each level (Avx2Lanes, Avx512Lanes, NeonLanes below: the shared float
//     traits of kernels/simd plus the column-tail loads and stores and ReLU), also used by the
//     depthwise convolution;
//   - the blocking loops (gemm_f32_blocked_driver, gemm_f32_matrix_driver) over an ISA type;
//   - the register tile of the levels with lane masks (masked_tile: AVX2, AVX-512).
//
// Exactness: each accumulator lane is one output's chain acc = fma(a[m,k], w[k,n], acc) over k in
// order from +0 (or from the partial sum in C of the previous K blocks), then + the addend, then
// the activation: the order of gemm_f32.h. The lane count W, the tile shape and the blocking only
// decide which outputs are computed together; the arithmetic of a lane never depends on them, so
// every variant is bit-identical to the scalar reference.
//
// The NEON tile (gemm_f32_neon.cpp) is a different algorithm on purpose: NEON has no lane-masked
// loads and stores, so the accumulators meet C through a small buffer, and it multiplies by A
// values taken by lane from vector registers (vfmaq_laneq_f32: four rows of A in one register)
// instead of one broadcast register per row, which leaves room for a 6 x 16 tile in 32 registers.
#include <algorithm>
#include <array>
#include <cstdint>
#include <utility>

#include "kernels/gemm/gemm_f32_blocked.h"
#include "kernels/gemm/gemm_pack_simd.h"
#if defined(__AVX2__)
#include "kernels/simd/vec_avx2.h"
#endif
#if defined(__AVX512F__)
#include "kernels/simd/vec_avx512.h"
#endif
#if defined(__ARM_NEON) && defined(__aarch64__)
#include "kernels/simd/vec_neon.h"
#endif

namespace dvr::gemm_simd {

namespace {

// Lane traits: the float traits of kernels/simd plus
//   kVectorRegs                 vector registers of the level
//   load_cols(p, n)             the first n (1 .. W or more) floats at p; lanes past n read as 0
//   store_cols(p, v, n)         stores the first n (1 .. W or more) lanes of v at p
//   relu(x)                     x > 0 ? x : +0 per lane (NaN and -0 give +0)
// Each header guard is the level's compiler flag, so a file only sees the traits of the levels
// it is compiled for and instantiates only its own.
#if defined(__AVX2__)
struct Avx2Lanes : simd::Avx2 {
  static constexpr int kVectorRegs = 16;
  static __m256i lane_mask(int64_t n) {
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)),
                              _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  }
  static V load_cols(const float* p, int64_t n) {
    return n >= 8 ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, lane_mask(n));
  }
  static void store_cols(float* p, V v, int64_t n) {
    if (n >= 8) {
      _mm256_storeu_ps(p, v);
    } else {
      _mm256_maskstore_ps(p, lane_mask(n), v);
    }
  }
  // max_ps returns its second operand unless x > 0: NaN and -0 give +0.
  static V relu(V x) { return max(x, zero()); }
};
#endif

#if defined(__AVX512F__)
struct Avx512Lanes : simd::Avx512 {
  static constexpr int kVectorRegs = 32;
  static __mmask16 lane_mask(int64_t n) {
    return n >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << n) - 1u);
  }
  static V load_cols(const float* p, int64_t n) {
    return n >= 16 ? _mm512_loadu_ps(p) : _mm512_maskz_loadu_ps(lane_mask(n), p);
  }
  static void store_cols(float* p, V v, int64_t n) {
    if (n >= 16) {
      _mm512_storeu_ps(p, v);
    } else {
      _mm512_mask_storeu_ps(p, lane_mask(n), v);
    }
  }
  // max_ps returns its second operand unless x > 0: NaN and -0 give +0.
  static V relu(V x) { return max(x, zero()); }
};
#endif

#if defined(__ARM_NEON) && defined(__aarch64__)
struct NeonLanes : simd::Neon {
  static constexpr int kVectorRegs = 32;
  static V load_cols(const float* p, int64_t n) {
    if (n >= 4) return vld1q_f32(p);
    float tmp[4] = {0.0f, 0.0f, 0.0f, 0.0f};
    for (int64_t i = 0; i < n; ++i) tmp[i] = p[i];
    return vld1q_f32(tmp);
  }
  static void store_cols(float* p, V v, int64_t n) {
    if (n >= 4) {
      vst1q_f32(p, v);
      return;
    }
    float tmp[4];
    vst1q_f32(tmp, v);
    for (int64_t i = 0; i < n; ++i) p[i] = tmp[i];
  }
  // Compare-and-select: vmaxq_f32 would propagate NaN where the reference gives +0.
  static V relu(V x) { return select(greater(x, zero()), x, zero()); }
};
#endif

}  // namespace

struct GemmTileArgs {
  const float* a;          // lda == 0: packed A, R rows x kc, a[k * R + i]; else a[i * lda + k]
  int64_t lda;             // 0, or the row stride of A read in place (Isa::kDirectA)
  const float* w;          // first panel, at reduction step k0
  int64_t w_panel_stride;  // floats from one panel to the next (K * 16)
  int64_t kc;
  float* c;
  int64_t ldc;
  int64_t cols;      // valid columns from c: 1 .. 16P
  const float* add;  // addend for row 0, column 0 of the tile, or nullptr
  int64_t add_ld;
  bool accumulate;  // continue the chain from the partial sums in c
  bool finish;      // last K block: apply the addend and the activation
  GemmAct act;
};

using GemmTileFn = void (*)(const GemmTileArgs&);

constexpr int64_t kGemmDirectMaxLda = 512;

// An ISA type (the lane traits above plus the tile shapes) provides:
//   kMR          rows of the main register tile; kPanels: its width in 16-column panels
//   kMc, kKc     rows / reduction steps of one packed A block (kMc a multiple of kMR, <= kGemmMc;
//                kKc <= kGemmKc)
//   kMaxPanels   widest tile used anywhere
//   kPrefetchC   whether tiles prefetch the C rows of the next tiles (measured per ISA)
//   kDirectA     whether tiles read an A stored as a matrix in place (GemmTileArgs::lda) instead
//                of a packed copy
//   tail_panels(r)  width of the tile for the r < kMR leftover rows of a block
//   tile<R, P>(const GemmTileArgs&)  one R x 16P output tile over one K block (masked_tile<Isa,
//                R, P>, or the ISA's own)
// and, for masked_tile, kUnrollK: whether the reduction loop is unrolled four times (measured per
// ISA).

// One R x 16P tile over one K block, for levels with lane-masked loads and stores. Each step loads
// the step's weight vectors, broadcasts A[r, k] per row and updates R x 16P / W accumulators.
// Whole-panel tiles (kFull: all but the last of a row) load and store C without masks; A is read
// in place (kDirect: t.lda > 0) or packed (a[k * R + r]).
template <class T, int R, int P, bool kFull, bool kDirect>
void masked_tile_body(const GemmTileArgs& t) {
  using V = typename T::V;
  constexpr int kPanelVecs = static_cast<int>(kGemmNR) / T::W;  // vectors per weight panel
  constexpr int NV = kPanelVecs * P;                            // vectors per row
  // Keep every weight vector of a step in registers when they fit beside the accumulators;
  // otherwise walk the panels one at a time (re-broadcasting A).
  constexpr int G = R * NV + NV + 1 <= T::kVectorRegs ? P : 1;  // panels per weight group
  const int64_t cols = kFull ? kGemmNR * P : t.cols;
  V acc[R][NV];
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r) {
#pragma GCC unroll 16
    for (int v = 0; v < NV; ++v) {
      acc[r][v] = t.accumulate && cols > T::W * v
                      ? T::load_cols(t.c + r * t.ldc + T::W * v, cols - T::W * v)
                      : T::zero();
    }
  }
  const float* a = t.a;
  const int64_t a_row = kDirect ? t.lda : 1, a_step = kDirect ? 1 : R;
  const float* w = t.w;
  const int64_t ws = t.w_panel_stride;
  const int64_t kc = t.kc;
  const auto step = [&]() __attribute__((always_inline)) {
#pragma GCC unroll 4
    for (int g = 0; g < P; g += G) {
      V wv[kPanelVecs * G];
#pragma GCC unroll 4
      for (int p = 0; p < G; ++p) {
#pragma GCC unroll 4
        for (int j = 0; j < kPanelVecs; ++j) {
          wv[kPanelVecs * p + j] = T::load(w + (g + p) * ws + T::W * j);
        }
      }
#pragma GCC unroll 16
      for (int r = 0; r < R; ++r) {
        const V b = T::splat(a[r * a_row]);
#pragma GCC unroll 16
        for (int v = 0; v < kPanelVecs * G; ++v) {
          acc[r][kPanelVecs * g + v] = T::fmadd(b, wv[v], acc[r][kPanelVecs * g + v]);
        }
      }
    }
    a += a_step;
    w += kGemmNR;
  };
  if constexpr (T::kUnrollK) {
#pragma GCC unroll 4
    for (int64_t k = 0; k < kc; ++k) step();
  } else {
    for (int64_t k = 0; k < kc; ++k) step();
  }
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r) {
#pragma GCC unroll 16
    for (int v = 0; v < NV; ++v) {
      const int64_t n = cols - T::W * v;
      if (n <= 0) continue;
      V x = acc[r][v];
      if (t.finish) {
        if (t.add) x = T::add(x, T::load_cols(t.add + r * t.add_ld + T::W * v, n));
        if (t.act == GemmAct::relu) x = T::relu(x);
      }
      T::store_cols(t.c + r * t.ldc + T::W * v, x, n);
    }
  }
}

template <class T, int R, int P>
void masked_tile(const GemmTileArgs& t) {
  const bool full = t.cols == kGemmNR * P;
  if constexpr (T::kDirectA) {
    if (t.lda > 0) {
      full ? masked_tile_body<T, R, P, true, true>(t) : masked_tile_body<T, R, P, false, true>(t);
      return;
    }
  }
  full ? masked_tile_body<T, R, P, true, false>(t) : masked_tile_body<T, R, P, false, false>(t);
}

namespace tiles {

template <class Isa, int R, int P>
constexpr GemmTileFn entry() {
  if constexpr (R >= 1 && P >= 1 &&
                ((R == Isa::kMR && P <= Isa::kPanels) ||
                 (R < Isa::kMR && P <= Isa::tail_panels(R)))) {
    return &Isa::template tile<R, P>;
  } else {
    return nullptr;
  }
}

template <class Isa, int R, size_t... Ps>
constexpr std::array<GemmTileFn, Isa::kMaxPanels + 1> row(std::index_sequence<Ps...>) {
  return {entry<Isa, R, static_cast<int>(Ps)>()...};
}

template <class Isa, size_t... Rs>
constexpr std::array<std::array<GemmTileFn, Isa::kMaxPanels + 1>, Isa::kMR + 1> table(
    std::index_sequence<Rs...>) {
  return {row<Isa, static_cast<int>(Rs)>(std::make_index_sequence<Isa::kMaxPanels + 1>{})...};
}

}  // namespace tiles

// One register tile of a K block: rows [i, i + r) of the packed A block, panels [p, p + np); it
// also prefetches lines [w_line0, w_line1) of the next panel group's weights (w_next).
struct TileJob {
  int r = 0;
  int64_t i = 0, p = 0;
  int np = 0;
  const float* w_next = nullptr;
  int64_t w_line0 = 0, w_line1 = 0;
  int np_next = 0;  // > 0: also prefetch C rows [i, i + r) of panels [p + np, p + np + np_next)
};

// A prefetch the optimiser keeps: a loop whose body only prefetches has no side effects in the
// C++ sense, and GCC deletes such loops (-ffinite-loops).
template <int kLocality>
static inline void prefetch_line(const float* p) {
  __builtin_prefetch(p, 0, kLocality);
  __asm__ volatile("" : : "r"(p));
}

template <class Isa>
void prefetch_c(const GemmF32BlockedArgs& g, int64_t ic, int rows, int64_t i, int64_t p, int np) {
  const int64_t cols = std::min<int64_t>(np * kGemmNR, g.N - p * kGemmNR);
  const float* c = g.C + (ic + i) * g.ldc + p * kGemmNR;
  for (int r = 0; r < rows; ++r) {
    for (int64_t off = 0; off < cols; off += kGemmNR) prefetch_line<3>(c + r * g.ldc + off);
    prefetch_line<3>(c + r * g.ldc + cols - 1);
  }
}

template <class Isa>
void gemm_f32_blocked_driver(const GemmF32BlockedArgs& g, ThreadSlice ts) {
  static constexpr auto kTiles = tiles::table<Isa>(std::make_index_sequence<Isa::kMR + 1>{});
  if (g.M <= 0 || g.N <= 0) return;
  const int64_t panels = (g.N + kGemmNR - 1) / kGemmNR;
  Range rows{0, g.M}, mine{0, panels};  // this thread's rows and weight panels
  if (g.M <= g.N && panels >= ts.nth) {
    mine = split_range(panels, ts, Isa::kPanels);
  } else {
    rows = split_range(g.M, ts, Isa::kMR);
  }
  if (rows.empty() || mine.empty()) return;

  alignas(64) float tile_pack[Isa::kMR * Isa::kKc];
  float* apack = tile_pack;
  int64_t mc_max = Isa::kMR;
  if (g.scratch) {
    apack = g.scratch + ts.ith * gemm_f32_scratch_floats_per_thread(g.M, g.K);
    mc_max = Isa::kMc;
  }
  // A stored as a matrix with short rows is read in place by ISAs whose tiles can (no packing
  // pass); the blocking stays the same. Rows further apart than kGemmDirectMaxLda floats are
  // packed: measured, reading them in place is slower (the block's rows fall on few cache sets
  // and many pages) than the packing pass costs.
  int64_t lda = 0;
  const float* a_direct = Isa::kDirectA ? g.A->in_place(&lda) : nullptr;
  if (lda > kGemmDirectMaxLda) a_direct = nullptr;
  if (a_direct) mc_max = Isa::kMc;
  const int64_t wps = g.K * kGemmNR;

  // The thread's columns are taken kGemmNcPanels at a time, so that the C rows a block of A
  // updates on every K block (mc x 2048 floats, under 2 MiB) stay in cache between K blocks.
  // Measured on the LLM shapes: N = 11008 at 2 threads went from 517 to 466 ms, none slower.
  for (int64_t jc = mine.begin; jc < mine.end; jc += kGemmNcPanels) {
    const Range cols{jc, std::min(jc + kGemmNcPanels, mine.end)};
    for (int64_t ic = rows.begin; ic < rows.end; ic += mc_max) {
      const int64_t mc = std::min(mc_max, rows.end - ic);
      const int64_t m_main = mc / Isa::kMR * Isa::kMR;
      const int tail_rows = static_cast<int>(mc - m_main);
      for (int64_t pc = 0; pc == 0 || pc < g.K; pc += Isa::kKc) {
        const int64_t kc = std::min<int64_t>(Isa::kKc, g.K - pc);
        if (!a_direct) {
          for (int64_t i = 0; i < mc; i += Isa::kMR) {
            g.A->pack(ic + i, static_cast<int>(std::min<int64_t>(Isa::kMR, mc - i)), pc, kc,
                      apack + i * kc);
          }
        }
        GemmTileArgs t;
        t.lda = a_direct ? lda : 0;
        t.w_panel_stride = wps;
        t.kc = kc;
        t.ldc = g.ldc;
        t.add_ld = g.add_ld;
        t.accumulate = pc > 0;
        t.finish = pc + kc >= g.K;
        t.act = g.act;
        // Tiles run one after the other. Each prefetches a slice of the next panel group's weights
        // into L2. The partial sums in C are re-read on every K block, and a thread's C block
        // rarely stays in L2, so where it pays (kPrefetchC) each tile also prefetches its own rows
        // of the next panel group's C (used one panel sweep later) and the next tile's C.
        TileJob pending;
        bool have_pending = false;
        auto run = [&](const TileJob& job, const TileJob* next) {
          if constexpr (Isa::kPrefetchC) {
            if (next) prefetch_c<Isa>(g, ic, next->r, next->i, next->p, next->np);
            if (job.np_next > 0) prefetch_c<Isa>(g, ic, job.r, job.i, job.p + job.np, job.np_next);
          }
          if (job.w_line0 < job.w_line1) {
            // Line l is row l % kc of panel l / kc: one division per tile, not per line.
            int64_t panel = job.w_line0 / kc, k = job.w_line0 - panel * kc;
            for (int64_t l = job.w_line0; l < job.w_line1; ++l) {
              prefetch_line<2>(job.w_next + panel * wps + k * kGemmNR);
              if (++k == kc) {
                k = 0;
                ++panel;
              }
            }
          }
          t.a = a_direct ? a_direct + (ic + job.i) * lda + pc : apack + job.i * kc;
          t.w = g.W_packed + job.p * wps + pc * kGemmNR;
          t.c = g.C + (ic + job.i) * g.ldc + job.p * kGemmNR;
          t.cols = std::min<int64_t>(job.np * kGemmNR, g.N - job.p * kGemmNR);
          t.add = g.add ? g.add + (ic + job.i) * g.add_ld + job.p * kGemmNR : nullptr;
          kTiles[job.r][job.np](t);
        };
        auto submit = [&](const TileJob& job) {
          if (have_pending) run(pending, &job);
          pending = job;
          have_pending = true;
        };
        const int64_t main_tiles = m_main / Isa::kMR;
        for (int64_t p = cols.begin; p < cols.end; p += Isa::kPanels) {
          const int np = static_cast<int>(std::min<int64_t>(Isa::kPanels, cols.end - p));
          const int64_t p_next = p + np;
          const int64_t np_next = std::min<int64_t>(Isa::kPanels, cols.end - p_next);
          const int64_t w_lines = p_next < cols.end ? np_next * kc : 0;
          const int64_t lines_per_tile =
              main_tiles > 0 ? (w_lines + main_tiles - 1) / main_tiles : 0;
          for (int64_t ti = 0; ti < main_tiles; ++ti) {
            TileJob job{Isa::kMR,
                        ti * Isa::kMR,
                        p,
                        np,
                        g.W_packed + p_next * wps + pc * kGemmNR,
                        std::min(w_lines, ti * lines_per_tile),
                        std::min(w_lines, (ti + 1) * lines_per_tile),
                        static_cast<int>(p_next < cols.end ? np_next : 0)};
            submit(job);
          }
        }
        if (tail_rows > 0) {
          const int step = Isa::tail_panels(tail_rows);
          for (int64_t p = cols.begin; p < cols.end; p += step) {
            submit({tail_rows, m_main, p, static_cast<int>(std::min<int64_t>(step, cols.end - p)),
                    nullptr, 0, 0, 0});
          }
        }
        if (have_pending) run(pending, nullptr);
      }
    }
  }
}

// A stored row-major with row stride lda, packed into micro-panels.
template <class Isa>
class GemmMatrixRows final : public GemmF32RowSource {
 public:
  GemmMatrixRows(const float* a, int64_t lda) : a_(a), lda_(lda) {}
  const float* in_place(int64_t* lda) const override {
    *lda = lda_;
    return a_;
  }
  void pack(int64_t row0, int rows, int64_t k0, int64_t kc, float* dst) const override {
    if (rows == Isa::kMR) {
      pack_rows<Isa::kMR>(row0, k0, kc, dst);
      return;
    }
    for (int i = 0; i < rows; ++i) {
      const float* src = a_ + (row0 + i) * lda_ + k0;
      for (int64_t k = 0; k < kc; ++k) dst[k * rows + i] = src[k];
    }
  }

 private:
  template <int R>
  void pack_rows(int64_t row0, int64_t k0, int64_t kc, float* dst) const {
    const float* src = a_ + row0 * lda_ + k0;
    int64_t k = 0;
#if defined(DVR_PACK_TRANSPOSE)
    // Register transposes; the rows past R of the last group re-read row 0 (not stored).
    const float* rows[R + kPackBlock];
    for (int i = 0; i < R + kPackBlock; ++i) rows[i] = src + (i < R ? i : 0) * lda_;
    for (; k + kPackBlock <= kc; k += kPackBlock)
      for (int i0 = 0; i0 < R; i0 += kPackBlock)
        transpose_block(rows + i0, k, dst + k * R + i0, R, std::min(kPackBlock, R - i0));
#endif
    for (; k < kc; ++k) {
      for (int i = 0; i < R; ++i) dst[k * R + i] = src[i * lda_ + k];
    }
  }
  const float* a_;
  int64_t lda_;
};

template <class Isa>
void gemm_f32_matrix_driver(const GemmF32Args& a, ThreadSlice ts) {
  const GemmMatrixRows<Isa> rows(a.A, a.lda);
  GemmF32BlockedArgs g;
  g.M = a.M;
  g.N = a.N;
  g.K = a.K;
  g.A = &rows;
  g.W_packed = a.W_packed;
  g.add = a.bias;
  g.add_ld = 0;
  g.C = a.C;
  g.ldc = a.ldc;
  g.act = a.act;
  g.scratch = a.scratch;
  gemm_f32_blocked_driver<Isa>(g, ts);
}

}  // namespace dvr::gemm_simd
