#pragma once
// Internal to the SIMD variants of kernels/msda: the order in which they walk the work, and the
// per-sample level constants they vectorise over. Everything here has internal linkage (an unnamed
// namespace), so each ISA file compiles its own copy with its own flags.
//
// An item is a group of heads of one query (msda) or of one (query, camera) pair (msda_cameras);
// items are walked query by query, cameras ascending, heads ascending, which is the canonical
// order of every output's sum. An item's samples j = (h * L + l) * P + p (h counted from the
// group's first head) are contiguous in the locations / offsets and weights.
#include <algorithm>
#include <cstdint>
#include <type_traits>

#include "kernels/core/zeros.h"
#include "kernels/msda/msda.h"

namespace dvr {
namespace {

constexpr int kMaxItemSamples = 256;            // with the tap tables, about 24 KiB of stack
constexpr int kItemPad = kMaxItemSamples + 16;  // whole vectors of up to 16 lanes

// Per-sample level constants of an item.
struct LevelTable {
  alignas(64) float width[kItemPad], height[kItemPad], width_hi[kItemPad], height_hi[kItemPad];
  alignas(64) int32_t width_i[kItemPad], height_i[kItemPad], start[kItemPad];
  alignas(64) int32_t anchor2[kItemPad];   // 2 * (p % anchors), msda_cameras only
  alignas(64) int32_t head_off[kItemPad];  // (j / (L * P)) * head_dim: the sample's head channels
  int per_head = 0;                        // L * P
  int heads_per_item = 0;
  int anchors = 0;  // msda_cameras: pillar anchors per pair; 0 for msda
  int32_t ldv = 0;  // value row stride (rows * ldv < 2^31, msda.h)
};

void fill_level_table(const MsdaLevel* level, int32_t heads, int32_t head_dim, int32_t levels,
                      int32_t points, int32_t anchors, int64_t ldv, LevelTable* t) {
  t->per_head = levels * points;
  t->anchors = anchors;
  t->ldv = static_cast<int32_t>(ldv);
  t->heads_per_item = std::min(heads, kMaxItemSamples / t->per_head);
  const int n = t->heads_per_item * t->per_head;
  for (int j = 0; j < n + 16; ++j) {
    const int jh = j % t->per_head;
    const MsdaLevel& lv = level[j < n ? jh / points : 0];
    t->width[j] = static_cast<float>(lv.width);
    t->height[j] = static_cast<float>(lv.height);
    t->width_hi[j] = static_cast<float>(lv.width) + 1.0f;
    t->height_hi[j] = static_cast<float>(lv.height) + 1.0f;
    t->width_i[j] = lv.width;
    t->height_i[j] = lv.height;
    t->start[j] = static_cast<int32_t>(lv.start);
    t->anchor2[j] = j < n && anchors > 0 ? 2 * ((jh % points) % anchors) : 0;
    t->head_off[j] = j < n ? j / t->per_head * head_dim : 0;
  }
}

// A SIMD variant may point a corner that lies outside the map at kZeros (kernels/core/zeros.h, at
// least 64 floats: the widest head) with the weight -0.0f. fma(-0.0f, +0.0f, acc) = acc + (-0.0f)
// is acc exactly for every acc (+0, -0, NaN and infinities included), so accumulating it is the
// same as skipping the corner, as the canonical order says, and the accumulation needs no branch.
static_assert(kZeroFloats >= 64, "kZeros must cover the widest head");

struct Item {
  const float* loc = nullptr;      // [n][2]: locations (msda) or offsets (msda_cameras)
  const float* weights = nullptr;  // [n]
  const float* ref = nullptr;      // the pair's reference points (msda_cameras) or nullptr
  const float* value = nullptr;    // the first head's channels of pixel row 0 (of the camera)
  float* out = nullptr;            // the first head's outputs
  int heads = 0;
  bool first = true;    // starts the sum (msda: always; msda_cameras: the first camera)
  bool divide = false;  // ends the average (msda_cameras: the last camera)
  float count = 1.0f;   // cameras seeing the query
};

// Head groups of the thread's queries, in order.
struct PlainCursor {
  const MsdaArgs* a;
  int64_t q, q_end, per_head;
  int32_t group, h = 0;
  bool valid() const { return q < q_end; }
  Item item() const {
    Item it;
    const int64_t s0 = (q * a->heads + h) * per_head;
    it.loc = a->locations + 2 * s0;
    it.weights = a->weights + s0;
    it.value = a->value + static_cast<int64_t>(h) * a->head_dim;
    it.out = a->out + q * a->ldo + static_cast<int64_t>(h) * a->head_dim;
    it.heads = std::min(group, a->heads - h);
    return it;
  }
  void advance() {
    h += group;
    if (h >= a->heads) {
      h = 0;
      ++q;
    }
  }
};

// Head groups of the (query, camera) pairs of the thread's queries, in order. Queries no camera
// sees have no items; zero_unseen_rows writes their zeros.
struct CamerasCursor {
  const MsdaCamerasArgs* a;
  int64_t q, q_end, per_head;
  int32_t group, k = 0, h = 0;
  CamerasCursor(const MsdaCamerasArgs* args, Range qs, const LevelTable& lt)
      : a(args), q(qs.begin), q_end(qs.end), per_head(lt.per_head), group(lt.heads_per_item) {
    skip_unseen();
  }
  void skip_unseen() {
    while (q < q_end && a->pairs.query_begin[q] == a->pairs.query_begin[q + 1]) ++q;
    if (q < q_end) k = a->pairs.query_begin[q];
  }
  bool valid() const { return q < q_end; }
  Item item() const {
    const MsdaCameraPairs& pr = a->pairs;
    Item it;
    const int64_t s0 = (q * a->heads + h) * per_head;
    it.loc = a->offsets + 2 * s0;
    it.weights = a->weights + s0;
    it.ref = pr.pair_ref + static_cast<int64_t>(k) * pr.anchors * 2;
    it.value =
        a->value + pr.pair_camera[k] * a->camera_stride + static_cast<int64_t>(h) * a->head_dim;
    it.out = a->out + q * a->ldo + static_cast<int64_t>(h) * a->head_dim;
    it.heads = std::min(group, a->heads - h);
    it.first = k == pr.query_begin[q];
    it.divide = k + 1 == pr.query_begin[q + 1];
    it.count = static_cast<float>(pr.query_begin[q + 1] - pr.query_begin[q]);
    return it;
  }
  void advance() {
    h += group;
    if (h < a->heads) return;
    h = 0;
    if (++k < a->pairs.query_begin[q + 1]) return;
    ++q;
    skip_unseen();
  }
};

void zero_unseen_rows(const MsdaCamerasArgs& a, Range qs) {
  const int64_t row_width = static_cast<int64_t>(a.heads) * a.head_dim;
  for (int64_t q = qs.begin; q < qs.end; ++q) {
    if (a.pairs.query_begin[q] != a.pairs.query_begin[q + 1]) continue;
    for (int64_t c = 0; c < row_width; ++c) a.out[q * a.ldo + c] = 0.0f;
  }
}

// Calls f(std::integral_constant<int, D>{}) with D = 8 * (head_dim / 8) for D = 8, 16, ..., 64
// (nothing otherwise).
template <int D = 8, class F>
void with_head_dim(int32_t head_dim, F&& f) {
  if constexpr (D <= 64) {
    if (head_dim / 8 == D / 8) {
      f(std::integral_constant<int, D>{});
    } else {
      with_head_dim<D + 8>(head_dim, f);
    }
  }
}

}  // namespace
}  // namespace dvr
