// The C API (include/diffvla/diffvla.h) over dvr::Planner.
//
// Everything a cycle reads is resolved at dvr_compile: the output pointers, the metric names, the
// stage of every node, the caller's bindings (in a vector reserved for every input). A cycle and
// the reading of its result then touch only those: no allocation, no exception (the C++ calls
// made on that path, Planner::run_cycle and the arena copies, do not throw on a compiled plan).
// The result follows Planner::read_result (runtime/planner.cpp, runtime/planning_result.cpp and
// runtime/vla_outcome.cpp) field for field; tests/runtime/test_c_api.cpp compares the two.
#include <diffvla/diffvla.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include "kernels/arbiter/arbiter.h"
#include "kernels/core/error.h"
#include "kernels/image/pixel_format.h"
#include "kernels/planning/planning.h"
#include "runtime/build_info.h"
#include "runtime/planner.h"
#include "runtime/planning_result.h"

namespace {

constexpr size_t kErrorChars = 512;
thread_local char t_last_error[kErrorChars] = "";

struct Binding {
  const void* from = nullptr;
  void* to = nullptr;
  uint64_t bytes = 0;
};

struct Port {
  std::string name;
  const dvr::Tensor* desc = nullptr;
  void* data = nullptr;
};

}  // namespace

namespace {

// Everything dvr_compile resolves over a compiled planner; reset as a whole when a compile starts,
// so that a failed compile leaves nothing of the previous plan behind.
struct Resolved {
  std::vector<Port> inputs, outputs;
  std::vector<Binding> bindings;  // indexed like `inputs`; from == nullptr: not bound
  std::vector<std::string> metrics;
  std::vector<std::string> node_stage;  // of every node of the cycle plan
  std::string drivable_camera;

  // The cycle plan's outputs (nullptr when the plan lacks them).
  const int32_t* choice_index = nullptr;
  const float* choice_score = nullptr;
  const float* choice_trajectory = nullptr;
  int64_t poses = 0;
  const int32_t* filter_counts = nullptr;
  const int32_t* all_dropped = nullptr;
  const int32_t* topk = nullptr;
  int64_t k = 0;
  const float* scores = nullptr;
  int64_t metrics_per_entry = 0;
  const float* rank_score = nullptr;
  int64_t vocabulary = 0;
  const float* traj_pred = nullptr;
  const uint8_t* keep = nullptr;
  const int32_t* choice_status = nullptr;
  const float* vla_trajectory = nullptr;
  int64_t vla_poses = 0;
  const int32_t* decision = nullptr;
  const float* vla_scores = nullptr;
  int64_t vla_metrics = 0;
  const float* vla_rank_score = nullptr;
  const float* arbiter_trajectory = nullptr;
  int64_t arbiter_poses = 0;
  const float* arbiter_score = nullptr;
};

}  // namespace

struct dvr_planner : Resolved {
  std::shared_ptr<dvr::ModelFile> model;
  std::unique_ptr<dvr::Planner> planner;
  char error[kErrorChars] = "";
  // The last dvr_run_cycle handled a cycle (false after a refused call, so that a stale result is
  // never read as the current one).
  bool cycle_handled = false;
};

namespace {

void copy_text(char* dst, size_t n, const char* src) {
  if (n == 0) return;
  size_t len = std::strlen(src);
  if (len >= n) len = n - 1;
  std::memcpy(dst, src, len);
  dst[len] = '\0';
}

dvr_status fail(dvr_planner* h, dvr_status code, const char* msg) {
  copy_text(t_last_error, kErrorChars, msg);
  if (h) copy_text(h->error, kErrorChars, msg);
  return code;
}

// The status of a dvr::Error: the runtime has one error type, whose messages name the problem.
dvr_status classify(const char* what, dvr_status otherwise) {
  if (std::strstr(what, "budget") && std::strstr(what, "too small")) return DVR_ERR_BUDGET;
  // ModelFile::open's file-access failures ("<path>: cannot open: <errno text>", ...).
  for (const char* io :
       {": cannot open: ", ": cannot stat: ", ": cannot map: ", ": not a regular file"})
    if (std::strstr(what, io)) return DVR_ERR_IO;
  if (std::strstr(what, "not supported by this CPU")) return DVR_ERR_UNSUPPORTED;
  return otherwise;
}

template <class F>
dvr_status guarded(dvr_planner* h, dvr_status otherwise, F&& f) {
  try {
    return f();
  } catch (const dvr::Error& e) {
    return fail(h, classify(e.what(), otherwise), e.what());
  } catch (const std::bad_alloc&) {
    return fail(h, DVR_ERR_INTERNAL, "out of memory");
  } catch (const std::exception& e) {
    return fail(h, DVR_ERR_INTERNAL, e.what());
  } catch (...) {
    return fail(h, DVR_ERR_INTERNAL, "unknown error");
  }
}

dvr_status check_size(dvr_planner* h, uint32_t got, size_t want, const char* what) {
  if (got == want) return DVR_OK;
  char msg[160];
  std::snprintf(msg, sizeof msg,
                "%s.struct_size is %u, this library's is %zu: call %s_init and rebuild against "
                "this header",
                what, got, want, what);
  return fail(h, DVR_ERR_ABI, msg);
}

dvr_status check_api(uint32_t api_version) {
  if ((api_version >> 16) == DVR_API_VERSION_MAJOR) return DVR_OK;
  char msg[160];
  std::snprintf(
      msg, sizeof msg, "the caller was built against C API %u.%u, this library implements %d.%d",
      api_version >> 16, api_version & 0xffff, DVR_API_VERSION_MAJOR, DVR_API_VERSION_MINOR);
  return fail(nullptr, DVR_ERR_ABI, msg);
}

dvr_status need_compiled(const dvr_planner* h) {
  if (!h) return fail(nullptr, DVR_ERR_INVALID_ARGUMENT, "the planner handle is null");
  if (!h->planner)
    return fail(const_cast<dvr_planner*>(h), DVR_ERR_STATE,
                "the planner is not compiled: call dvr_compile first");
  return DVR_OK;
}

const Port* find_port(const std::vector<Port>& ports, const char* name) {
  if (!name) return nullptr;
  for (const Port& p : ports)
    if (p.name == name) return &p;
  return nullptr;
}

dvr_status unknown_name(const dvr_planner* h, const char* what, const char* name) {
  char msg[200];
  std::snprintf(msg, sizeof msg, "the compiled plan has no %s named '%s'", what,
                name ? name : "(null)");
  return fail(const_cast<dvr_planner*>(h), DVR_ERR_INVALID_ARGUMENT, msg);
}

template <class T>
const T* out_or_null(const dvr::Session& s, const char* name, int64_t* numel = nullptr) {
  if (numel) *numel = 0;
  if (!s.has_output(name)) return nullptr;
  const dvr::TensorRef r = s.output(name);
  if (numel) *numel = r.numel();
  return static_cast<const T*>(r.data);
}

void fill_info(const Port& p, dvr_tensor_info* info) {
  info->name = p.name.c_str();
  info->dtype = static_cast<int32_t>(p.desc->dtype);
  info->rank = static_cast<int32_t>(p.desc->shape.size());
  for (int d = 0; d < DVR_MAX_DIMS; ++d)
    info->shape[d] = d < info->rank ? p.desc->shape[static_cast<size_t>(d)] : 0;
  info->bytes = p.desc->nbytes;
}

// Resolves everything a cycle and its result read; throws dvr::Error for a plan this API's fixed
// structs cannot hold.
void resolve(dvr_planner* h) {
  const dvr::Session& s = h->planner->cycle();
  const dvr::ModelFile& m = h->planner->cycle().model();
  const bool async = h->planner->vla_rate() == dvr::VlaRate::asynchronous;
  h->inputs.clear();
  h->outputs.clear();
  for (const std::string& n : h->planner->cycle().input_names()) {
    // The asynchronous cycle plan's VLA inputs are the planner's own.
    if (async && (n == "vla.trajectory" || n == "vla.available")) continue;
    dvr::TensorRef r = h->planner->cycle().input(n);
    h->inputs.push_back({n, r.desc, r.data});
  }
  for (const std::string& n : s.output_names()) {
    const dvr::TensorRef r = s.output(n);
    h->outputs.push_back({n, r.desc, r.data});
  }
  for (const auto* ports : {&h->inputs, &h->outputs})
    for (const Port& p : *ports)
      if (p.desc->shape.size() > DVR_MAX_DIMS)
        throw dvr::Error("tensor '" + p.name + "' has more than DVR_MAX_DIMS dimensions");
  h->bindings.assign(h->inputs.size(), Binding{});

  h->metrics.clear();
  if (m.find_meta("diffvla_pp.e2e.scorer.metrics"))
    h->metrics = m.get_string_array("diffvla_pp.e2e.scorer.metrics");
  h->drivable_camera.clear();
  if (m.find_meta("diffvla_pp.e2e.drivable.camera"))
    h->drivable_camera = m.get_string("diffvla_pp.e2e.drivable.camera");
  h->node_stage.clear();
  for (size_t i = 0; i < s.plan().graph().nodes().size(); ++i)
    h->node_stage.push_back(dvr::node_stage(s, i));

  int64_t n = 0;
  h->choice_index = out_or_null<int32_t>(s, "choice.index");
  h->choice_score = out_or_null<float>(s, "choice.score");
  h->choice_trajectory = out_or_null<float>(s, "choice.trajectory", &n);
  h->poses = n / 3;
  h->filter_counts = out_or_null<int32_t>(s, "filter.counts");
  h->all_dropped = out_or_null<int32_t>(s, "filter.all_dropped");
  h->topk = out_or_null<int32_t>(s, "choice.topk", &h->k);
  h->rank_score = out_or_null<float>(s, "rank_score", &h->vocabulary);
  h->scores = out_or_null<float>(s, "scores", &n);
  h->metrics_per_entry = h->vocabulary > 0 ? n / h->vocabulary : 0;
  h->traj_pred = out_or_null<float>(s, "traj_pred");
  h->keep = out_or_null<uint8_t>(s, "filter.keep");
  h->choice_status = out_or_null<int32_t>(s, "choice.status");
  h->vla_trajectory = out_or_null<float>(s, "vla.trajectory", &n);
  h->vla_poses = n / 3;
  h->decision = out_or_null<int32_t>(s, "arbiter.decision");
  h->vla_scores = out_or_null<float>(s, "vla.scores", &h->vla_metrics);
  h->vla_rank_score = out_or_null<float>(s, "vla.rank_score");
  h->arbiter_trajectory = out_or_null<float>(s, "arbiter.trajectory", &n);
  h->arbiter_poses = n / 3;
  h->arbiter_score = out_or_null<float>(s, "arbiter.score");
  if (h->choice_index &&
      !(h->choice_score && h->choice_trajectory && h->filter_counts && h->all_dropped && h->topk &&
        h->rank_score && h->scores && h->traj_pred && h->keep))
    throw dvr::Error("the plan's E2E outputs are incomplete");
  if (h->decision &&
      !(h->vla_scores && h->vla_rank_score && h->arbiter_trajectory && h->arbiter_score))
    throw dvr::Error("the plan's arbiter outputs are incomplete");
  const int64_t most_poses = std::max({h->poses, h->vla_poses, h->arbiter_poses});
  if (most_poses > DVR_MAX_POSES)
    throw dvr::Error("the model's trajectories have " + std::to_string(most_poses) +
                     " poses, more than DVR_MAX_POSES (" + std::to_string(DVR_MAX_POSES) + ")");
  const int64_t most_metrics = std::max(h->metrics_per_entry, h->vla_metrics);
  if (most_metrics > DVR_MAX_METRICS || static_cast<int64_t>(h->metrics.size()) > DVR_MAX_METRICS)
    throw dvr::Error("the model's scorer has more than DVR_MAX_METRICS (" +
                     std::to_string(DVR_MAX_METRICS) + ") sub-scores");
}

void set_poses(dvr_result* r, const float* v, int64_t poses) {
  r->n_poses = static_cast<int32_t>(poses);
  std::memcpy(r->trajectory, v, static_cast<size_t>(poses) * 3 * sizeof(float));
}

void fail_cycle(dvr_result* r, dvr_cycle_status status, const char* reason) {
  if (r->status != DVR_CYCLE_OK) return;  // the first cause stays
  r->status = status;
  copy_text(r->status_reason, DVR_REASON_CHARS, reason);
}

// apply_output_contract (runtime/planning_result.cpp).
void apply_contract(dvr_result* r, bool vla_scored) {
  bool finite = r->n_poses > 0;
  for (int32_t p = 0; p < r->n_poses; ++p)
    for (int c = 0; c < 3; ++c) finite = finite && std::isfinite(r->trajectory[p][c]);
  const bool scored = r->source != DVR_SOURCE_VLA || vla_scored;
  if (!finite || (scored && !std::isfinite(r->chosen_score)))
    fail_cycle(r, DVR_CYCLE_NON_FINITE_PLAN,
               "the chosen trajectory or its score is not finite: no plan is returned");
  if (r->status == DVR_CYCLE_OK) return;
  r->source = DVR_SOURCE_NONE;
  r->chosen_index = -1;
  r->chosen_score = std::numeric_limits<float>::quiet_NaN();
  r->n_poses = 0;
  std::memset(r->trajectory, 0, sizeof r->trajectory);
  for (float& v : r->sub_scores) v = std::numeric_limits<float>::quiet_NaN();
}

void read_result(const dvr_planner* h, dvr_result* r) {
  const dvr::Planner& p = *h->planner;
  const dvr::Session& s = p.cycle();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const uint32_t size = r->struct_size;
  std::memset(r, 0, sizeof *r);
  r->struct_size = size;
  r->status = DVR_CYCLE_OK;
  r->cycle = p.cycles() - 1;
  r->source = DVR_SOURCE_E2E;
  r->chosen_index = -1;
  r->n_metrics = static_cast<int32_t>(h->metrics.size());
  for (float& v : r->sub_scores) v = nan;
  r->e2e_score = nan;
  r->vla_score = nan;
  r->arbiter_reason = DVR_ARBITER_NO_VLA_BRANCH;
  r->vla_rate = static_cast<int32_t>(p.vla_rate());
  r->vla_pass = -1;
  r->vla_input_cycle = -1;

  if (!p.input_error().empty()) {
    fail_cycle(r, DVR_CYCLE_INVALID_INPUT, p.input_error().c_str());
    apply_contract(r, false);
    return;
  }
  r->cycle_ms = s.last_run_ms();
  const dvr::Session::DeadlineReport& d = s.last_deadline();
  if (d.overrun) {
    const size_t nodes = h->node_stage.size();
    const size_t running = d.first_late_node == 0 ? 0 : std::min(d.first_late_node, nodes) - 1;
    r->deadline_overrun = 1;
    r->overrun_ms = d.over_ms;
    if (running < nodes) {
      copy_text(r->overrun_stage, DVR_NAME_CHARS, h->node_stage[running].c_str());
      copy_text(r->overrun_node, DVR_NODE_CHARS, s.plan().graph().nodes()[running].name.c_str());
    }
    if (d.stopped) {
      char why[DVR_REASON_CHARS];
      std::snprintf(why, sizeof why,
                    "the cycle passed its deadline of %.3f ms in stage %s (node %s) and was "
                    "stopped: no plan is returned",
                    d.deadline_ms, running < nodes ? h->node_stage[running].c_str() : "end",
                    running < nodes ? s.plan().graph().nodes()[running].name.c_str() : "");
      fail_cycle(r, DVR_CYCLE_DEADLINE_EXCEEDED, why);
      apply_contract(r, false);
      return;
    }
  }

  const dvr::VlaUsage& u = p.last_vla_usage();
  r->vla_pass = u.pass;
  r->vla_input_cycle = u.input_cycle;
  r->vla_age_ms = u.age_ms;
  r->vla_stale = u.stale ? 1 : 0;
  if (h->choice_index) {  // read_planning_result
    r->chosen_index = h->choice_index[0];
    r->chosen_score = h->choice_score[0];
    set_poses(r, h->choice_trajectory, h->poses);
    r->kept = h->filter_counts[0];
    r->dropped = h->filter_counts[1];
    r->all_dropped = h->all_dropped[0] != 0;
    r->candidates = static_cast<int32_t>(h->vocabulary);
    r->e2e_score = r->chosen_score;
    if (r->chosen_index >= 0 && r->chosen_index < h->vocabulary)
      for (int64_t m = 0; m < h->metrics_per_entry; ++m)
        r->sub_scores[m] = h->scores[r->chosen_index * h->metrics_per_entry + m];
    if (h->choice_status) {
      r->valid = h->choice_status[1];
      r->informative = h->choice_status[2];
      char why[DVR_REASON_CHARS];
      if (h->choice_status[0] != static_cast<int32_t>(dvr::ChoiceStatus::ok)) {
        std::snprintf(why, sizeof why,
                      "none of the %lld candidates has finite waypoints, sub-scores and score: no "
                      "plan is returned",
                      static_cast<long long>(h->vocabulary));
        fail_cycle(r, DVR_CYCLE_NO_VALID_CANDIDATE, why);
      } else if (r->informative == 0) {
        std::snprintf(why, sizeof why,
                      "the drivable-area filter could judge none of the %lld candidates (no "
                      "waypoint projects into the mask of camera %s): the filter is effectively "
                      "off, so no plan is returned",
                      static_cast<long long>(h->vocabulary), h->drivable_camera.c_str());
        fail_cycle(r, DVR_CYCLE_FILTER_INACTIVE, why);
      }
    }
  }
  // read_vla_outcome.
  bool vla_scored = false;
  if (!h->decision) {
    if (h->vla_trajectory && !h->choice_index) {
      r->source = DVR_SOURCE_VLA;
      set_poses(r, h->vla_trajectory, h->vla_poses);
    }
  } else {
    vla_scored = true;
    const auto reason = static_cast<dvr::ArbiterReason>(h->decision[1]);
    r->arbiter_reason = h->decision[1];
    r->vla_available = reason == dvr::ArbiterReason::vla_scores_higher ||
                       reason == dvr::ArbiterReason::e2e_scores_higher ||
                       reason == dvr::ArbiterReason::tie;
    if (r->vla_available) r->vla_score = h->vla_rank_score[0];  // only a score that was offered
    set_poses(r, h->arbiter_trajectory, h->arbiter_poses);
    r->chosen_score = h->arbiter_score[0];
    if (h->decision[0] == 1) {
      r->source = DVR_SOURCE_VLA;
      r->chosen_index = -1;
      for (int64_t m = 0; m < DVR_MAX_METRICS; ++m)
        r->sub_scores[m] = m < h->vla_metrics ? h->vla_scores[m] : nan;
    }
    if (h->decision[0] < 0) {
      r->source = DVR_SOURCE_NONE;
      r->chosen_index = -1;
    }
  }
  apply_contract(r, vla_scored);
}

// The two open calls: the output and version checks, then `refused` (a null argument's message)
// or a handle over the file `open()` maps.
template <class Open>
dvr_status open_handle(const char* call, uint32_t api_version, dvr_planner** out,
                       const char* refused, Open&& open) {
  if (!out) {
    char msg[80];
    std::snprintf(msg, sizeof msg, "%s: out is null", call);
    return fail(nullptr, DVR_ERR_INVALID_ARGUMENT, msg);
  }
  *out = nullptr;
  if (check_api(api_version) != DVR_OK) return DVR_ERR_ABI;
  if (refused) return fail(nullptr, DVR_ERR_INVALID_ARGUMENT, refused);
  return guarded(nullptr, DVR_ERR_FORMAT, [&] {
    std::unique_ptr<dvr_planner> h(new dvr_planner());
    h->model = open();
    *out = h.release();
    return DVR_OK;
  });
}

// A caller's buffer for input `p` must hold exactly its bytes.
dvr_status check_input_bytes(dvr_planner* h, const Port& p, size_t bytes) {
  if (bytes == p.desc->nbytes) return DVR_OK;
  char msg[200];
  std::snprintf(msg, sizeof msg, "input '%s' holds %llu bytes, the buffer %zu", p.name.c_str(),
                static_cast<unsigned long long>(p.desc->nbytes), bytes);
  return fail(h, DVR_ERR_INVALID_ARGUMENT, msg);
}

// A caller's dvr_tensor_info to fill.
dvr_status check_info(const dvr_planner* h, const dvr_tensor_info* info) {
  dvr_planner* mh = const_cast<dvr_planner*>(h);
  if (!info) return fail(mh, DVR_ERR_INVALID_ARGUMENT, "info is null");
  return check_size(mh, info->struct_size, sizeof(dvr_tensor_info), "dvr_tensor_info");
}

// A result to read: the last dvr_run_cycle handled a cycle.
dvr_status need_result(const dvr_planner* h) {
  if (h->cycle_handled) return DVR_OK;
  return fail(const_cast<dvr_planner*>(h), DVR_ERR_STATE,
              "no result: no cycle has run since compile, or the last dvr_run_cycle failed");
}

}  // namespace

extern "C" {

uint32_t dvr_api_version(void) { return DVR_API_VERSION; }

const char* dvr_version_string(void) {
  static char text[200];
  static const bool once = [] {
    const dvr::BuildInfo& b = dvr::build_info();
    std::snprintf(text, sizeof text, "%s (%s, %s)", b.version, b.revision, b.compiler);
    return true;
  }();
  (void)once;
  return text;
}

const char* dvr_status_name(dvr_status status) {
  switch (status) {
    case DVR_OK:
      return "ok";
    case DVR_ERR_INVALID_ARGUMENT:
      return "invalid_argument";
    case DVR_ERR_IO:
      return "io";
    case DVR_ERR_FORMAT:
      return "format";
    case DVR_ERR_BUDGET:
      return "budget";
    case DVR_ERR_UNSUPPORTED:
      return "unsupported";
    case DVR_ERR_STATE:
      return "state";
    case DVR_ERR_ABI:
      return "abi";
    case DVR_ERR_INTERNAL:
      return "internal";
  }
  return "unknown";
}

const char* dvr_cycle_status_name(int32_t cycle_status) {
  if (cycle_status < 0 || cycle_status > DVR_CYCLE_DEADLINE_EXCEEDED) return "unknown";
  return dvr::cycle_status_name(static_cast<dvr::CycleStatus>(cycle_status));
}

const char* dvr_last_error(void) { return t_last_error; }

void dvr_options_init(dvr_options* o) {
  if (!o) return;
  std::memset(o, 0, sizeof *o);
  const dvr::PlannerOptions d;
  o->struct_size = sizeof *o;
  o->budget_bytes = d.session.budget_bytes;
  o->budget_includes_weights = d.session.budget_includes_weights;
  o->threads = d.session.threads;
  o->isa = DVR_ISA_BEST;
  o->profile = DVR_PROFILE_EXACT;
  o->vla_rate = static_cast<int32_t>(d.vla);
  o->vla_every = d.vla_every;
  o->vla_threads = d.vla_threads;
  o->staleness_ms = d.staleness_ms;
  o->deadline_ms = d.deadline_ms;
  o->stop_at_deadline = d.stop_at_deadline;
  o->profiling = d.session.profiling;
  o->spin_us = d.session.spin_us;
  o->fifo_priority = d.session.fifo_priority;
  o->prefault = d.session.prefault;
  o->lock_memory = d.session.lock_memory;
  o->huge_pages = d.session.huge_pages;
  o->warm_up = d.session.warm_up;
}

void dvr_image_init(dvr_image* image) {
  if (!image) return;
  std::memset(image, 0, sizeof *image);
  image->struct_size = sizeof *image;
  image->format = DVR_PIXEL_RGB;
}

void dvr_tensor_info_init(dvr_tensor_info* info) {
  if (!info) return;
  std::memset(info, 0, sizeof *info);
  info->struct_size = sizeof *info;
}

void dvr_result_init(dvr_result* result) {
  if (!result) return;
  std::memset(result, 0, sizeof *result);
  result->struct_size = sizeof *result;
}

void dvr_candidate_init(dvr_candidate* candidate) {
  if (!candidate) return;
  std::memset(candidate, 0, sizeof *candidate);
  candidate->struct_size = sizeof *candidate;
}

dvr_status dvr_open_file(const char* path, int verify, uint32_t api_version, dvr_planner** out) {
  return open_handle("dvr_open_file", api_version, out,
                     path ? nullptr : "dvr_open_file: path is null", [&] {
                       dvr::OpenOptions o;
                       o.verify_checksums = verify != 0;
                       return dvr::ModelFile::open(path, o);
                     });
}

dvr_status dvr_open_memory(const void* bytes, size_t size, int verify, uint32_t api_version,
                           dvr_planner** out) {
  return open_handle("dvr_open_memory", api_version, out,
                     bytes ? nullptr : "dvr_open_memory: bytes is null", [&] {
                       dvr::OpenOptions o;
                       o.verify_checksums = verify != 0;
                       return dvr::ModelFile::open_memory(bytes, size, "(model in memory)", o);
                     });
}

void dvr_close(dvr_planner* planner) {
  if (!planner) return;
  delete planner;  // ~Planner joins the VLA worker
}

const char* dvr_planner_error(const dvr_planner* planner) { return planner ? planner->error : ""; }

dvr_status dvr_compile(dvr_planner* h, const dvr_options* o) {
  if (!h) return fail(nullptr, DVR_ERR_INVALID_ARGUMENT, "dvr_compile: the planner handle is null");
  if (!o) return fail(h, DVR_ERR_INVALID_ARGUMENT, "dvr_compile: options is null");
  if (check_size(h, o->struct_size, sizeof(dvr_options), "dvr_options") != DVR_OK)
    return DVR_ERR_ABI;
  auto bad = [&](const char* what) { return fail(h, DVR_ERR_INVALID_ARGUMENT, what); };
  if (o->threads < 0) return bad("dvr_options.threads must be >= 0");
  if (o->isa < DVR_ISA_BEST || o->isa > DVR_ISA_NEON_I8MM) return bad("dvr_options.isa is unknown");
  if (o->profile != DVR_PROFILE_EXACT && o->profile != DVR_PROFILE_FAST)
    return bad("dvr_options.profile is unknown");
  if (o->vla_rate < DVR_VLA_OFF || o->vla_rate > DVR_VLA_ASYNC)
    return bad("dvr_options.vla_rate is unknown");
  if (o->n_cpus < 0 || (o->n_cpus > 0 && !o->cpus))
    return bad("dvr_options.cpus is null but n_cpus is not 0");
  if (o->vla_threads < 0) return bad("dvr_options.vla_threads must be >= 0");
  return guarded(h, DVR_ERR_INVALID_ARGUMENT, [&] {
    dvr::PlannerOptions po;
    dvr::SessionOptions& so = po.session;
    so.budget_bytes = o->budget_bytes;
    so.budget_includes_weights = o->budget_includes_weights != 0;
    so.threads = o->threads;
    if (o->isa != DVR_ISA_BEST) so.level = static_cast<dvr::Level>(o->isa);
    so.profile = o->profile == DVR_PROFILE_FAST ? dvr::Profile::fast : dvr::Profile::exact;
    so.profiling = o->profiling != 0;
    so.spin_us = o->spin_us;
    so.fifo_priority = o->fifo_priority;
    so.cpus.assign(o->cpus, o->cpus + o->n_cpus);
    so.prefault = o->prefault != 0;
    so.lock_memory = o->lock_memory != 0;
    so.huge_pages = o->huge_pages != 0;
    so.warm_up = o->warm_up != 0;
    po.vla = static_cast<dvr::VlaRate>(o->vla_rate);
    po.vla_every = o->vla_every;
    po.vla_threads = o->vla_threads;
    po.staleness_ms = o->staleness_ms;
    po.deadline_ms = o->deadline_ms;
    po.stop_at_deadline = o->stop_at_deadline != 0;
    // The old plans (and their locked pages and threads) go first: a failed compile leaves the
    // handle uncompiled.
    h->planner.reset();
    static_cast<Resolved&>(*h) = Resolved{};
    h->cycle_handled = false;
    std::unique_ptr<dvr::Planner> p = dvr::Planner::create(h->model, po);
    h->planner = std::move(p);
    try {
      resolve(h);
    } catch (const dvr::Error& e) {
      h->planner.reset();
      static_cast<Resolved&>(*h) = Resolved{};
      return fail(h, DVR_ERR_UNSUPPORTED, e.what());
    } catch (...) {
      h->planner.reset();
      static_cast<Resolved&>(*h) = Resolved{};
      throw;
    }
    return DVR_OK;
  });
}

dvr_status dvr_tensor_count(const dvr_planner* h, int is_output, size_t* count) {
  if (const dvr_status st = need_compiled(h)) return st;
  if (!count) return fail(const_cast<dvr_planner*>(h), DVR_ERR_INVALID_ARGUMENT, "count is null");
  *count = is_output ? h->outputs.size() : h->inputs.size();
  return DVR_OK;
}

dvr_status dvr_tensor_at(const dvr_planner* h, int is_output, size_t index, dvr_tensor_info* info) {
  if (const dvr_status st = need_compiled(h)) return st;
  if (const dvr_status st = check_info(h, info)) return st;
  const std::vector<Port>& ports = is_output ? h->outputs : h->inputs;
  if (index >= ports.size())
    return fail(const_cast<dvr_planner*>(h), DVR_ERR_INVALID_ARGUMENT, "tensor index out of range");
  fill_info(ports[index], info);
  return DVR_OK;
}

dvr_status dvr_tensor_find(const dvr_planner* h, int is_output, const char* name,
                           dvr_tensor_info* info) {
  if (const dvr_status st = need_compiled(h)) return st;
  if (const dvr_status st = check_info(h, info)) return st;
  const Port* p = find_port(is_output ? h->outputs : h->inputs, name);
  if (!p) return unknown_name(h, is_output ? "output" : "input", name);
  fill_info(*p, info);
  return DVR_OK;
}

dvr_status dvr_metric_name(const dvr_planner* h, size_t index, const char** name) {
  if (const dvr_status st = need_compiled(h)) return st;
  dvr_planner* mh = const_cast<dvr_planner*>(h);
  if (!name) return fail(mh, DVR_ERR_INVALID_ARGUMENT, "name is null");
  if (index >= h->metrics.size())
    return fail(mh, DVR_ERR_INVALID_ARGUMENT, "metric index out of range");
  *name = h->metrics[index].c_str();
  return DVR_OK;
}

dvr_status dvr_bind_image(dvr_planner* h, const char* name, const dvr_image* image) {
  if (const dvr_status st = need_compiled(h)) return st;
  const Port* p = find_port(h->inputs, name);
  if (!p) return unknown_name(h, "input", name);
  if (image && check_size(h, image->struct_size, sizeof(dvr_image), "dvr_image") != DVR_OK)
    return DVR_ERR_ABI;
  const dvr::Tensor& t = *p->desc;
  if (t.dtype != dvr::DType::u8 || t.shape.size() != 3 || t.shape[2] != 3)
    return unknown_name(h, "camera image input", name);
  dvr::ImageView v;
  if (image) {
    if (image->width != t.shape[1] || image->height != t.shape[0]) {
      char msg[200];
      std::snprintf(msg, sizeof msg, "input '%s' is %lld x %lld pixels, the image is %d x %d", name,
                    static_cast<long long>(t.shape[1]), static_cast<long long>(t.shape[0]),
                    image->width, image->height);
      return fail(h, DVR_ERR_INVALID_ARGUMENT, msg);
    }
    if (image->format < DVR_PIXEL_RGB || image->format > DVR_PIXEL_NV12)
      return fail(h, DVR_ERR_INVALID_ARGUMENT, "dvr_image.format is unknown");
    v.format = static_cast<dvr::PixelFormat>(image->format);
    v.data = image->data;
    v.uv = image->uv;
    const int64_t w = image->width;
    v.stride = image->stride ? image->stride : (v.format == dvr::PixelFormat::nv12 ? w : 3 * w);
    v.uv_stride = image->uv_stride ? image->uv_stride : (w + 1) / 2 * 2;
    if (const char* why = dvr::image_view_error(v, image->height, image->width)) {
      char msg[200];
      std::snprintf(msg, sizeof msg, "input '%s': %s", name, why);
      return fail(h, DVR_ERR_INVALID_ARGUMENT, msg);
    }
  }
  return guarded(h, DVR_ERR_INVALID_ARGUMENT, [&] {
    h->planner->bind_image(p->name, image ? &v : nullptr);
    return DVR_OK;
  });
}

dvr_status dvr_bind_input(dvr_planner* h, const char* name, const void* data, size_t bytes) {
  if (const dvr_status st = need_compiled(h)) return st;
  const Port* p = find_port(h->inputs, name);
  if (!p) return unknown_name(h, "input", name);
  Binding& b = h->bindings[static_cast<size_t>(p - h->inputs.data())];
  if (!data) {
    b = Binding{};
    return DVR_OK;
  }
  if (const dvr_status st = check_input_bytes(h, *p, bytes)) return st;
  b = Binding{data, p->data, bytes};
  return DVR_OK;
}

dvr_status dvr_set_input(dvr_planner* h, const char* name, const void* data, size_t bytes) {
  if (const dvr_status st = need_compiled(h)) return st;
  const Port* p = find_port(h->inputs, name);
  if (!p) return unknown_name(h, "input", name);
  if (!data) return fail(h, DVR_ERR_INVALID_ARGUMENT, "dvr_set_input: data is null");
  if (const dvr_status st = check_input_bytes(h, *p, bytes)) return st;
  std::memcpy(p->data, data, bytes);
  return DVR_OK;
}

dvr_status dvr_run_cycle(dvr_planner* h, double time_ms, const dvr_pose* pose) {
  if (const dvr_status st = need_compiled(h)) return st;
  h->cycle_handled = false;
  dvr::CycleInfo info;
  info.time_ms = time_ms;
  if (pose) info.pose = {pose->x, pose->y, pose->yaw};
  if (!std::isfinite(info.time_ms) || !std::isfinite(info.pose.x) || !std::isfinite(info.pose.y) ||
      !std::isfinite(info.pose.yaw))
    return fail(h, DVR_ERR_INVALID_ARGUMENT, "dvr_run_cycle: the time and the pose must be finite");
  for (const Binding& b : h->bindings)
    if (b.from) std::memcpy(b.to, b.from, b.bytes);
  return guarded(h, DVR_ERR_INTERNAL, [&] {
    h->planner->run_cycle(info);
    h->cycle_handled = true;
    return DVR_OK;
  });
}

dvr_status dvr_read_result(const dvr_planner* h, dvr_result* result) {
  if (const dvr_status st = need_compiled(h)) return st;
  dvr_planner* mh = const_cast<dvr_planner*>(h);
  if (!result) return fail(mh, DVR_ERR_INVALID_ARGUMENT, "result is null");
  if (check_size(mh, result->struct_size, sizeof(dvr_result), "dvr_result") != DVR_OK)
    return DVR_ERR_ABI;
  if (const dvr_status st = need_result(h)) return st;
  read_result(h, result);
  return DVR_OK;
}

dvr_status dvr_read_topk(const dvr_planner* h, dvr_candidate* out, size_t capacity, size_t* count) {
  if (const dvr_status st = need_compiled(h)) return st;
  dvr_planner* mh = const_cast<dvr_planner*>(h);
  if (!count) return fail(mh, DVR_ERR_INVALID_ARGUMENT, "count is null");
  *count = 0;
  if (capacity > 0 && !out) return fail(mh, DVR_ERR_INVALID_ARGUMENT, "out is null");
  for (size_t i = 0; i < capacity; ++i)
    if (check_size(mh, out[i].struct_size, sizeof(dvr_candidate), "dvr_candidate") != DVR_OK)
      return DVR_ERR_ABI;
  if (const dvr_status st = need_result(h)) return st;
  const dvr::Planner& p = *h->planner;
  if (!h->choice_index || !p.input_error().empty() || p.cycle().last_deadline().stopped)
    return DVR_OK;  // nothing was scored
  for (int64_t j = 0; j < h->k && *count < capacity; ++j) {
    const int32_t i = h->topk[j];
    if (i < 0 || i >= h->vocabulary) continue;  // fewer candidates than k
    dvr_candidate& c = out[*count];
    const uint32_t size = c.struct_size;
    std::memset(&c, 0, sizeof c);
    c.struct_size = size;
    c.index = i;
    c.rank_score = h->rank_score[i];
    c.kept = h->keep[i] != 0;
    c.n_poses = static_cast<int32_t>(h->poses);
    std::memcpy(c.trajectory, h->traj_pred + i * h->poses * 3,
                static_cast<size_t>(h->poses) * 3 * sizeof(float));
    c.n_metrics = static_cast<int32_t>(h->metrics_per_entry);
    std::memcpy(c.sub_scores, h->scores + i * h->metrics_per_entry,
                static_cast<size_t>(h->metrics_per_entry) * sizeof(float));
    ++*count;
  }
  return DVR_OK;
}

dvr_status dvr_output_data(const dvr_planner* h, const char* name, const void** data,
                           uint64_t* bytes) {
  if (const dvr_status st = need_compiled(h)) return st;
  dvr_planner* mh = const_cast<dvr_planner*>(h);
  if (!data || !bytes) return fail(mh, DVR_ERR_INVALID_ARGUMENT, "data or bytes is null");
  const Port* p = find_port(h->outputs, name);
  if (!p) return unknown_name(h, "output", name);
  *data = p->data;
  *bytes = p->desc->nbytes;
  return DVR_OK;
}

dvr_status dvr_wait_vla_idle(dvr_planner* h) {
  if (const dvr_status st = need_compiled(h)) return st;
  return guarded(h, DVR_ERR_INTERNAL, [&] {
    h->planner->wait_vla_idle();
    return DVR_OK;
  });
}

}  // extern "C"
