// The navigation command and the arbiter (see arbiter.h).
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "kernels/arbiter/arbiter.h"

namespace dvr {

const char* arbiter_reason_name(ArbiterReason r) {
  switch (r) {
    case ArbiterReason::vla_scores_higher: return "vla_scores_higher";
    case ArbiterReason::e2e_scores_higher: return "e2e_scores_higher";
    case ArbiterReason::tie: return "tie";
    case ArbiterReason::vla_unavailable: return "vla_unavailable";
    case ArbiterReason::vla_not_finite: return "vla_not_finite";
    case ArbiterReason::e2e_failed: return "e2e_failed";
  }
  return "?";
}

void navigation_command_scalar(const NavigationCommandArgs& a, ThreadSlice ts) {
  if (ts.ith != 0) return;
  int32_t c = 3;
  for (int32_t i = 0; i < 4; ++i) {
    if (a.ego_status[i] > 0.5f) {
      c = i;
      break;
    }
  }
  a.command[0] = c;
}

namespace {

bool finite_trajectory(const float* t, float score, int64_t poses) {
  if (!std::isfinite(score)) return false;
  for (int64_t k = 0; k < poses * 3; ++k)
    if (!std::isfinite(t[k])) return false;
  return true;
}

}  // namespace

void arbiter_scalar(const ArbiterArgs& a, ThreadSlice ts) {
  if (ts.ith != 0) return;
  const float e2e = a.e2e_score[0], vla = a.vla_score[0];
  ArbiterReason reason;
  if (!finite_trajectory(a.e2e_trajectory, e2e, a.poses))
    reason = ArbiterReason::e2e_failed;
  else if (a.vla_available && a.vla_available[0] == 0)
    reason = ArbiterReason::vla_unavailable;
  else if (!finite_trajectory(a.vla_trajectory, vla, a.poses))
    reason = ArbiterReason::vla_not_finite;
  else if (vla > e2e)
    reason = ArbiterReason::vla_scores_higher;
  else if (vla < e2e)
    reason = ArbiterReason::e2e_scores_higher;
  else
    reason = ArbiterReason::tie;
  const bool use_vla = reason == ArbiterReason::vla_scores_higher;
  const size_t n = static_cast<size_t>(a.poses * 3);
  a.decision[1] = static_cast<int32_t>(reason);
  if (reason == ArbiterReason::e2e_failed) {
    a.decision[0] = -1;
    std::fill(a.trajectory, a.trajectory + n, std::numeric_limits<float>::quiet_NaN());
    a.score[0] = std::numeric_limits<float>::quiet_NaN();
    return;
  }
  a.decision[0] = use_vla ? 1 : 0;
  std::memcpy(a.trajectory, use_vla ? a.vla_trajectory : a.e2e_trajectory, n * sizeof(float));
  a.score[0] = use_vla ? vla : e2e;
}

}  // namespace dvr
