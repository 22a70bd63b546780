// The VLA branch's part of a planning result and of its JSON (runtime/planning_result.h).
#include <algorithm>
#include <cstdio>

#include "graph/json.h"
#include "kernels/arbiter/arbiter.h"
#include "runtime/planning_result.h"
#include "runtime/session.h"

namespace dvr {

namespace {

std::vector<std::array<float, 3>> poses_of(const float* v, int64_t poses) {
  std::vector<std::array<float, 3>> out;
  for (int64_t p = 0; p < poses; ++p) out.push_back({v[3 * p], v[3 * p + 1], v[3 * p + 2]});
  return out;
}

std::string arbiter_text(ArbiterReason reason, float vla, float e2e) {
  char buf[160];
  switch (reason) {
    case ArbiterReason::vla_scores_higher:
      std::snprintf(buf, sizeof buf, "s^VLA %.6f > s^E2E %.6f: the VLA trajectory is returned",
                    vla, e2e);
      break;
    case ArbiterReason::e2e_scores_higher:
      std::snprintf(buf, sizeof buf, "s^VLA %.6f < s^E2E %.6f: the E2E choice is returned", vla,
                    e2e);
      break;
    case ArbiterReason::tie:
      std::snprintf(buf, sizeof buf, "s^VLA = s^E2E = %.6f: ties go to E2E", e2e);
      break;
    case ArbiterReason::vla_unavailable:
      std::snprintf(buf, sizeof buf,
                    "no VLA trajectory available (none yet, or past the staleness limit): the E2E "
                    "choice is returned");
      break;
    case ArbiterReason::vla_not_finite:
      std::snprintf(buf, sizeof buf,
                    "the VLA trajectory or its score (%g) is not finite: it is not offered, the E2E "
                    "choice is returned",
                    vla);
      break;
    case ArbiterReason::e2e_failed:
      std::snprintf(buf, sizeof buf,
                    "the E2E branch has no valid choice: no trajectory is returned, whatever the "
                    "VLA branch offers");
      break;
  }
  return buf;
}

}  // namespace

void read_vla_outcome(const Session& s, PlanningResult* r) {
  if (s.has_output("vla.command")) {
    const int32_t c = *static_cast<const int32_t*>(s.output("vla.command").data);
    r->vla.command = kNavigationCommandNames[std::clamp(c, 0, kNavigationCommands - 1)];
  }
  if (s.has_output("vla.trajectory")) {
    const TensorRef t = s.output("vla.trajectory");
    r->vla.trajectory = poses_of(t.f32(), t.numel() / 3);
    r->vla.available = true;
  }
  if (!s.has_output("arbiter.decision")) {
    if (r->vla.available && !s.has_output("choice.index")) {
      r->source = "vla";
      r->trajectory = r->vla.trajectory;
      r->arbiter_reason = "the file has no E2E branch: the VLA trajectory is returned unscored";
    }
    return;
  }
  r->vla.scored = true;
  const TensorRef scores = s.output("vla.scores");
  r->vla.sub_scores.assign(scores.f32(), scores.f32() + scores.numel());
  r->vla.rank_score = *s.output("vla.rank_score").f32();
  const int32_t* decision = static_cast<const int32_t*>(s.output("arbiter.decision").data);
  const ArbiterReason reason = static_cast<ArbiterReason>(decision[1]);
  r->vla.reason = arbiter_reason_name(reason);
  r->vla_available = reason == ArbiterReason::vla_scores_higher ||
                     reason == ArbiterReason::e2e_scores_higher || reason == ArbiterReason::tie;
  r->arbiter_reason = arbiter_text(reason, r->vla.rank_score, r->e2e_score);
  const TensorRef chosen = s.output("arbiter.trajectory");
  r->trajectory = poses_of(chosen.f32(), chosen.numel() / 3);
  r->chosen_score = *s.output("arbiter.score").f32();
  if (decision[0] == 1) {
    r->source = "vla";
    r->chosen_index = -1;
  }
  if (decision[0] < 0) {
    r->source = "none";
    r->chosen_index = -1;
  }
}

void write_arbiter_json(JsonWriter& j, const PlanningResult& r) {
  const bool offered = r.vla.scored && r.vla_available;
  j.key("arbiter").begin_object().key("source").value(r.source);
  j.key("reason").value(r.arbiter_reason);
  j.key("reason_code").value(r.vla.scored ? r.vla.reason : std::string("no_vla_branch"));
  j.key("e2e_score").value(r.e2e_score);
  j.key("vla_score");
  if (offered)
    j.value(r.vla.rank_score);
  else
    j.null();
  j.key("vla_available").value(r.vla_available).end_object();

  j.key("vla").begin_object().key("rate").value(r.vla.rate);
  j.key("command").value(r.vla.command).key("available").value(r.vla.available);
  j.key("scored").value(r.vla.scored);
  j.key("trajectory").begin_array();
  if (r.vla.available)
    for (const auto& q : r.vla.trajectory) j.begin_array().value(q[0]).value(q[1]).value(q[2]).end_array();
  j.end_array();
  j.key("sub_scores");
  if (offered) {
    j.begin_object();
    for (size_t m = 0; m < r.vla.sub_scores.size() && m < r.metrics.size(); ++m)
      j.key(r.metrics[m]).value(r.vla.sub_scores[m]);
    j.end_object();
  } else {
    j.null();
  }
  j.key("rank_score");
  if (offered)
    j.value(r.vla.rank_score);
  else
    j.null();
  j.key("result").begin_object().key("pass").value(r.vla.pass);
  j.key("input_cycle").value(r.vla.input_cycle).key("age_ms").value(r.vla.age_ms);
  j.key("pass_ms").value(r.vla.pass_ms).key("stale").value(r.vla.stale);
  j.key("ego_motion").begin_object().key("dx_m").value(r.vla.motion[0]);
  j.key("dy_m").value(r.vla.motion[1]).key("dyaw_rad").value(r.vla.motion[2]).end_object();
  j.end_object().end_object();
}

}  // namespace dvr
