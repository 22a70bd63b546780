// The navigation command and the arbiter (see arbiter.h).
#include <cstring>

#include "kernels/arbiter/arbiter.h"

namespace dvr {

const char* arbiter_reason_name(ArbiterReason r) {
  switch (r) {
    case ArbiterReason::vla_scores_higher: return "vla_scores_higher";
    case ArbiterReason::e2e_scores_higher: return "e2e_scores_higher";
    case ArbiterReason::tie: return "tie";
    case ArbiterReason::vla_unavailable: return "vla_unavailable";
    case ArbiterReason::scores_not_comparable: return "scores_not_comparable";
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

void arbiter_scalar(const ArbiterArgs& a, ThreadSlice ts) {
  if (ts.ith != 0) return;
  const float e2e = a.e2e_score[0], vla = a.vla_score[0];
  ArbiterReason reason;
  if (a.vla_available && a.vla_available[0] == 0)
    reason = ArbiterReason::vla_unavailable;
  else if (vla > e2e)
    reason = ArbiterReason::vla_scores_higher;
  else if (vla < e2e)
    reason = ArbiterReason::e2e_scores_higher;
  else if (vla == e2e)
    reason = ArbiterReason::tie;
  else
    reason = ArbiterReason::scores_not_comparable;
  const bool use_vla = reason == ArbiterReason::vla_scores_higher;
  a.decision[0] = use_vla ? 1 : 0;
  a.decision[1] = static_cast<int32_t>(reason);
  std::memcpy(a.trajectory, use_vla ? a.vla_trajectory : a.e2e_trajectory,
              static_cast<size_t>(a.poses * 3) * sizeof(float));
  a.score[0] = use_vla ? vla : e2e;
}

}  // namespace dvr
