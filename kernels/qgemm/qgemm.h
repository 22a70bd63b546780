#pragma once
// Quantised GEMM / GEMV for the LLM linear layers: 8-bit activations times 8-bit (q8_0) or 4-bit
// (q4_0) weights, quantised in blocks of 32 along K.
//
//   y[m, n] = sum_b  isum(m, n, b) * (d_x[m, b] * d_w[n, b])  +  bias[n]
//   isum(m, n, b) = sum_{k in block b} q_x[m, k] * q_w[n, k]            (exact, int32)
//
// Two ops run in sequence, each its own graph node:
//   quantize_q8_rows: fp32 activation rows (M x K) -> q8 activation rows (layout below);
//   qgemm_q8_0 / qgemm_q4_0: q8 activation rows x packed weights -> fp32 y (M x N).
// K must be a multiple of 32 (every LLaMA-7B dimension is); M and N are arbitrary.
//
// ## Canonical arithmetic (exact profile; every variant, every thread count)
//
// Activation quantiser, per row m and block b of 32 values x[0..31]:
//   amax = max_i |x_i|                                    (exact)
//   d    = amax / 127.0f                                  (one IEEE division)
//   if d == 0:  q_i = 0 for all i                         (also covers amax = 0 and underflow)
//   else:       y_i = clamp(x_i / d, -127, 127)           (IEEE division, then clamp in float)
//               q_i = round_half_to_even(y_i)             (exact: |y_i| <= 127)
//   s = sum_i q_i                                         (int32; used by u8 x s8 dot products)
// So q is in [-127, 127], never -128. Inputs must be finite: a NaN or infinity yields codes in
// [-127, 127] but which ones is not specified across ISAs. The IEEE default rounding mode
// (round to nearest even) is assumed throughout, as everywhere in the runtime.
//
// GEMM, per output (m, n):
//   acc = +0.0f
//   for b = 0, 1, ..., K/32 - 1 (in this order):
//     acc = fma((float)isum(m, n, b), d_x[m, b] * d_w[n, b], acc)
//   y[m, n] = bias ? acc + bias[n] : acc
// where d_w[n, b] is the fp16 weight scale widened to fp32 (exact) and the product of the two
// scales is one fp32 multiplication. |isum| <= 32 * 127 * 127 < 2^24, so (float)isum is exact.
// Every output element is one sequential chain over b: SIMD lanes run over n (or over any set of
// (m, n) pairs) with no horizontal float reduction, and blocking over M, N or K never changes a
// result. Integer sums may be formed in any order and with any offset trick (they are exact): the
// u8 x s8 paths (vpmaddubsw, vpdpbusd) feed unsigned weights w + c (c = 128 for q8_0 via
// xor 0x80, c = 8 for q4_0, which is how the nibbles are stored) and start the block sum at
// -c * s[m, b].
//
// ## q8 activation rows (written by quantize_q8_rows, read by qgemm_*)
//
// M records of q8_rows_stride(K) bytes, record m at byte m * q8_rows_stride(K):
//   [0, K)                 int8  q[k]                        (row-major codes)
//   [K, K + 4 nb)          float d[b]                         (scale of block b; nb = K / 32)
//   [K + 4 nb, K + 8 nb)   int32 s[b]                         (sum of the 32 codes of block b)
//   then zero padding up to the stride, a multiple of 64.
// The buffer is planner scratch of quantize_q8_rows_bytes(M, K) bytes, 64-byte aligned.
//
// ## Packed weight layouts q8_0_x16 and q4_0_x16 (written by the exporter, mmapped as is)
//
// A weight W is the PyTorch Linear weight, N x K (out_features x in_features). Output columns are
// grouped in panels of R = 16 (kQPanelCols): panel p holds columns n = 16p + j, j = 0..15; columns
// n >= N are padding (codes 0, scales +0). Panels follow each other, each panel_bytes long
// (qgemm_panel_bytes), so the tensor is ceil(N / 16) * panel_bytes bytes; every panel starts at a
// multiple of 64 when the tensor does. Inside a panel (nb = K / 32 blocks, all offsets in bytes):
//
// q8_0_x16: codes [0, 512 nb), then fp16 scales [512 nb, 512 nb + 32 nb), then zero padding to a
//   multiple of 64. Codes are in [-127, 127]: -128 never occurs (the quantiser cannot produce it,
//   and the vpmaddubsw sign trick below relies on it), so a tensor holding it is invalid.
//     codes  at 512 b + 64 g + 4 j + i :  int8 q[16p + j][32 b + 4 g + i]   (g = 0..7, i = 0..3)
//     scale  at 512 nb + 32 b + 2 j    :  fp16 d[16p + j][b]  (little-endian IEEE binary16)
//   One 64-byte row (b, g) holds 4 consecutive k for each of the 16 columns: a 512-bit load feeds
//   16 int32 lanes of vpdpbusd, a 256-bit load 8 lanes, a 128-bit load 4 lanes of sdot, and two
//   128-bit rows zipped on 32 bits give the 2 x 8 operand of smmla.
//
// q4_0_x16: codes [0, 256 nb), then fp16 scales [256 nb, 256 nb + 32 nb), zero padding to 64.
//     byte   at 256 b + 64 c + 4 j + i  (c = 0..3, i = 0..3):
//       low nibble  = q[16p + j][32 b + 4 c + i]      + 8
//       high nibble = q[16p + j][32 b + 16 + 4 c + i] + 8
//     scale  at 256 nb + 32 b + 2 j    :  fp16 d[16p + j][b]
//   Masking a 64-byte row with 0x0f gives group g = c, shifting it right by 4 gives group g = c +
//   4, each in the q8_0_x16 order, as unsigned codes q + 8 in [0, 15]. Byte (c, j, i) is byte 4c +
//   i of the column's ggml Q4_0 block (low nibble k, high nibble k + 16), so converting a GGUF Q4_0
//   tensor is a byte shuffle.
//
// Weight quantiser (qgemm_pack_*), per column n and block b of 32 values w[0..31]:
//   q8_0: amax = max_i |w_i|; d16 = fp16(min(amax / 127, 65504));
//         q_i = clamp(round_half_to_even(w_i / d), -127, 127) with d = fp32(d16), q = 0 if d = 0.
//   q4_0: m = the w_i of largest magnitude (the first in k order on ties);
//         d16 = fp16(clamp(m / -8, -65504, 65504)); q_i = clamp(round_half_to_even(w_i / d), -8, 7)
//         with d = fp32(d16), q = 0 if d = 0 (then d16 = +0). The largest value maps to -8.
//   fp16() rounds to nearest even (fp16_from_fp32 below, bit-exact with F16C vcvtps2ph and
//   NEON fcvtn). Dividing by the stored scale puts each code nearest to w for the scale that is
//   actually used.
//
// ## Variants (each bit-identical to the scalar reference)
//
//   scalar        one element at a time, straight from the layouts (qgemm_scalar.cpp)
//   avx2          vpmaddubsw + vpmaddwd; register tile 3 rows x 16 columns (qgemm_avx2_tiles.h)
//   avx2_vnni     256-bit vpdpbusd; 3 x 16
//   avx512        512-bit vpdpbusd; 3 x 64 (qgemm_avx512.cpp)
//   neon          vmull + vpadal; 4 x 4 (qgemm_neon_tiles.h)
//   neon_dotprod  sdot by element; 4 x 8
//   neon_i8mm     smmla on row pairs x column pairs; 4 x 8 (qgemm_neon_i8mm.cpp)
// Units of a single row (GEMV) use a 1-row tile of 64 (AVX-512), 32 (AVX2) or 16 (NEON) columns
// that streams the panels side by side; that path is bound by memory bandwidth.
//
// ## Threads
//
// The output is cut into work units of up to kQGemmRowBlock (96) rows x kQGemmColBlock (64)
// columns. Rows form groups of kQGemmRowGroup (384); inside a group units are numbered column
// block major (the group's row blocks of columns [0, 64), then of [64, 128), ...), groups follow
// each other (qgemm_unit). A ThreadSlice takes a contiguous range of units of about equal work
// (qgemm_unit_range). Every output element belongs to one unit; the numbering only decides what
// stays in cache: a column block's weights while the group's rows pass over them, a group's
// activations while every column block passes.
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int64_t kQBlock = 32;          // K values per quantisation block
constexpr int64_t kQPanelCols = 16;      // R: output columns interleaved in one weight panel
constexpr int64_t kQGemmColBlock = 64;   // columns per work unit (4 panels)
constexpr int64_t kQGemmRowBlock = 96;   // rows per work unit
constexpr int64_t kQGemmRowGroup = 384;  // rows whose units run column block by column block

enum class QWeightType : uint8_t { q8_0, q4_0 };

// Layout name stored in the model file: "q8_0_x16" or "q4_0_x16".
inline const char* qweight_layout_name(QWeightType t) {
  return t == QWeightType::q8_0 ? "q8_0_x16" : "q4_0_x16";
}

// ---- q8 activation rows ----

inline int64_t q8_rows_stride(int64_t K) {
  const int64_t bytes = K + 8 * (K / kQBlock);
  return (bytes + 63) / 64 * 64;
}
inline int64_t quantize_q8_rows_bytes(int64_t M, int64_t K) { return M * q8_rows_stride(K); }
inline const int8_t* q8_row_codes(const uint8_t* rows, int64_t K, int64_t m) {
  return reinterpret_cast<const int8_t*>(rows + m * q8_rows_stride(K));
}
// Field accessors (reference and tests).
inline float q8_row_scale(const uint8_t* rows, int64_t K, int64_t m, int64_t b) {
  float d;
  std::memcpy(&d, rows + m * q8_rows_stride(K) + K + 4 * b, sizeof d);
  return d;
}
inline int32_t q8_row_sum(const uint8_t* rows, int64_t K, int64_t m, int64_t b) {
  int32_t s;
  std::memcpy(&s, rows + m * q8_rows_stride(K) + K + 4 * (K / kQBlock) + 4 * b, sizeof s);
  return s;
}

struct QuantizeQ8RowsArgs {
  int64_t M = 0, K = 0;
  const float* x = nullptr;  // M x K, row stride ldx floats
  int64_t ldx = 0;
  uint8_t* out = nullptr;  // quantize_q8_rows_bytes(M, K) bytes, 64-byte aligned
};

using QuantizeQ8RowsFn = void (*)(const QuantizeQ8RowsArgs& args, ThreadSlice ts);

// Threads split the rows; every variant writes identical bytes (padding included).
void quantize_q8_rows_scalar(const QuantizeQ8RowsArgs& args, ThreadSlice ts);
void quantize_q8_rows_avx2(const QuantizeQ8RowsArgs& args, ThreadSlice ts);
void quantize_q8_rows_neon(const QuantizeQ8RowsArgs& args, ThreadSlice ts);

// Reference / tests: x[m, k] = q[m, k] * d[m, k / 32].
void dequantize_q8_rows(const uint8_t* rows, int64_t M, int64_t K, float* x, int64_t ldx);

// ---- packed weights ----

inline int64_t qgemm_panel_bytes(QWeightType t, int64_t K) {
  const int64_t nb = K / kQBlock;
  const int64_t codes = (t == QWeightType::q8_0 ? 512 : 256) * nb;
  return (codes + 32 * nb + 63) / 64 * 64;
}
inline int64_t qgemm_panel_count(int64_t N) { return (N + kQPanelCols - 1) / kQPanelCols; }
inline int64_t qgemm_packed_bytes(QWeightType t, int64_t N, int64_t K) {
  return qgemm_panel_count(N) * qgemm_panel_bytes(t, K);
}
// Offset of the fp16 scales inside a panel.
inline int64_t qgemm_panel_scales_offset(QWeightType t, int64_t K) {
  return (t == QWeightType::q8_0 ? 512 : 256) * (K / kQBlock);
}

// Quantises and packs a row-major N x K fp32 weight (PyTorch Linear layout) into `out`
// (qgemm_packed_bytes bytes). K must be a multiple of 32.
void qgemm_pack_q8_0(const float* W_nk, int64_t N, int64_t K, uint8_t* out);
void qgemm_pack_q4_0(const float* W_nk, int64_t N, int64_t K, uint8_t* out);
// Reference / tests: the fp32 weight the packed tensor stands for, W[n, k] = q * d (N x K).
void qgemm_dequantize_weights(QWeightType t, const uint8_t* packed, int64_t N, int64_t K,
                              float* W_nk);

// ---- fp16 scales ----

// fp32 -> IEEE binary16, round to nearest even; overflow gives infinity, NaN stays NaN.
uint16_t fp16_from_fp32(float f);
// IEEE binary16 -> fp32 (exact for every value).
inline float fp32_from_fp16(uint16_t h) {
  const uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1fu;
  uint32_t mant = h & 0x3ffu;
  uint32_t bits;
  if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (mant << 13);
  } else if (exp != 0) {
    bits = sign | ((exp + 112) << 23) | (mant << 13);
  } else if (mant == 0) {
    bits = sign;
  } else {
    // Subnormal: normalise the mantissa.
    uint32_t e = 113;
    while ((mant & 0x400u) == 0) {
      mant <<= 1;
      --e;
    }
    bits = sign | (e << 23) | ((mant & 0x3ffu) << 13);
  }
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

// ---- GEMM ----

struct QGemmArgs {
  int64_t M = 0, N = 0, K = 0;
  const uint8_t* x = nullptr;   // q8 activation rows (quantize_q8_rows output for M x K)
  const uint8_t* w = nullptr;   // packed weights, q8_0_x16 or q4_0_x16 for N x K, 64-byte aligned
  const float* bias = nullptr;  // N values or nullptr
  float* y = nullptr;           // M x N, row stride ldy floats
  int64_t ldy = 0;
};

using QGemmFn = void (*)(const QGemmArgs& args, ThreadSlice ts);

// Work unit u: rows [r0, r1) x columns [c0, c1) of y.
struct QGemmUnit {
  int64_t r0 = 0, r1 = 0, c0 = 0, c1 = 0;
};
inline int64_t qgemm_col_blocks(int64_t N) { return (N + kQGemmColBlock - 1) / kQGemmColBlock; }
inline int64_t qgemm_unit_count(int64_t M, int64_t N) {
  return (M + kQGemmRowBlock - 1) / kQGemmRowBlock * qgemm_col_blocks(N);
}
// Where unit u lies: its row group (every earlier group is full), the group's rows (<= 0 past
// the last group), and its column block and row block within the group.
struct QGemmUnitPlace {
  int64_t group = 0, group_rows = 0, col_block = 0, row_block = 0;
};
inline QGemmUnitPlace qgemm_unit_place(int64_t M, int64_t N, int64_t u) {
  constexpr int64_t kGroupBlocks = kQGemmRowGroup / kQGemmRowBlock;
  const int64_t col_blocks = qgemm_col_blocks(N);
  QGemmUnitPlace p;
  p.group = u / (kGroupBlocks * col_blocks);
  const int64_t local = u - p.group * kGroupBlocks * col_blocks;
  const int64_t rest = M - p.group * kQGemmRowGroup;
  p.group_rows = rest < kQGemmRowGroup ? rest : kQGemmRowGroup;
  const int64_t group_blocks =
      p.group_rows > 0 ? (p.group_rows + kQGemmRowBlock - 1) / kQGemmRowBlock : 1;
  p.col_block = local / group_blocks;
  p.row_block = local - p.col_block * group_blocks;
  return p;
}
inline QGemmUnit qgemm_unit(int64_t M, int64_t N, int64_t u) {
  const QGemmUnitPlace p = qgemm_unit_place(M, N, u);
  QGemmUnit r;
  r.r0 = p.group * kQGemmRowGroup + p.row_block * kQGemmRowBlock;
  r.r1 = r.r0 + kQGemmRowBlock < M ? r.r0 + kQGemmRowBlock : M;
  r.c0 = p.col_block * kQGemmColBlock;
  r.c1 = r.c0 + kQGemmColBlock < N ? r.c0 + kQGemmColBlock : N;
  return r;
}
// Output elements in units [0, u): full row groups, then the column blocks of u's group before
// u's (each of the group's rows x 64, only the last column block is narrower), then u's row
// blocks before it in its column block.
inline int64_t qgemm_units_work(int64_t M, int64_t N, int64_t u) {
  const QGemmUnitPlace p = qgemm_unit_place(M, N, u);
  if (p.group_rows <= 0) return M * N;
  const int64_t c0 = p.col_block * kQGemmColBlock < N ? p.col_block * kQGemmColBlock : N;
  const int64_t width = N - c0 < kQGemmColBlock ? N - c0 : kQGemmColBlock;
  return p.group * kQGemmRowGroup * N + p.group_rows * c0 + p.row_block * kQGemmRowBlock * width;
}
// Range of unit indices this slice computes: contiguous, cut at the first unit by which ith / nth
// of the output elements are done, so slices get equal work also when the last row group, row
// block or column block is short (M = 1100 split by unit count gave one thread 10 % more rows).
inline Range qgemm_unit_range(int64_t M, int64_t N, ThreadSlice ts) {
  const int64_t count = qgemm_unit_count(M, N);
  const int64_t total = M * N;
  auto cut = [&](int64_t i) {
    if (i <= 0) return int64_t{0};
    if (i >= ts.nth) return count;
    int64_t lo = 0, hi = count;  // the first u with work(u) * nth >= total * i lies in [lo, hi]
    while (lo < hi) {
      const int64_t mid = lo + (hi - lo) / 2;
      if (qgemm_units_work(M, N, mid) * ts.nth >= total * i)
        hi = mid;
      else
        lo = mid + 1;
    }
    return lo;
  };
  return {cut(ts.ith), cut(ts.ith + 1)};
}

void qgemm_q8_0_scalar(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q8_0_avx2(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q8_0_avx2_vnni(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q8_0_avx512(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q8_0_neon(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q8_0_neon_dotprod(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q8_0_neon_i8mm(const QGemmArgs& args, ThreadSlice ts);

void qgemm_q4_0_scalar(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q4_0_avx2(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q4_0_avx2_vnni(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q4_0_avx512(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q4_0_neon(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q4_0_neon_dotprod(const QGemmArgs& args, ThreadSlice ts);
void qgemm_q4_0_neon_i8mm(const QGemmArgs& args, ThreadSlice ts);

}  // namespace dvr
