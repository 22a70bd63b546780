#pragma once
// What one planning cycle decided, read back from a session's outputs: the chosen trajectory and
// where it came from, the top-k E2E candidates with their sub-scores, the filter counts; and its
// JSON form (the `diffvla run --json` file).
#include <array>
#include <string>
#include <vector>

namespace dvr {

class JsonWriter;
class Session;

struct Candidate {
  int index = -1;                    // vocabulary entry
  float rank_score = 0;              // weighted sum of the sub-scores
  std::vector<float> sub_scores;     // in the order of diffvla_pp.e2e.scorer.metrics
  std::vector<std::array<float, 3>> trajectory;  // v_pred: (x, y, heading) per pose
  bool kept = true;                  // survived the drivable-area filter
};

struct LatencySamples;

struct StageTime {
  std::string stage;
  double ms = 0;
  int nodes = 0;
};

// The VLA branch's part of a cycle (weights/VLA.md "Scoring and arbiter", runtime/planner.h).
struct VlaOutcome {
  bool scored = false;     // the plan scored a VLA trajectory and arbitrated
  std::string rate = "off";  // every_cycle, asynchronous or off
  std::string command;     // the navigation command of the prompt (plans that run the VLA)
  bool available = false;  // a VLA trajectory was offered to the arbiter
  std::vector<std::array<float, 3>> trajectory;  // as scored (in the current ego frame)
  std::vector<float> sub_scores;                 // in the order of diffvla_pp.e2e.scorer.metrics
  float rank_score = 0;                          // s^VLA
  std::string reason;                            // the arbiter's ArbiterReason
  // Which result: the pass, the cycle whose inputs it used, its age, the pass's wall time, the
  // ego motion applied (dx m, dy m, dyaw rad in the frame of those inputs), past the limit or not.
  int64_t pass = -1, input_cycle = -1;
  double age_ms = 0, pass_ms = 0;
  double motion[3] = {0, 0, 0};
  bool stale = false;
};

// The output contract (ARCHITECTURE §11, weights/E2E.md "Output contract"): a cycle returns a plan
// only with status ok; otherwise `trajectory` is empty, `chosen_index` is -1 and `status_reason`
// says why.
enum class CycleStatus : uint8_t {
  ok = 0,
  invalid_input = 1,       // an input failed validation (e.g. a non-finite ego status): not run
  no_valid_candidate = 2,  // every E2E candidate has a non-finite waypoint, sub-score or score
  filter_inactive = 3,     // the drivable-area filter could judge no candidate
  non_finite_plan = 4,     // the chosen trajectory or its score is not finite
  deadline_exceeded = 5,   // the cycle passed its deadline and was stopped (stop_at_deadline)
};
const char* cycle_status_name(CycleStatus s);
// The exit code of `diffvla run` for a failed cycle (0 ok, 1 error, 2 usage).
constexpr int kFailedCycleExitCode = 3;

struct PlanningResult {
  CycleStatus status = CycleStatus::ok;
  std::string status_reason;  // empty when ok
  bool ok() const { return status == CycleStatus::ok; }
  std::string source = "e2e";  // which branch the chosen trajectory came from ("none": failed)
  std::string arbiter_reason;
  int chosen_index = -1;
  float chosen_score = 0;
  std::vector<std::array<float, 3>> trajectory;
  std::vector<std::string> metrics;
  std::vector<Candidate> topk;
  int kept = 0, dropped = 0;  // valid candidates the filter kept / dropped
  bool all_dropped = false;
  int candidates = 0;         // the vocabulary size
  int valid = 0;              // candidates with finite waypoints, sub-scores and score
  int informative = 0;        // candidates with a waypoint the filter could judge
  // The cycle's deadline (PlannerOptions::deadline_ms): passed or not, the stage and node that
  // were running when it passed, and by how much the cycle ran over (ms).
  bool deadline_overrun = false;
  std::string overrun_stage, overrun_node;
  double overrun_ms = 0;
  bool vla_available = false;
  float e2e_score = 0;  // s^E2E: the best surviving E2E entry's ranking score
  VlaOutcome vla;
};

// Reads the choice and the top-k candidates from a session that ran an E2E plan, and applies the
// output contract (apply_output_contract).
PlanningResult read_planning_result(const Session& session);

// Fails `r` (when still ok) if its chosen trajectory or score is not finite, and clears the plan of
// a failed result. read_planning_result and Planner::read_result call it last.
void apply_output_contract(PlanningResult* r);

// The VLA part (runtime/vla_outcome.cpp): fills r->vla from a plan with the VLA branch and, when
// the plan arbitrates, the chosen trajectory, its source, score and the arbiter's reason.
void read_vla_outcome(const Session& session, PlanningResult* r);
// Writes the "arbiter" and "vla" members of the result JSON.
void write_arbiter_json(JsonWriter& j, const PlanningResult& r);

// Per-node times (plan order, e.g. Session::node_ms or means over runs) grouped by stage
// (preprocess, backbone, neck, encoder, agents, segmentation, planning, scorer, drivable, filter).
std::vector<StageTime> stage_times(const Session& session, const std::vector<double>& node_ms);
// The stage of plan node `node` (as stage_times groups them).
std::string node_stage(const Session& session, size_t node);

// The result as JSON, with the latency distributions of `latency` and the run's provenance
// (runtime/latency.h).
std::string planning_result_json(const Session& session, const PlanningResult& r, const LatencySamples& latency);

}  // namespace dvr
