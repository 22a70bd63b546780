#pragma once
// Multi-scale deformable attention core (MSDeformAttn of Deformable DETR / BEVFormer), fp32.
//
//   out[q, h*D + c] = sum_l sum_p  a[q,h,l,p] * bilinear(value_l[., h*D + c], x, y)
//   x = u[q,h,l,p] * W_l - 0.5,   y = v[q,h,l,p] * H_l - 0.5
//
// (u, v) is the sampling location in normalised [0, 1] image coordinates of level l (MSDeformAttn's
// `sampling_locations`), a the attention weight (already softmaxed by the caller), bilinear with
// align_corners = false and zero padding (kernels/msda/bilinear.h). Two forms:
//   msda          every query samples one set of value maps (BEV self-attention, agent head);
//   msda_cameras  spatial cross-attention: value maps per camera; a query is sampled in every
//                 camera that sees it and the results are averaged over those cameras (0 when
//                 none does).
//
// Value layout (both forms): channel-last, the levels' maps concatenated row after row:
//   value[(start_l + i * W_l + j) * ldv + h * D + c]   pixel (row i, column j) of level l, head h,
//   channel c; start_l is MSDeformAttn's `level_start_index` (normally sum of H_k W_k for k < l),
//   ldv >= heads * D (heads * D when the value projection writes its output contiguously).
//   msda_cameras: camera n's maps start at value + n * camera_stride.
// Head dim D: a multiple of 8 from 8 to 64 (design point 32; the tiny model uses 16).
// Limits: levels <= kMsdaMaxLevels, levels * points <= kMsdaMaxSamplesPerHead, and the value map
// of one camera spans fewer than 2^31 floats (rows * ldv < 2^31; the SIMD variants keep corner
// offsets in 32 bits). The SIMD variants keep per-call tables on the stack (about 24 KiB).
//
// Canonical order (exact profile), per output (q, h) and channel c:
//   acc = +0.0f
//   [msda_cameras: for each camera that sees q, in ascending camera order:]
//   for l = 0 .. L-1, for p = 0 .. P-1:
//     tap = bilinear_tap(x, y, W_l, H_l, scale = a)   (corner weights once per sample, fp32)
//     for corner k = 0 .. 3 that lies inside the map:  acc = fma(tap.w[k], value[corner k], acc)
//   msda: out = acc;  msda_cameras: out = acc / count (count = cameras seeing q; 0 when count = 0)
// with x = fma(u, W_l, -0.5f), y = fma(v, H_l, -0.5f). SIMD lanes run over the D channels, so
// every variant performs the same operations per channel in the same order.
//
// Upstream (not fused here): the sampling offsets and attention logits come from Linear layers
// (kernels/gemm); the weights are the row softmax of kernels/norm over each (query, head)'s L * P
// logits, and the locations are reference point + raw offset / (W_l, H_l) (msda_cameras takes the
// normalised offsets and adds the reference points itself). A fused step for these element-wise
// passes was not added: at full size they move about 75 MB, a few percent of the sampling's time.
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

constexpr int kMsdaMaxLevels = 4;
constexpr int kMsdaMaxSamplesPerHead = 64;  // levels * points

struct MsdaLevel {
  int32_t height = 0, width = 0;
  int64_t start = 0;  // first pixel row of this level in the value map
};

// True when head_dim is one the kernels support.
static inline bool msda_head_dim_supported(int64_t head_dim) {
  return head_dim >= 8 && head_dim <= 64 && head_dim % 8 == 0;
}

struct MsdaArgs {
  int64_t queries = 0;
  int32_t heads = 0, head_dim = 32, levels = 0, points = 0;
  const MsdaLevel* level = nullptr;  // [levels]
  const float* value = nullptr;      // see layout above
  int64_t ldv = 0;
  const float* locations = nullptr;  // [queries][heads][levels][points][2]: (u, v)
  const float* weights = nullptr;    // [queries][heads][levels][points]
  float* out = nullptr;              // [queries][ldo], ldo >= heads * head_dim
  int64_t ldo = 0;
};

using MsdaFn = void (*)(const MsdaArgs& args, ThreadSlice ts);

// Spatial cross-attention over several cameras.
//
// The (query, camera) pairs are fixed by the rig's calibration and computed once at plan time
// (msda_camera_pairs_build) in CSR form, query-major, cameras ascending within a query:
//   pairs of query q:  k in [query_begin[q], query_begin[q + 1])
//   pair_camera[k]     the camera
//   pair_ref[k][z][2]  (u, v) of pillar anchor z of q projected into that camera, normalised
// Point p of any level uses anchor z = p % anchors (BEVFormer splits the points over the anchors
// this way), so the sampling location is
//   (u, v) = pair_ref[k][p % anchors] + offsets[q, h, l, p]     (one fp32 add per coordinate)
// where offsets are the normalised offsets (raw offsets / (W_l, H_l)), the same for every camera,
// as are the attention weights: they come from the query alone. Computing the location in the
// kernel saves writing and reading a per-pair location tensor (pairs * heads * L * P * 2 floats:
// 38 MB at full size) that would be larger than the value maps themselves.
struct MsdaCameraPairs {
  int64_t queries = 0;
  int32_t cameras = 0;
  int32_t anchors = 0;
  const int32_t* query_begin = nullptr;  // [queries + 1], query_begin[0] = 0
  const int32_t* pair_camera = nullptr;  // [pairs]
  const float* pair_ref = nullptr;       // [pairs][anchors][2]
};

struct MsdaCamerasArgs {
  int32_t heads = 0, head_dim = 32, levels = 0, points = 0;
  const MsdaLevel* level = nullptr;  // [levels], the same for every camera
  const float* value = nullptr;      // camera n: value + n * camera_stride, layout above
  int64_t ldv = 0;
  int64_t camera_stride = 0;
  MsdaCameraPairs pairs;
  const float* offsets = nullptr;  // [queries][heads][levels][points][2]: normalised (du, dv)
  const float* weights = nullptr;  // [queries][heads][levels][points]
  float* out = nullptr;            // [queries][ldo]
  int64_t ldo = 0;
};

using MsdaCamerasFn = void (*)(const MsdaCamerasArgs& args, ThreadSlice ts);

// Plan time. visible[n][q][z] != 0 when anchor z of query q projects inside camera n's image;
// ref_cam[n][q][z][2] is that projection in normalised (u, v) (BEVFormer's `bev_mask` and
// `reference_points_cam`). A camera sees a query when it sees any of its anchors; the pair then
// takes the projections of all anchors (those outside sample zeros).
int64_t msda_camera_pairs_count(int64_t queries, int32_t cameras, int32_t anchors,
                                const uint8_t* visible);
// Fills query_begin [queries + 1], pair_camera [pairs] and pair_ref [pairs * anchors * 2].
void msda_camera_pairs_build(int64_t queries, int32_t cameras, int32_t anchors,
                             const uint8_t* visible, const float* ref_cam, int32_t* query_begin,
                             int32_t* pair_camera, float* pair_ref);

// The queries thread ts computes in msda_cameras: contiguous, balanced by pairs (a query costs
// 1 + 16 * its pair count units), a function of the pair table and ts.nth only.
Range msda_cameras_query_range(const MsdaCameraPairs& pairs, ThreadSlice ts);

// Variants. msda splits the queries evenly over threads; every output row belongs to one thread.
void msda_scalar(const MsdaArgs& args, ThreadSlice ts);
void msda_avx2(const MsdaArgs& args, ThreadSlice ts);
void msda_avx512(const MsdaArgs& args, ThreadSlice ts);
void msda_neon(const MsdaArgs& args, ThreadSlice ts);

void msda_cameras_scalar(const MsdaCamerasArgs& args, ThreadSlice ts);
void msda_cameras_avx2(const MsdaCamerasArgs& args, ThreadSlice ts);
void msda_cameras_avx512(const MsdaCamerasArgs& args, ThreadSlice ts);
void msda_cameras_neon(const MsdaCamerasArgs& args, ThreadSlice ts);

}  // namespace dvr
