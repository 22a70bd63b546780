#pragma once
// What one planning cycle decided, read back from a session's outputs: the chosen trajectory and
// where it came from, the top-k E2E candidates with their sub-scores, the filter counts; and its
// JSON form (the `diffvla run --json` file).
#include <array>
#include <string>
#include <vector>

namespace dvr {

class Session;

struct Candidate {
  int index = -1;                    // vocabulary entry
  float rank_score = 0;              // weighted sum of the sub-scores
  std::vector<float> sub_scores;     // in the order of diffvla_pp.e2e.scorer.metrics
  std::vector<std::array<float, 3>> trajectory;  // v_pred: (x, y, heading) per pose
  bool kept = true;                  // survived the drivable-area filter
};

struct StageTime {
  std::string stage;
  double ms = 0;
  int nodes = 0;
};

struct PlanningResult {
  std::string source = "e2e";  // which branch the chosen trajectory came from
  std::string arbiter_reason;
  int chosen_index = -1;
  float chosen_score = 0;
  std::vector<std::array<float, 3>> trajectory;
  std::vector<std::string> metrics;
  std::vector<Candidate> topk;
  int kept = 0, dropped = 0;
  bool all_dropped = false;
  bool vla_available = false;
};

// Reads the choice and the top-k candidates from a session that ran an E2E plan.
PlanningResult read_planning_result(const Session& session);

// Per-node times (plan order, e.g. Session::node_ms or means over runs) grouped by stage
// (preprocess, backbone, neck, encoder, agents, segmentation, planning, scorer, drivable, filter).
std::vector<StageTime> stage_times(const Session& session, const std::vector<double>& node_ms);

std::string planning_result_json(const Session& session, const PlanningResult& r,
                                 const std::vector<StageTime>& stages, double cycle_ms);

}  // namespace dvr
