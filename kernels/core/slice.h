#pragma once
// Static work partitioning. Every kernel takes a ThreadSlice and computes only its share of the
// outputs; the share depends on nothing but the problem size, the grain and the thread count, and
// each output element is produced by exactly one thread, so the thread count never changes a result.
#include <algorithm>
#include <cstdint>

namespace dvr {

struct ThreadSlice {
  int ith = 0;  // this thread's index, 0 <= ith < nth
  int nth = 1;  // threads taking part
};

struct Range {
  int64_t begin = 0;
  int64_t end = 0;
  int64_t size() const { return end - begin; }
  bool empty() const { return end <= begin; }
};

// Splits [0, n) into nth contiguous chunks of whole `grain`-sized units (the last unit may be
// short) as evenly as possible; returns chunk ith.
inline Range split_range(int64_t n, ThreadSlice ts, int64_t grain = 1) {
  if (n <= 0 || ts.nth <= 0) return {0, 0};
  const int64_t units = (n + grain - 1) / grain;
  const int64_t base = units / ts.nth;
  const int64_t extra = units % ts.nth;
  const int64_t u0 = ts.ith * base + std::min<int64_t>(ts.ith, extra);
  const int64_t u1 = u0 + base + (ts.ith < extra ? 1 : 0);
  return {std::min(n, u0 * grain), std::min(n, u1 * grain)};
}

}  // namespace dvr
