#include "runtime/planning_result.h"

#include <cmath>
#include <cstring>
#include <limits>

#include "graph/json.h"
#include "kernels/core/error.h"
#include "kernels/planning/planning.h"
#include "runtime/latency.h"
#include "runtime/session.h"

namespace dvr {

namespace {

template <class T>
const T* out_ptr(const Session& s, const std::string& name) {
  return static_cast<const T*>(s.output(name).data);
}

void fail(PlanningResult* r, CycleStatus status, const std::string& reason) {
  if (!r->ok()) return;  // the first cause stays
  r->status = status;
  r->status_reason = reason;
}

}  // namespace

const char* cycle_status_name(CycleStatus s) {
  switch (s) {
    case CycleStatus::ok: return "ok";
    case CycleStatus::invalid_input: return "invalid_input";
    case CycleStatus::no_valid_candidate: return "no_valid_candidate";
    case CycleStatus::filter_inactive: return "filter_inactive";
    case CycleStatus::non_finite_plan: return "non_finite_plan";
    case CycleStatus::deadline_exceeded: return "deadline_exceeded";
  }
  return "?";
}

void apply_output_contract(PlanningResult* r) {
  bool finite = !r->trajectory.empty();
  for (const auto& q : r->trajectory)
    for (float v : q) finite = finite && std::isfinite(v);
  const bool scored = r->source != "vla" || r->vla.scored;  // an unscored VLA trajectory has none
  if (!finite || (scored && !std::isfinite(r->chosen_score)))
    fail(r, CycleStatus::non_finite_plan,
         "the chosen trajectory or its score is not finite: no plan is returned");
  if (r->ok()) return;
  r->source = "none";
  r->chosen_index = -1;
  r->chosen_score = std::numeric_limits<float>::quiet_NaN();
  r->trajectory.clear();
}

PlanningResult read_planning_result(const Session& s) {
  PlanningResult r;
  const ModelFile& m = s.model();
  r.metrics = m.get_string_array("diffvla_pp.e2e.scorer.metrics");
  r.chosen_index = out_ptr<int32_t>(s, "choice.index")[0];
  r.chosen_score = out_ptr<float>(s, "choice.score")[0];
  const TensorRef traj = s.output("choice.trajectory");
  const int64_t poses = traj.desc->shape[0];
  for (int64_t p = 0; p < poses; ++p)
    r.trajectory.push_back({traj.f32()[p * 3], traj.f32()[p * 3 + 1], traj.f32()[p * 3 + 2]});
  const int32_t* counts = out_ptr<int32_t>(s, "filter.counts");
  r.kept = counts[0];
  r.dropped = counts[1];
  r.all_dropped = out_ptr<int32_t>(s, "filter.all_dropped")[0] != 0;
  const TensorRef topk = s.output("choice.topk");
  const TensorRef scores = s.output("scores");
  const TensorRef rank = s.output("rank_score");
  const TensorRef pred = s.output("traj_pred");
  const uint8_t* keep = out_ptr<uint8_t>(s, "filter.keep");
  const int64_t M = scores.desc->shape[1];
  const int64_t V = rank.desc->shape[0];
  for (int64_t k = 0; k < topk.numel(); ++k) {
    const int32_t i = static_cast<const int32_t*>(topk.data)[k];
    if (i < 0 || i >= V) continue;  // fewer candidates than k
    Candidate c;
    c.index = i;
    c.rank_score = rank.f32()[i];
    c.sub_scores.assign(scores.f32() + i * M, scores.f32() + (i + 1) * M);
    for (int64_t p = 0; p < poses; ++p) {
      const float* v = pred.f32() + (i * poses + p) * 3;
      c.trajectory.push_back({v[0], v[1], v[2]});
    }
    c.kept = keep[i] != 0;
    r.topk.push_back(std::move(c));
  }
  r.candidates = static_cast<int>(V);
  r.arbiter_reason = "no VLA trajectory available: the E2E choice is returned";
  r.e2e_score = r.chosen_score;
  if (s.has_output("choice.status")) {
    const int32_t* st = out_ptr<int32_t>(s, "choice.status");
    r.valid = st[1];
    r.informative = st[2];
    const std::string of = " of the " + std::to_string(V) + " candidates";
    if (st[0] != static_cast<int32_t>(ChoiceStatus::ok))
      fail(&r, CycleStatus::no_valid_candidate,
           "none" + of + " has finite waypoints, sub-scores and score: no plan is returned");
    else if (r.informative == 0)
      fail(&r, CycleStatus::filter_inactive,
           "the drivable-area filter could judge none" + of +
               " (no waypoint projects into the mask of camera " +
               s.model().get_string("diffvla_pp.e2e.drivable.camera") +
               "): the filter is effectively off, so no plan is returned");
  }
  read_vla_outcome(s, &r);
  apply_output_contract(&r);
  return r;
}

namespace {

std::string stage_of(const Plan& p, size_t i) {
  static const std::pair<const char*, const char*> kStages[] = {
      {"e2e.backbone", "backbone"}, {"e2e.neck", "neck"},        {"e2e.encoder", "encoder"},
      {"e2e.bev", "encoder"},       {"e2e.agents", "agents"},    {"e2e.seg", "segmentation"},
      {"e2e.plan", "planning"},     {"e2e.scorer", "scorer"},    {"e2e.drivable", "drivable"},
      {"e2e.filter", "filter"},     {"e2e.choice", "filter"},    {"input.", "preprocess"},
      {"e2e.input", "preprocess"},  {"e2e.preprocess", "preprocess"},
      {"vla.vision", "vla_vision"}, {"vla.adapter", "vla_adapter"}, {"vla.projector", "vla_adapter"},
      {"vla.sequence", "vla_llm"},  {"vla.llm", "vla_llm"},      {"vla.command", "vla_llm"},
      {"vla.waypoint", "vla_waypoint"}, {"vla.plan", "vla_scoring"}, {"vla.scorer", "vla_scoring"},
      {"vla.arbiter", "arbiter"}};
  if (p.graph().nodes()[i].op == "resize_normalize") return "preprocess";
  std::string name = p.graph().nodes()[i].name;
  const size_t slash = name.find('/');  // per-camera nodes are named "<CAM>/<name>"
  if (slash != std::string::npos) name = name.substr(slash + 1);
  for (const auto& st : kStages)
    if (name.rfind(st.first, 0) == 0) return st.second;
  return "other";
}

}  // namespace

std::string node_stage(const Session& s, size_t node) {
  const Plan& p = s.plan();
  if (node >= p.graph().nodes().size()) return "end";
  return stage_of(p, node);
}

std::vector<StageTime> stage_times(const Session& s, const std::vector<double>& node_ms) {
  std::vector<StageTime> out;
  const Plan& p = s.plan();
  for (size_t i = 0; i < p.graph().nodes().size(); ++i) {
    const std::string stage = stage_of(p, i);
    StageTime* t = nullptr;
    for (StageTime& e : out)
      if (e.stage == stage) t = &e;
    if (!t) {
      out.push_back({stage, 0, 0});
      t = &out.back();
    }
    t->ms += i < node_ms.size() ? node_ms[i] : 0.0;
    t->nodes += 1;
  }
  return out;
}

std::string planning_result_json(const Session& s, const PlanningResult& r, const LatencySamples& latency) {
  const Plan& p = s.plan();
  JsonWriter j;
  auto traj = [&](const std::vector<std::array<float, 3>>& t) {
    j.begin_array();
    for (const auto& q : t) j.begin_array().value(q[0]).value(q[1]).value(q[2]).end_array();
    j.end_array();
  };
  j.begin_object();
  j.key("model").value(s.model().path());
  j.key("config").value(s.model().get_string("diffvla_pp.config"));
  j.key("status").begin_object().key("code").value(cycle_status_name(r.status));
  j.key("ok").value(r.ok()).key("reason").value(r.status_reason).end_object();
  j.key("chosen");
  if (r.ok()) {
    j.begin_object();
    j.key("source").value(r.source).key("index").value(r.chosen_index).key("score").value(r.chosen_score);
    j.key("trajectory");
    traj(r.trajectory);
    j.end_object();
  } else {
    j.null();
  }
  write_arbiter_json(j, r);
  j.key("metrics").begin_array();
  for (const std::string& m : r.metrics) j.value(m);
  j.end_array();
  j.key("topk").begin_array();
  for (const Candidate& c : r.topk) {
    j.begin_object().key("index").value(c.index).key("rank_score").value(c.rank_score);
    j.key("kept").value(c.kept).key("sub_scores").begin_object();
    for (size_t m = 0; m < c.sub_scores.size() && m < r.metrics.size(); ++m)
      j.key(r.metrics[m]).value(c.sub_scores[m]);
    j.end_object().key("trajectory");
    traj(c.trajectory);
    j.end_object();
  }
  j.end_array();
  j.key("filter").begin_object().key("kept").value(r.kept).key("dropped").value(r.dropped);
  j.key("all_dropped").value(r.all_dropped).key("candidates").value(r.candidates);
  j.key("valid").value(r.valid).key("informative").value(r.informative).end_object();
  j.key("deadline").begin_object().key("overrun").value(r.deadline_overrun);
  if (r.deadline_overrun) {
    j.key("stage").value(r.overrun_stage).key("node").value(r.overrun_node);
    j.key("over_ms").value(r.overrun_ms);
  }
  j.end_object();
  write_latency_json(j, latency);
  j.key("memory").begin_object().key("arena_bytes").value(p.arena_bytes());
  j.key("arena_lower_bound_bytes").value(p.arena_lower_bound()).key("weight_bytes").value(p.weight_bytes());
  j.key("constant_bytes").value(p.constant_bytes()).key("budget_bytes").value(p.options().budget_bytes);
  j.end_object();
  j.key("level").value(level_name(p.options().level)).key("profile").value(profile_name(p.options().profile));
  j.key("threads").value(s.threads());
  write_provenance_json(j, s);
  j.end_object();
  return j.str() + "\n";
}

}  // namespace dvr
