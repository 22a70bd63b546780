#pragma once
// The two decisions around the VLA branch (weights/VLA.md): which navigation command the prompt
// carries, and which trajectory the planner returns.
//
//   navigation_command  c = the first i in 0, 1, 2, 3 (left, straight, right, unknown) with
//                       ego_status[i] > 0.5; 3 (unknown) when there is none
//   arbiter             fail closed (ARCHITECTURE §11): no plan when the E2E choice is not finite
//                       (its branch found no valid candidate), whatever the VLA branch offers;
//                       otherwise the VLA trajectory when it is available, finite (every value
//                       and its score) and s_vla > s_e2e, else the E2E choice (ties go to E2E)
//
// Outputs: navigation_command i32 [1]; arbiter decision i32 [2] = (source: 0 E2E, 1 VLA, -1 none;
// reason: ArbiterReason), the chosen trajectory [poses][3] and its score [1] (NaN with source -1).
//
// Threads: each is one decision, made by thread 0 (the others return).
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

enum class ArbiterReason : int32_t {
  vla_scores_higher = 0,      // s_vla > s_e2e: VLA
  e2e_scores_higher = 1,      // s_vla < s_e2e: E2E
  tie = 2,                    // s_vla == s_e2e: E2E
  vla_unavailable = 3,        // no VLA trajectory (none yet, or past the staleness limit): E2E
  vla_not_finite = 4,         // the VLA trajectory or its score is not finite: E2E
  e2e_failed = 5,             // the E2E choice is not finite: no trajectory (the cycle fails)
};

const char* arbiter_reason_name(ArbiterReason r);

// The navigation commands in navigation_command's numbering (the order of the ego status one-hot,
// docs/SCENE_FORMAT.md), as scene files and prompts name them.
constexpr int kNavigationCommands = 4;
inline constexpr const char* kNavigationCommandNames[kNavigationCommands] = {"left", "straight",
                                                                             "right", "unknown"};

struct NavigationCommandArgs {
  const float* ego_status = nullptr;  // at least 4 values: the current frame's one-hot command
  int32_t* command = nullptr;         // [1]
};

struct ArbiterArgs {
  int64_t poses = 0;
  const float* e2e_trajectory = nullptr;  // [poses][3]
  const float* e2e_score = nullptr;       // [1]
  const float* vla_trajectory = nullptr;  // [poses][3]
  const float* vla_score = nullptr;       // [1]
  const int32_t* vla_available = nullptr;  // [1], 0: unavailable; nullptr: available
  int32_t* decision = nullptr;             // [2]
  float* trajectory = nullptr;             // [poses][3]
  float* score = nullptr;                  // [1]
};

using NavigationCommandFn = void (*)(const NavigationCommandArgs& args, ThreadSlice ts);
using ArbiterFn = void (*)(const ArbiterArgs& args, ThreadSlice ts);

void navigation_command_scalar(const NavigationCommandArgs& args, ThreadSlice ts);
void arbiter_scalar(const ArbiterArgs& args, ThreadSlice ts);

}  // namespace dvr
