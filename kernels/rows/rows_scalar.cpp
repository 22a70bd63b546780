// Row gathers and block transposes (see rows.h): copies only.
#include <algorithm>
#include <cstring>

#include "kernels/rows/rows.h"

namespace dvr {

void gather_rows_scalar(const GatherRowsArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  char* y = static_cast<char*>(a.y);
  const size_t n = static_cast<size_t>(a.row_bytes);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    if (a.src[r])
      std::memcpy(y + r * a.row_bytes, a.src[r], n);
    else
      std::memset(y + r * a.row_bytes, 0, n);
  }
}

void transpose_rows_scalar(const TransposeRowsArgs& a, ThreadSlice ts) {
  const int64_t groups_per_batch = (a.cols + kTransposeColumns - 1) / kTransposeColumns;
  const Range share = split_range(a.batch * groups_per_batch, ts);
  for (int64_t u = share.begin; u < share.end; ++u) {
    const int64_t b = u / groups_per_batch;
    const int64_t c0 = (u % groups_per_batch) * kTransposeColumns;
    const int64_t c1 = std::min(a.cols, c0 + kTransposeColumns);
    const float* x = a.x + b * a.bsx;
    float* y = a.y + b * a.cols * a.rows;
    for (int64_t r = 0; r < a.rows; ++r) {
      const float* src = x + r * a.ldx;
      for (int64_t c = c0; c < c1; ++c) y[c * a.rows + r] = src[c];
    }
  }
}

}  // namespace dvr
