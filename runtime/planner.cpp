#include "runtime/planner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "kernels/arbiter/arbiter.h"
#include "kernels/core/error.h"
#include "kernels/image/pixel_format.h"
#include "kernels/registry.h"
#include "kernels/math/sincos_f64.h"
#include "runtime/input_limits.h"
#include "runtime/worker_pool.h"

namespace dvr {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;
using math::sin_cos_f64;
using math::SinCos;

double wrap_angle(double a) {
  if (!std::isfinite(a)) return a;
  double w = std::remainder(a, kTwoPi);
  if (w <= -kPi) w += kTwoPi;
  if (w > kPi) w -= kTwoPi;
  return w;
}

double elapsed_ms(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

void reexpress_trajectory(const float* traj, int64_t poses, const EgoPose& from, const EgoPose& to,
                          float* out) {
  const double dyaw = wrap_angle(from.yaw - to.yaw);
  const SinCos r = sin_cos_f64(dyaw);
  const SinCos t = sin_cos_f64(wrap_angle(to.yaw));
  const double dx = from.x - to.x, dy = from.y - to.y;
  const double ox = t.cos * dx + t.sin * dy, oy = t.cos * dy - t.sin * dx;
  for (int64_t p = 0; p < poses; ++p) {
    const double x = traj[3 * p], y = traj[3 * p + 1], h = traj[3 * p + 2];
    out[3 * p] = static_cast<float>((r.cos * x - r.sin * y) + ox);
    out[3 * p + 1] = static_cast<float>((r.sin * x + r.cos * y) + oy);
    out[3 * p + 2] = static_cast<float>(wrap_angle(h + dyaw));
  }
}

EgoPose ego_motion(const EgoPose& from, const EgoPose& to) {
  const SinCos f = sin_cos_f64(wrap_angle(from.yaw));
  const double dx = to.x - from.x, dy = to.y - from.y;
  return {f.cos * dx + f.sin * dy, f.cos * dy - f.sin * dx, wrap_angle(to.yaw - from.yaw)};
}

const char* vla_rate_name(VlaRate r) {
  switch (r) {
    case VlaRate::off: return "off";
    case VlaRate::every_cycle: return "every_cycle";
    case VlaRate::asynchronous: return "asynchronous";
  }
  return "?";
}

std::unique_ptr<Planner> Planner::create(const std::string& path, const PlannerOptions& options,
                                         bool verify_checksums) {
  if (options.vla_every < 1) throw Error("planner: vla_every must be at least 1");
  if (!(options.staleness_ms >= 0)) throw Error("planner: the staleness limit must be >= 0 ms");
  OpenOptions o;
  o.verify_checksums = verify_checksums;
  return create(std::shared_ptr<ModelFile>(ModelFile::open(path, o)), options);
}

std::unique_ptr<Planner> Planner::create(std::shared_ptr<ModelFile> model, const PlannerOptions& options) {
  if (options.vla_every < 1) throw Error("planner: vla_every must be at least 1");
  if (!(options.staleness_ms >= 0)) throw Error("planner: the staleness limit must be >= 0 ms");
  std::unique_ptr<Planner> p(new Planner());
  p->options_ = options;
  p->input_error_.reserve(kInputErrorChars);
  p->cycle_ = Session::attach(std::move(model));
  p->cycle_->set_deadline(options.deadline_ms, options.stop_at_deadline);  // checks the value
  const ModelFile& m = p->cycle_->model();
  const bool diffvla = m.get_string("diffvla_pp.graph") == "diffvla_pp";
  const bool has_vla = diffvla && model_has_branch(m, "vla");
  const bool has_e2e = !diffvla || model_has_branch(m, "e2e");
  VlaRate rate = has_vla ? options.vla : VlaRate::off;
  if (rate == VlaRate::off && !has_e2e) rate = VlaRate::every_cycle;  // the VLA is all there is
  if (rate == VlaRate::asynchronous && !has_e2e) rate = VlaRate::every_cycle;
  p->rate_ = rate;
  SessionOptions so = options.session;
  if (rate != VlaRate::asynchronous) {
    so.branches = rate == VlaRate::off ? Branches::e2e : Branches::all;
    if (!diffvla) so.branches = Branches::all;
    p->cycle_->compile(so);
    p->bind_checked_inputs();
    return p;
  }

  const int total = default_threads(so);
  const int vla_threads =
      options.vla_threads > 0 ? options.vla_threads : std::max(1, total / 2);
  const int cycle_threads = std::max(1, total - vla_threads);
  so.threads = cycle_threads;
  // A CPU list long enough for both plans is split between them (the cycle plan first);
  // otherwise both use the whole list.
  std::vector<int> vla_cpus = so.cpus;
  if (static_cast<int>(so.cpus.size()) >= total) {
    vla_cpus.assign(so.cpus.begin() + cycle_threads, so.cpus.end());
    so.cpus.resize(static_cast<size_t>(cycle_threads));
  }
  so.branches = Branches::e2e_scoring;
  so.budget_bytes = 0;  // checked below, over both plans
  p->cycle_->compile(so);
  SessionOptions vo = so;
  vo.threads = vla_threads;
  vo.cpus = vla_cpus;
  vo.branches = Branches::vla;
  vo.drivable_mask_size.reset();
  vo.profiling = false;
  p->vla_ = Session::attach(p->cycle_->shared_model());
  p->vla_->compile(vo);
  const Plan& a = p->cycle_->plan();
  const Plan& b = p->vla_->plan();
  const uint64_t need = a.budget_need() + b.budget_need();
  if (options.session.budget_bytes > 0 && need > options.session.budget_bytes)
    throw Error("memory budget " + format_bytes(options.session.budget_bytes) +
                " is too small for the asynchronous planner: it needs " + format_bytes(need) +
                " (" + std::to_string(need) + " bytes: cycle plan arena " +
                format_bytes(a.arena_bytes()) + " + constants " + format_bytes(a.constant_bytes()) +
                ", VLA plan arena " + format_bytes(b.arena_bytes()) + " + constants " +
                format_bytes(b.constant_bytes()) +
                (options.session.budget_includes_weights
                     ? ", mapped weights " + format_bytes(a.weight_bytes()) + " in each count"
                     : std::string()) +
                ")");
  for (const std::string& name : p->vla_->input_names()) {
    TensorRef to = p->vla_->input(name);
    TensorRef from = p->cycle_->input(name);  // throws when the cycle plan lacks it
    if (from.nbytes() != to.nbytes())
      throw Error("planner: input '" + name + "' differs between the cycle and the VLA plans");
    // A camera image the caller binds to the cycle plan is converted from its binding instead.
    const ImageView* view = p->cycle_->image_binding(name);
    const Tensor& d = *to.desc;
    p->copies_.push_back({from.data, to.data, to.nbytes(), view,
                          view ? static_cast<int32_t>(d.shape[0]) : 0, view ? static_cast<int32_t>(d.shape[1]) : 0});
  }
  p->image_to_rgb_ = p->cycle_->kernels().image_to_rgb;
  p->vla_trajectory_in_ = p->cycle_->input("vla.trajectory").f32();
  p->vla_available_in_ = static_cast<int32_t*>(p->cycle_->input("vla.available").data);
  p->vla_trajectory_out_ = p->vla_->output("vla.trajectory").f32();
  p->vla_command_out_ = static_cast<const int32_t*>(p->vla_->output("vla.command").data);
  std::fill(p->vla_trajectory_in_, p->vla_trajectory_in_ + 24, 0.0f);
  *p->vla_available_in_ = 0;
  p->bind_checked_inputs();
  Planner* self = p.get();
  p->worker_ = std::thread([self] { self->worker_loop(); });
  return p;
}

void Planner::bind_checked_inputs() {
  if (!cycle_->has_input("ego_status")) return;
  TensorRef ego = cycle_->input("ego_status");
  if (ego.numel() != kEgoStatusValues)
    throw Error("planner: the plan's ego_status has " + std::to_string(ego.numel()) +
                " values, not " + std::to_string(kEgoStatusValues));
  ego_status_in_ = ego.f32();
}

Planner::~Planner() {
  if (worker_.joinable()) {
    {
      std::lock_guard<std::mutex> lk(mu_);
      stop_ = true;
    }
    wake_.notify_all();
    worker_.join();
  }
}

uint64_t Planner::arena_bytes() const {
  return cycle_->plan().arena_bytes() + (vla_ ? vla_->plan().arena_bytes() : 0);
}

void Planner::worker_loop() {
  for (;;) {
    CycleInfo job;
    int64_t job_cycle = 0, pass = 0;
    {
      std::unique_lock<std::mutex> lk(mu_);
      wake_.wait(lk, [this] { return stop_ || pending_; });
      if (stop_) return;
      pending_ = false;
      job = job_;
      job_cycle = job_cycle_;
      pass = passes_;
    }
    const auto t0 = std::chrono::steady_clock::now();
    vla_->run();
    const double ms = elapsed_ms(t0);
    // Only this thread changes published_, so it may read it unlocked; readers copy the published
    // slot under the lock while this thread fills the other one.
    const int slot = published_ == 0 ? 1 : 0;
    VlaResult& r = results_[slot];
    std::copy(vla_trajectory_out_, vla_trajectory_out_ + 24, r.trajectory.begin());
    r.time_ms = job.time_ms;
    r.pose = job.pose;
    r.pass = pass;
    r.input_cycle = job_cycle;
    r.pass_ms = ms;
    r.command = *vla_command_out_;
    {
      std::lock_guard<std::mutex> lk(mu_);
      published_ = slot;
      passes_ = pass + 1;
      busy_ = false;
    }
    idle_.notify_all();
  }
}

void Planner::start_pass(const CycleInfo& info) {
  // The worker is idle: the VLA plan's inputs are free to overwrite.
  for (const InputCopy& c : copies_) {
    if (c.view && c.view->data)
      image_to_rgb_(*c.view, c.h, c.w, static_cast<uint8_t*>(c.to));
    else
      std::memcpy(c.to, c.from, c.bytes);
  }
  {
    std::lock_guard<std::mutex> lk(mu_);
    busy_ = true;
    pending_ = true;
    job_ = info;
    job_cycle_ = cycle_count_;
  }
  last_start_cycle_ = cycle_count_;
  wake_.notify_one();
}

void Planner::bind_image(const std::string& name, const ImageView* view) { cycle_->bind_image(name, view); }

void Planner::wait_vla_idle() {
  if (!vla_) return;
  std::unique_lock<std::mutex> lk(mu_);
  idle_.wait(lk, [this] { return !busy_; });
}

void Planner::run_cycle(const CycleInfo& info) {
  usage_ = VlaUsage{};
  input_error_.clear();
  char why[160];
  if (ego_status_in_ && ego_status_problem(ego_status_in_, why, sizeof why)) {
    // Nothing runs on refused inputs: no cycle plan, no VLA pass started from them. The message
    // fits the capacity reserved at create, so a refused cycle allocates nothing either.
    char text[kInputErrorChars];
    std::snprintf(text, sizeof text, "ego_status: %s: the cycle was not run", why);
    input_error_.assign(text);
    ++cycle_count_;
    return;
  }
  if (rate_ == VlaRate::every_cycle) {
    usage_.available = true;
    usage_.input_cycle = cycle_count_;
    usage_.pass = cycle_count_;
  }
  if (rate_ == VlaRate::asynchronous) {
    // The latest finished pass first, then (when the worker is idle and a pass is due) a new pass
    // on this cycle's inputs: a result is used from the cycle after its inputs on, whatever the
    // timing.
    VlaResult latest;
    bool have, busy;
    {
      std::lock_guard<std::mutex> lk(mu_);
      have = published_ >= 0;
      if (have) latest = results_[published_];
      busy = busy_;
    }
    if (!busy && (last_start_cycle_ < 0 || cycle_count_ - last_start_cycle_ >= options_.vla_every))
      start_pass(info);
    {
      std::lock_guard<std::mutex> lk(mu_);
      usage_.pass_running = busy_;
    }
    if (have) {
      usage_.pass = latest.pass;
      usage_.input_cycle = latest.input_cycle;
      usage_.age_ms = info.time_ms - latest.time_ms;
      usage_.pass_ms = latest.pass_ms;
      usage_.motion = ego_motion(latest.pose, info.pose);
      usage_.stale = !(usage_.age_ms <= options_.staleness_ms);
      usage_.available = !usage_.stale;
    }
    used_command_ = usage_.available ? latest.command : -1;
    if (usage_.available)
      reexpress_trajectory(latest.trajectory.data(), 8, latest.pose, info.pose,
                           bound_trajectory_.data());
    else
      bound_trajectory_.fill(0.0f);
    std::copy(bound_trajectory_.begin(), bound_trajectory_.end(), vla_trajectory_in_);
    *vla_available_in_ = usage_.available ? 1 : 0;
  }
  cycle_->run();
  ++cycle_count_;
}

PlanningResult Planner::read_result() const {
  PlanningResult r;
  if (!input_error_.empty()) {
    r.status = CycleStatus::invalid_input;
    r.status_reason = input_error_;
    r.vla.rate = vla_rate_name(rate_);
    apply_output_contract(&r);
    return r;
  }
  const Session::DeadlineReport& d = cycle_->last_deadline();
  auto note_overrun = [&](PlanningResult* out) {
    if (!d.overrun) return;
    const size_t nodes = cycle_->plan().graph().nodes().size();
    const size_t running = d.first_late_node == 0 ? 0 : std::min(d.first_late_node, nodes) - 1;
    out->deadline_overrun = true;
    out->overrun_stage = node_stage(*cycle_, running);
    out->overrun_node = cycle_->plan().graph().nodes()[running].name;
    out->overrun_ms = d.over_ms;
  };
  if (d.stopped) {
    // The nodes after the deadline did not run: the outputs are incomplete and are not read.
    note_overrun(&r);
    char why[96];
    std::snprintf(why, sizeof why, "the cycle passed its deadline of %.3f ms", d.deadline_ms);
    r.status = CycleStatus::deadline_exceeded;
    r.status_reason = std::string(why) + " in stage " + r.overrun_stage + " (node " + r.overrun_node +
                      ") and was stopped: no plan is returned";
    r.vla.rate = vla_rate_name(rate_);
    apply_output_contract(&r);
    return r;
  }
  const int choice = cycle_->plan().graph().find_tensor("choice.index");
  if (choice >= 0) {
    r = read_planning_result(*cycle_);
  } else {
    read_vla_outcome(*cycle_, &r);
    apply_output_contract(&r);
  }
  r.vla.rate = vla_rate_name(rate_);
  if (rate_ == VlaRate::asynchronous) {
    r.vla.command = used_command_ >= 0 && used_command_ < kNavigationCommands
                        ? kNavigationCommandNames[used_command_]
                        : "";
  }
  if (rate_ == VlaRate::asynchronous && r.vla.scored) {
    r.vla.trajectory.clear();
    for (int p = 0; p < 8; ++p)
      r.vla.trajectory.push_back(
          {bound_trajectory_[3 * p], bound_trajectory_[3 * p + 1], bound_trajectory_[3 * p + 2]});
  }
  r.vla.available = usage_.available;
  r.vla.stale = usage_.stale;
  r.vla.pass = usage_.pass;
  r.vla.input_cycle = usage_.input_cycle;
  r.vla.age_ms = usage_.age_ms;
  r.vla.pass_ms = usage_.pass_ms;
  r.vla.motion[0] = usage_.motion.x;
  r.vla.motion[1] = usage_.motion.y;
  r.vla.motion[2] = usage_.motion.yaw;
  note_overrun(&r);
  return r;
}

}  // namespace dvr
