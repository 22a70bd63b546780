#include <algorithm>

#include "kernels/msda/msda.h"

namespace dvr {

namespace {

bool camera_sees(const uint8_t* visible, int64_t queries, int32_t anchors, int32_t n, int64_t q) {
  const uint8_t* m = visible + (static_cast<int64_t>(n) * queries + q) * anchors;
  for (int32_t z = 0; z < anchors; ++z) {
    if (m[z]) return true;
  }
  return false;
}

}  // namespace

int64_t msda_camera_pairs_count(int64_t queries, int32_t cameras, int32_t anchors,
                                const uint8_t* visible) {
  int64_t pairs = 0;
  for (int64_t q = 0; q < queries; ++q) {
    for (int32_t n = 0; n < cameras; ++n) pairs += camera_sees(visible, queries, anchors, n, q);
  }
  return pairs;
}

void msda_camera_pairs_build(int64_t queries, int32_t cameras, int32_t anchors,
                             const uint8_t* visible, const float* ref_cam, int32_t* query_begin,
                             int32_t* pair_camera, float* pair_ref) {
  int32_t k = 0;
  query_begin[0] = 0;
  for (int64_t q = 0; q < queries; ++q) {
    for (int32_t n = 0; n < cameras; ++n) {
      if (!camera_sees(visible, queries, anchors, n, q)) continue;
      pair_camera[k] = n;
      const float* src = ref_cam + (static_cast<int64_t>(n) * queries + q) * anchors * 2;
      std::copy(src, src + 2 * anchors, pair_ref + static_cast<int64_t>(k) * anchors * 2);
      ++k;
    }
    query_begin[q + 1] = k;
  }
}

Range msda_cameras_query_range(const MsdaCameraPairs& pairs, ThreadSlice ts) {
  const int64_t Q = pairs.queries;
  if (Q <= 0 || ts.nth <= 0) return {0, 0};
  // Cumulative cost of the queries before q: q + 16 * (pairs before q), increasing in q.
  auto cost_before = [&](int64_t q) { return q + 16 * static_cast<int64_t>(pairs.query_begin[q]); };
  const int64_t total = cost_before(Q);
  auto first_query_at = [&](int64_t share) {
    // The first q in [0, Q] with cost_before(q) >= share.
    int64_t lo = 0, hi = Q;
    while (lo < hi) {
      const int64_t mid = lo + (hi - lo) / 2;
      if (cost_before(mid) >= share)
        hi = mid;
      else
        lo = mid + 1;
    }
    return lo;
  };
  return {first_query_at(total * ts.ith / ts.nth), first_query_at(total * (ts.ith + 1) / ts.nth)};
}

}  // namespace dvr
