// Concatenation and nearest upsampling (see layout.h): memcpy of contiguous runs.
#include <algorithm>
#include <cstring>

#include "kernels/layout/layout.h"

namespace dvr {

void concat_scalar(const ConcatArgs& a, ThreadSlice ts) {
  int64_t row_bytes = 0;
  for (int32_t i = 0; i < a.parts; ++i) row_bytes += a.bytes[i];
  if (row_bytes == 0) return;
  const Range share = split_range(a.outer * row_bytes, ts, kConcatGrain);
  if (share.empty()) return;
  char* dst = static_cast<char*>(a.dst);
  for (int64_t o = share.begin / row_bytes; o * row_bytes < share.end; ++o) {
    const int64_t row0 = o * row_bytes;
    int64_t at = 0;  // offset of part i within the row
    for (int32_t i = 0; i < a.parts; ++i) {
      const int64_t b = std::max(share.begin, row0 + at),
                    e = std::min(share.end, row0 + at + a.bytes[i]);
      if (b < e) {
        const char* src = static_cast<const char*>(a.src[i]) + o * a.bytes[i] + (b - row0 - at);
        std::memcpy(dst + b, src, static_cast<size_t>(e - b));
      }
      at += a.bytes[i];
    }
  }
}

void upsample_nearest2x_scalar(const UpsampleNearest2xArgs& a, ThreadSlice ts) {
  const int64_t OH = 2 * a.H, OW = 2 * a.W;
  const Range rows = split_range(a.batch * OH, ts);
  const size_t pixel = static_cast<size_t>(a.C) * sizeof(float);
  for (int64_t r = rows.begin; r < rows.end; ++r) {
    const int64_t b = r / OH, oy = r % OH;
    const float* src = a.x + (b * a.H + oy / 2) * a.W * a.C;
    float* dst = a.y + r * OW * a.C;
    for (int64_t ox = 0; ox < OW; ++ox) std::memcpy(dst + ox * a.C, src + ox / 2 * a.C, pixel);
  }
}

}  // namespace dvr
