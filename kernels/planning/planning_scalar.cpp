// Reference planning-head ops (see planning.h).
#include <cmath>
#include <limits>

#include "kernels/math/math_scalar.h"
#include "kernels/planning/planning.h"

namespace dvr {

void waypoint_pool_scalar(const WaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * a.waypoints;
    const float* s = a.samples + i * a.waypoints * a.channels;
    float* out = a.out + i * a.channels;
    for (int64_t c = 0; c < a.channels; ++c) {
      float acc = 0.0f;
      for (int64_t k = 0; k < a.waypoints; ++k) acc = std::fma(w[k], s[k * a.channels + c], acc);
      out[c] = acc;
    }
  }
}

void bev_waypoint_pool_scalar(const BevWaypointPoolArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  const int64_t C = a.channels;
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    const float* w = a.a + i * a.waypoints;
    float* out = a.out + i * C;
    for (int64_t c = 0; c < C; ++c) {
      float acc = 0.0f;
      for (int64_t k = 0; k < a.waypoints; ++k) {
        const BevSampleTableEntry& e = a.table[i * a.waypoints + k];
        float s = 0.0f;
        for (int j = 0; j < 4; ++j) {
          if (e.index[j] >= 0)
            s = std::fma(e.weight[j], a.bev[static_cast<int64_t>(e.index[j]) * C + c], s);
        }
        acc = std::fma(w[k], s, acc);
      }
      out[c] = acc;
    }
  }
}

void traj_offset_scalar(const TrajOffsetArgs& a, ThreadSlice ts) {
  const Range r = split_range(a.values, ts, kTrajOffsetGrain);
  for (int64_t j = r.begin; j < r.end; ++j) {
    const float o = j % 3 == 2 ? math::tanh_f32(a.offsets[j]) * kPiF : a.offsets[j];
    a.out[j] = a.vocab[j] + o;
  }
}

void scorer_combine_scalar(const ScorerCombineArgs& a, ThreadSlice ts) {
  const Range rows = split_range(a.rows, ts);
  for (int64_t i = rows.begin; i < rows.end; ++i) {
    float r = 0.0f;
    for (int32_t m = 0; m < a.metrics; ++m) {
      const float* x = a.in[m] + i * a.ld[m];
      const float s = a.kind[m] == ScoreKind::ternary ? 0.5f * x[1] + x[2] : x[0];
      a.scores[i * a.metrics + m] = s;
      r = r + a.weights[m] * s;
    }
    a.rank[i] = r;
  }
}

namespace {

// True when the ego point p lands on a pixel of the mask; sets *drivable.
bool project_to_mask(const ProjectionFilterArgs& a, const double p[3], bool* drivable) {
  const FilterCamera& cam = a.camera;
  const double d[3] = {p[0] - cam.t[0], p[1] - cam.t[1], p[2] - cam.t[2]};
  double c[3], k[3];
  for (int j = 0; j < 3; ++j)
    c[j] = (static_cast<double>(cam.R[j]) * d[0] + static_cast<double>(cam.R[3 + j]) * d[1]) +
           static_cast<double>(cam.R[6 + j]) * d[2];
  if (!(c[2] > 1e-5)) return false;
  for (int i = 0; i < 3; ++i)
    k[i] =
        (static_cast<double>(cam.K[3 * i]) * c[0] + static_cast<double>(cam.K[3 * i + 1]) * c[1]) +
        static_cast<double>(cam.K[3 * i + 2]) * c[2];
  const double u = k[0] / k[2] / static_cast<double>(cam.width);
  const double v = k[1] / k[2] / static_cast<double>(cam.height);
  const double col = std::floor(u * a.mask_w), row = std::floor(v * a.mask_h);
  if (!(col >= 0 && col < a.mask_w && row >= 0 && row < a.mask_h)) return false;
  const int64_t at = static_cast<int64_t>(row) * a.mask_w + static_cast<int64_t>(col);
  *drivable = a.mask ? a.mask[at] != 0 : a.mask_logits[at] > 0.0f;
  return true;
}

}  // namespace

void projection_filter_scalar(const ProjectionFilterArgs& a, ThreadSlice ts) {
  const Range cands = split_range(a.candidates, ts);
  for (int64_t i = cands.begin; i < cands.end; ++i) {
    const float* w = a.traj + i * a.poses * 3;
    bool finite = true;
    for (int64_t j = 0; j < a.poses * 3; ++j) finite = finite && std::isfinite(w[j]);
    uint8_t keep = finite ? 1 : 0, informative = 0;
    for (int64_t t = 0; t < a.poses && keep; ++t) {
      const double p[3] = {w[t * 3], w[t * 3 + 1], a.ground_z};
      bool drivable = true;
      if (project_to_mask(a, p, &drivable)) {
        informative = 1;
        if (!drivable) keep = 0;
      }
    }
    a.keep[i] = keep;
    if (a.informative) a.informative[i] = informative;
  }
}

namespace {

bool beats(float ri, float rj) { return ri > rj; }

bool valid_candidate(const ChooseCandidateArgs& a, int64_t i) {
  if (!std::isfinite(a.rank[i])) return false;
  const float* w = a.traj + i * a.poses * 3;
  for (int64_t j = 0; j < a.poses * 3; ++j)
    if (!std::isfinite(w[j])) return false;
  const float* s = a.scores ? a.scores + i * a.metrics : nullptr;
  for (int32_t m = 0; s && m < a.metrics; ++m)
    if (!std::isfinite(s[m])) return false;
  return true;
}

}  // namespace

void choose_candidate_scalar(const ChooseCandidateArgs& a, ThreadSlice ts) {
  if (ts.ith != 0) return;
  int32_t kept = 0, valid = 0, informative = 0;
  for (int64_t i = 0; i < a.candidates; ++i) {
    const bool v = valid_candidate(a, i);
    a.eligible[i] = v ? 1 : 0;
    valid += v ? 1 : 0;
    kept += v && a.keep[i] ? 1 : 0;
    informative += a.informative && a.informative[i] ? 1 : 0;
  }
  const bool all_dropped = kept == 0 && valid > 0;
  if (!all_dropped)
    for (int64_t i = 0; i < a.candidates; ++i) a.eligible[i] = a.eligible[i] && a.keep[i] ? 1 : 0;
  auto eligible = [&](int64_t i) { return a.eligible[i] != 0; };
  int64_t best = -1;
  for (int64_t i = 0; i < a.candidates; ++i) {
    if (eligible(i) && (best < 0 || beats(a.rank[i], a.rank[best]))) best = i;
  }
  const float nan = std::numeric_limits<float>::quiet_NaN();
  a.index[0] = static_cast<int32_t>(best);
  a.score[0] = best >= 0 ? a.rank[best] : nan;
  for (int64_t k = 0; k < a.poses * 3; ++k)
    a.trajectory[k] = best >= 0 ? a.traj[best * a.poses * 3 + k] : nan;
  a.counts[0] = kept;
  a.counts[1] = valid - kept;
  a.all_dropped[0] = all_dropped ? 1 : 0;
  if (a.status) {
    a.status[0] = static_cast<int32_t>(best >= 0 ? ChoiceStatus::ok : ChoiceStatus::no_valid_candidate);
    a.status[1] = valid;
    a.status[2] = informative;
  }
  // Top-k by repeated selection: the n-th best is the best of those ranked below the (n-1)-th, in
  // the order "beats, then lower index".
  for (int32_t n = 0; n < a.topk; ++n) {
    int64_t pick = -1;
    for (int64_t i = 0; i < a.candidates; ++i) {
      if (!eligible(i)) continue;
      bool taken = false;
      for (int32_t m = 0; m < n && !taken; ++m) taken = a.topk_index[m] == i;
      if (!taken && (pick < 0 || beats(a.rank[i], a.rank[pick]))) pick = i;
    }
    a.topk_index[n] = static_cast<int32_t>(pick);
  }
}

}  // namespace dvr
