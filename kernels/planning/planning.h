#pragma once
// The planning head's small ops after the dense layers, fp32.
//
//   waypoint_pool      p[i, c] = sum_k a[i, k] s[i, k, c]          attention pooling of the BEV
//                      features sampled at the K waypoints of candidate i (a already softmaxed)
//   bev_waypoint_pool  the same with s[i, k, .] the BEV sampled at waypoint k of candidate i
//                      through a bev_sample table (kernels/bev_sample/bev_sample.h), never
//                      stored: the samples of the 8192 x 8 vocabulary waypoints take 64 MiB
//   traj_offset        y[i, t] = (v_x + o_x, v_y + o_y, v_h + tanh(o_h) pi)    v_pred = v + dv
//   scorer_combine     s[i, m] = 0.5 p[i, m, 1] + p[i, m, 2]  (ternary metric: probabilities of
//                      the values {0, 0.5, 1}) or x[i, m] (a score already: sigmoid / as is);
//                      r[i] = sum_m w_m s[i, m]
//   projection_filter  keep[i] = 0 when a waypoint of candidate i, at height ground_z, projects
//                      into the drivable-area camera onto a non-drivable mask pixel, or when any
//                      of its waypoint values is not finite; else 1; informative[i] = 1 when at
//                      least one of its waypoints landed on a mask pixel (the filter judged it)
//   choose_candidate   a candidate is valid when its waypoints, sub-scores and ranking score are
//                      all finite; i* = argmax of r over the valid kept candidates (lowest index on
//                      ties; over every valid candidate when none is kept), its trajectory and
//                      score, the filter counts, the top-k indices and the status; with no valid
//                      candidate: index -1, trajectory and score NaN, status 1 (ARCHITECTURE §11)
//
// Layouts (row-major): a [V][K], s [V * K][C], p [V][C]; v, o, y [V][poses][3] (x, y, heading);
// scorer inputs [V][ld_m] (ld_m = 3 or 1), s [V][metrics], r [V]; keep u8 [V].
//
// Canonical arithmetic (every variant):
//   waypoint_pool      acc = +0; for k = 0 .. K-1: acc = fma(a[i, k], s[i, k, c], acc)
//                      (lanes over c)
//   bev_waypoint_pool  s = +0; for corner j = 0 .. 3 with index >= 0:
//                      s = fma(w_j, bev[index_j, c], s) (bev_sample's chain), then acc as
//                      waypoint_pool: the bits of bev_sample_table followed by waypoint_pool
//   traj_offset        x, y: v + o; heading: v + tanh_f32(o) * kPiF  (kernels/math; lanes over the
//                      flat [V * poses * 3] array, the heading lanes selected bit for bit)
//   scorer_combine     ternary: 0.5f * p1 + p2; r = +0; for m in order: r = r + w_m * s_m (a
//                      multiply and an add, as the reference's sum)
//   projection_filter  in double precision from the f32 waypoint, ground height and camera
//                      (weights/E2E.md): d = p - t; c_j = (R_0j d_0 + R_1j d_1) + R_2j d_2 (R
//                      row-major: c = R^T d); k_i = (K_i0 c_0 + K_i1 c_1) + K_i2 c_2; behind the
//                      camera when c_2 <= 1e-5; u = k_0 / k_2 / width, v = k_1 / k_2 / height;
//                      column = floor(u W_m), row = floor(v H_m); informative when the column is in
//                      [0, W_m) and the row in [0, H_m); drivable where logit > 0 (f32 mask) or
//                      byte != 0 (u8 mask)
//   choose_candidate   i beats j when r_i > r_j; candidates are visited in increasing index and
//                      only a strictly better one replaces the best
//
// Threads: waypoint_pool, bev_waypoint_pool, scorer_combine and projection_filter split the
// candidates, traj_offset splits the flat array (in blocks of 24 values); choose_candidate is one
// reduction over every candidate and runs on thread 0 (the others return).
#include <cstdint>

#include "kernels/bev_sample/bev_sample.h"
#include "kernels/core/slice.h"

namespace dvr {

constexpr float kPiF = 3.14159265358979323846f;
constexpr int kScorerMaxMetrics = 16;
constexpr int64_t kTrajOffsetGrain = 24;

struct WaypointPoolArgs {
  int64_t rows = 0, waypoints = 0, channels = 0;
  const float* a = nullptr;        // [rows][waypoints]
  const float* samples = nullptr;  // [rows * waypoints][channels]
  float* out = nullptr;            // [rows][channels]
};

struct BevWaypointPoolArgs {
  int64_t rows = 0, waypoints = 0, channels = 0;
  const float* a = nullptr;                    // [rows][waypoints]
  const float* bev = nullptr;                  // [cells][channels]
  const BevSampleTableEntry* table = nullptr;  // [rows * waypoints]
  float* out = nullptr;                        // [rows][channels]
};

struct TrajOffsetArgs {
  int64_t values = 0;              // rows * poses * 3
  const float* vocab = nullptr;    // [values]
  const float* offsets = nullptr;  // [values]
  float* out = nullptr;            // [values]
};

enum class ScoreKind : uint8_t { ternary, value };

struct ScorerCombineArgs {
  int64_t rows = 0;
  int32_t metrics = 0;
  const float* in[kScorerMaxMetrics] = {};  // [rows][ld[m]]
  int64_t ld[kScorerMaxMetrics] = {};
  ScoreKind kind[kScorerMaxMetrics] = {};
  const float* weights = nullptr;  // [metrics]
  float* scores = nullptr;         // [rows][metrics]
  float* rank = nullptr;           // [rows]
};

// The drivable-area camera: p_cam = R^T (p_ego - t), pixel = K p_cam, normalised by the native
// image size.
struct FilterCamera {
  float K[9] = {};  // row-major
  float R[9] = {};  // row-major camera-to-ego rotation
  float t[3] = {};  // camera position in the ego frame, m
  float width = 0, height = 0;
};

struct ProjectionFilterArgs {
  int64_t candidates = 0, poses = 0;
  const float* traj = nullptr;  // [candidates][poses][3]
  FilterCamera camera;
  float ground_z = 0.0f;
  int32_t mask_h = 0, mask_w = 0;
  const float* mask_logits = nullptr;  // [mask_h][mask_w], drivable where > 0; or
  const uint8_t* mask = nullptr;       // [mask_h][mask_w], drivable where != 0
  uint8_t* keep = nullptr;             // [candidates]
  uint8_t* informative = nullptr;      // [candidates], optional
};

// choose_candidate's status (ChooseCandidateArgs::status[0]).
enum class ChoiceStatus : int32_t {
  ok = 0,
  no_valid_candidate = 1,  // every candidate has a non-finite waypoint, sub-score or score
};

struct ChooseCandidateArgs {
  int64_t candidates = 0, poses = 0;
  int32_t metrics = 0;
  const float* rank = nullptr;           // [candidates]
  const uint8_t* keep = nullptr;         // [candidates]
  const float* traj = nullptr;           // [candidates][poses][3]
  const float* scores = nullptr;         // [candidates][metrics]
  const uint8_t* informative = nullptr;  // [candidates]
  int32_t topk = 0;
  int32_t* index = nullptr;        // [1]
  float* trajectory = nullptr;     // [poses][3]
  float* score = nullptr;          // [1]
  int32_t* counts = nullptr;       // [2]: valid candidates kept, valid candidates dropped
  int32_t* all_dropped = nullptr;  // [1]: 1 when valid candidates exist and none was kept (then
                                   // every valid one is considered)
  int32_t* topk_index = nullptr;   // [topk], best first; -1 past the number of candidates
  int32_t* status = nullptr;       // [3]: ChoiceStatus, valid candidates, informative candidates
  uint8_t* eligible = nullptr;     // scratch [candidates]: each candidate's validity is judged once
};

using WaypointPoolFn = void (*)(const WaypointPoolArgs& args, ThreadSlice ts);
using BevWaypointPoolFn = void (*)(const BevWaypointPoolArgs& args, ThreadSlice ts);
using TrajOffsetFn = void (*)(const TrajOffsetArgs& args, ThreadSlice ts);
using ScorerCombineFn = void (*)(const ScorerCombineArgs& args, ThreadSlice ts);
using ProjectionFilterFn = void (*)(const ProjectionFilterArgs& args, ThreadSlice ts);
using ChooseCandidateFn = void (*)(const ChooseCandidateArgs& args, ThreadSlice ts);

void waypoint_pool_scalar(const WaypointPoolArgs& args, ThreadSlice ts);
void waypoint_pool_avx2(const WaypointPoolArgs& args, ThreadSlice ts);
void waypoint_pool_neon(const WaypointPoolArgs& args, ThreadSlice ts);

void bev_waypoint_pool_scalar(const BevWaypointPoolArgs& args, ThreadSlice ts);
void bev_waypoint_pool_avx2(const BevWaypointPoolArgs& args, ThreadSlice ts);
void bev_waypoint_pool_neon(const BevWaypointPoolArgs& args, ThreadSlice ts);

void traj_offset_scalar(const TrajOffsetArgs& args, ThreadSlice ts);
void traj_offset_avx2(const TrajOffsetArgs& args, ThreadSlice ts);
void traj_offset_neon(const TrajOffsetArgs& args, ThreadSlice ts);

// Cheap per-candidate work: the scalar reference only.
void scorer_combine_scalar(const ScorerCombineArgs& args, ThreadSlice ts);
void projection_filter_scalar(const ProjectionFilterArgs& args, ThreadSlice ts);
void choose_candidate_scalar(const ChooseCandidateArgs& args, ThreadSlice ts);

}  // namespace dvr
