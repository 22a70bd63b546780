#pragma once
// Row data movement for the VLA branch: assembling the LLM's input sequence from embedding rows,
// visual tokens and learned queries, picking rows that depend on the navigation command, and
// turning CLIP features over to the token axis for the driving adapter. Results are copies of
// input bytes, so the scalar reference is the only variant and it is exact.
//
//   gather_rows     y[r, .] = src[r][0 .. row_bytes)  for r < rows; a null src[r] gives a zero row
//   transpose_rows  y[b, c, r] = x[b * bsx + r * ldx + c]   for b < batch, c < cols, r < rows
//
// Layouts: gather_rows takes one source pointer per output row (fixed when the plan is bound; the
// rows may come from different tensors) and writes rows of row_bytes bytes contiguously.
// transpose_rows reads, per batch entry, a rows x cols block of floats with row stride ldx and
// batch stride bsx (so a leading class-token row can be skipped by offsetting x) and writes the
// block transposed, [batch][cols][rows], contiguously.
//
// Threads: gather_rows splits the rows; transpose_rows splits the output rows (b, c) in groups of
// kTransposeColumns, each thread reading kTransposeColumns consecutive floats of every source row.
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int64_t kTransposeColumns = 16;

struct GatherRowsArgs {
  int64_t rows = 0, row_bytes = 0;
  const void* const* src = nullptr;  // [rows] row pointers (nullptr: a zero row)
  void* y = nullptr;                 // [rows][row_bytes]
};

struct TransposeRowsArgs {
  int64_t batch = 1, rows = 0, cols = 0;
  const float* x = nullptr;
  int64_t ldx = 0;  // floats between consecutive rows of a block
  int64_t bsx = 0;  // floats between consecutive batch entries
  float* y = nullptr;  // [batch][cols][rows]
};

using GatherRowsFn = void (*)(const GatherRowsArgs& args, ThreadSlice ts);
using TransposeRowsFn = void (*)(const TransposeRowsArgs& args, ThreadSlice ts);

void gather_rows_scalar(const GatherRowsArgs& args, ThreadSlice ts);
void transpose_rows_scalar(const TransposeRowsArgs& args, ThreadSlice ts);

}  // namespace dvr
