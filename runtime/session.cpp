#include "runtime/session.h"

#include <omp.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>

#include "graph/builders/builder.h"
#include "graph/ops.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "kernels/image/pixel_format.h"
#include "kernels/registry.h"
#include "runtime/worker_pool.h"

namespace dvr {

float* TensorRef::f32() const {
  if (desc->dtype != DType::f32) throw Error("tensor '" + desc->name + "' is not f32");
  return static_cast<float*>(data);
}

void ArenaUnmap::operator()(void* p) const {
  if (p != nullptr) munmap(p, bytes);
}

namespace {

constexpr size_t kHugePage = size_t{2} << 20;

size_t page_size() {
  const long p = sysconf(_SC_PAGESIZE);
  return p > 0 ? static_cast<size_t>(p) : 4096;
}

// An anonymous mapping of at least `bytes` (zero-filled by the kernel), aligned to 2 MiB and
// advised for transparent huge pages when `huge` and it is that large. Null when bytes is 0.
std::unique_ptr<void, ArenaUnmap> map_arena(uint64_t bytes, bool huge);

}  // namespace

int default_threads(const SessionOptions& o) {
  if (o.threads > 0) return o.threads;
  if (!o.cpus.empty()) return static_cast<int>(o.cpus.size());
  return std::max<int>(1, static_cast<int>(usable_cpus().size()));
}

std::unique_ptr<Session> Session::load(const std::string& path, bool verify_checksums) {
  std::unique_ptr<Session> s(new Session());
  OpenOptions o;
  o.verify_checksums = verify_checksums;
  s->model_ = ModelFile::open(path, o);
  return s;
}

std::unique_ptr<Session> Session::attach(std::shared_ptr<ModelFile> model) {
  if (!model) throw Error("session: attach() needs a mapped model file");
  std::unique_ptr<Session> s(new Session());
  s->model_ = std::move(model);
  return s;
}

Session::~Session() { unlock_constants(); }

void Session::unlock_constants() {
  for (const auto& r : locked_constants_) munlock(r.first, r.second);
  locked_constants_.clear();
}

const Plan& Session::plan() const {
  if (!plan_) throw Error("session: compile() has not been called");
  return *plan_;
}

void Session::compile(const SessionOptions& options) {
  const Level level = options.level ? *options.level : best_level(host_cpu_features());
  const KernelTable& kernels = kernel_table(level, options.profile);  // throws if unsupported
  const int threads = default_threads(options);
  if (threads > 1024) throw Error("session: " + std::to_string(threads) + " threads is too many");
  if (options.engine == Engine::openmp && (!options.cpus.empty() || options.fifo_priority > 0))
    throw Error("session: the openmp engine takes neither a CPU list nor a priority");
  if (options.engine == Engine::openmp && deadline_ms_ > 0)
    throw Error("session: the openmp engine does not check deadlines");
  if (options.spin_us < 0 || options.spin_us > 1000000)
    throw Error("session: the spin budget must be 0 to 1000000 us, got " + std::to_string(options.spin_us));

  // A caller's rig is checked like a scene's or a file's: a degenerate camera would silently turn
  // the drivable-area filter off (docs/SCENE_FORMAT.md "Plausible values").
  if (options.calibration) validate_calibration(*options.calibration, "session: the calibration");
  PlanOptions po;
  po.budget_bytes = options.budget_bytes;
  po.budget_includes_weights = options.budget_includes_weights;
  po.threads = threads;
  po.profile = options.profile;
  po.level = level;
  BuildOptions bo;
  bo.calibration = options.calibration;
  bo.level = level;
  bo.drivable_mask_size = options.drivable_mask_size;
  bo.expose_intermediates = options.expose_intermediates;
  bo.branches = options.branches;
  auto plan = std::make_unique<Plan>(Plan::compile(build_graph(*model_, bo), po));

  const uint64_t arena_bytes = (plan->arena_bytes() + 63) / 64 * 64;
  std::unique_ptr<void, ArenaUnmap> arena = map_arena(arena_bytes, options.huge_pages);
  // Touch every page now, so that no run faults on the arena (the kernel's pages are zero already).
  if (arena_bytes) std::memset(arena.get(), 0, arena_bytes);
  char* base = static_cast<char*>(arena.get());
  if (options.prefault) model_->prefault();
  // The constants' pages locked for the new plan, unlocked again if compile fails below.
  struct LockedRanges {
    std::vector<std::pair<void*, size_t>> ranges;
    bool keep = false;
    ~LockedRanges() {
      if (!keep)
        for (const auto& r : ranges) munlock(r.first, r.second);
    }
  } locked;
  if (options.lock_memory) {
    model_->lock();
    if (arena_bytes && mlock(arena.get(), arena_bytes) != 0)
      throw Error("session: the arena: " + memory_lock_refusal(arena_bytes, errno));
    const size_t page = page_size();
    for (const Tensor& t : plan->graph().tensors()) {
      if (t.role != TensorRole::constant || t.nbytes == 0 || t.data == nullptr) continue;
      const uintptr_t lo = reinterpret_cast<uintptr_t>(t.data) / page * page;
      const uintptr_t hi = (reinterpret_cast<uintptr_t>(t.data) + t.nbytes + page - 1) / page * page;
      if (mlock(reinterpret_cast<void*>(lo), hi - lo) != 0)
        throw Error("session: the constant '" + t.name + "': " + memory_lock_refusal(hi - lo, errno));
      locked.ranges.emplace_back(reinterpret_cast<void*>(lo), hi - lo);
    }
  }

  const Graph& g = plan->graph();
  auto pointer_of = [&](int t) -> void* {
    const Tensor& tt = g.tensor(t);
    const PlannedTensor& pt = plan->tensors()[static_cast<size_t>(t)];
    if (pt.offset >= 0) return base + pt.offset;
    return const_cast<void*>(tt.data);
  };
  // A binding slot for every camera image input (u8 [h, w, 3]); the steps reading it get its address.
  std::vector<std::pair<int, std::unique_ptr<ImageView>>> views;
  for (size_t t = 0; t < g.tensors().size(); ++t) {
    const Tensor& tt = g.tensors()[t];
    if (tt.role == TensorRole::input && tt.dtype == DType::u8 && tt.shape.size() == 3 && tt.shape[2] == 3)
      views.emplace_back(static_cast<int>(t), std::make_unique<ImageView>());
  }
  auto view_of = [&](int t) -> const ImageView* {
    for (const auto& v : views)
      if (v.first == t) return v.second.get();
    return nullptr;
  };
  std::vector<std::unique_ptr<Step>> steps;
  for (size_t i = 0; i < g.nodes().size(); ++i) {
    const Node& n = g.nodes()[i];
    const PlannedNode& pn = plan->nodes()[i];
    BindContext ctx{n, g, kernels, {}, {}, nullptr, 0, threads};
    bool viewed = false;
    for (int in : n.inputs) viewed = viewed || view_of(in) != nullptr;
    if (viewed)
      for (int in : n.inputs) ctx.in_views.push_back(view_of(in));
    for (int in : n.inputs) ctx.in.push_back(pointer_of(in));
    for (int out : n.outputs) ctx.out.push_back(pointer_of(out));
    if (pn.scratch_offset >= 0) {
      ctx.scratch = base + pn.scratch_offset;
      ctx.scratch_bytes = pn.scratch_bytes;
    }
    steps.push_back(op_def(n.op).bind(ctx));
  }

  // The worker threads (the pool pins and prioritises them, and refuses CPUs or a priority it
  // may not use) are started last, so a refused option leaves the session as it was.
  WorkerPoolOptions wo;
  wo.threads = threads;
  wo.spin_us = options.spin_us;
  wo.cpus = options.cpus;
  wo.fifo_priority = options.fifo_priority;
  std::unique_ptr<WorkerPool> pool;
  if (options.engine == Engine::pool && (threads > 1 || !options.cpus.empty() || options.fifo_priority > 0))
    pool = std::make_unique<WorkerPool>(wo);
  pool_.reset();  // the old workers stop before the steps they ran are replaced
  pool_ = std::move(pool);
  node_end_ns_.reset(new std::atomic<int64_t>[steps.size() + 1]);

  // Locks do not nest: unlocking the replaced plan's pages may unlock pages the new constants
  // share with them, so the new ranges are locked again after (they were locked once already).
  unlock_constants();
  for (const auto& r : locked.ranges) mlock(r.first, r.second);
  locked_constants_ = std::move(locked.ranges);
  locked.keep = true;
  plan_ = std::move(plan);
  arena_ = std::move(arena);
  image_views_ = std::move(views);
  steps_ = std::move(steps);
  step_ptrs_.clear();
  for (auto& s : steps_) step_ptrs_.push_back(s.get());
  node_ms_.assign(steps_.size(), 0.0);
  threads_ = threads;
  profiling_ = options.profiling;
  openmp_engine_ = options.engine == Engine::openmp;
  if (options.warm_up && !steps_.empty()) {
    // One cycle on the zeroed inputs brings the code, the weights and the arena into the caches
    // and the TLBs; zeroing the arena again leaves the session as compile found it.
    run();
    if (arena_bytes) std::memset(arena_.get(), 0, arena_bytes);
    node_ms_.assign(steps_.size(), 0.0);
    last_run_ms_ = 0;
  }
}

ImageView* Session::image_slot(const std::string& name) const {
  const int t = plan().graph().find_tensor(name);
  for (const auto& v : image_views_)
    if (v.first == t) return v.second.get();
  return nullptr;
}

void Session::bind_image(const std::string& name, const ImageView* view) {
  ImageView* slot = image_slot(name);
  if (!slot) throw Error("session: the model has no camera image input '" + name + "'");
  if (view == nullptr) {
    *slot = ImageView{};
    return;
  }
  const Tensor& desc = plan_->graph().tensor(plan_->graph().find_tensor(name));
  if (view->data == nullptr) throw Error("session: input '" + name + "': the image has no pixels (null data)");
  if (const char* why = image_view_error(*view, desc.shape[0], desc.shape[1]))
    throw Error("session: input '" + name + "': " + why);
  *slot = *view;
}

const ImageView* Session::image_binding(const std::string& name) const { return image_slot(name); }

const KernelTable& Session::kernels() const {
  const PlanOptions& o = plan().options();
  return kernel_table(o.level, o.profile);
}

TensorRef Session::ref(int t) const {
  const PlannedTensor& pt = plan().tensors()[static_cast<size_t>(t)];
  TensorRef r;
  r.desc = &plan_->graph().tensor(t);
  r.data = static_cast<char*>(arena_.get()) + pt.offset;
  return r;
}

TensorRef Session::input(const std::string& name) {
  if (!has_input(name)) throw Error("session: the model has no input '" + name + "'");
  return ref(plan_->graph().find_tensor(name));
}

TensorRef Session::output(const std::string& name) const {
  if (!has_output(name)) throw Error("session: the model has no output '" + name + "'");
  return ref(plan_->graph().find_tensor(name));
}

bool Session::has_input(const std::string& name) const {
  const int t = plan().graph().find_tensor(name);
  return t >= 0 && plan_->graph().tensor(t).role == TensorRole::input;
}

bool Session::has_output(const std::string& name) const {
  const int t = plan().graph().find_tensor(name);
  return t >= 0 && plan_->graph().tensor(t).role == TensorRole::output;
}

std::vector<std::string> Session::input_names() const {
  std::vector<std::string> v;
  for (const Tensor& t : plan().graph().tensors())
    if (t.role == TensorRole::input) v.push_back(t.name);
  return v;
}

std::vector<std::string> Session::output_names() const {
  std::vector<std::string> v;
  for (const Tensor& t : plan().graph().tensors())
    if (t.role == TensorRole::output) v.push_back(t.name);
  return v;
}

namespace {

std::unique_ptr<void, ArenaUnmap> map_arena(uint64_t bytes, bool huge) {
  std::unique_ptr<void, ArenaUnmap> out(nullptr, ArenaUnmap{});
  if (bytes == 0) return out;
  const bool use_huge = huge && bytes >= kHugePage;
  const size_t align = use_huge ? kHugePage : page_size();
  const size_t size = (bytes + align - 1) / align * align;
  const size_t reserve = use_huge ? size + kHugePage : size;  // room to align the start
  void* p = mmap(nullptr, reserve, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (p == MAP_FAILED)
    throw Error("session: cannot allocate the arena (" + format_bytes(bytes) + "): " + std::strerror(errno));
  char* start = static_cast<char*>(p);
  if (use_huge) {
    const uintptr_t a = (reinterpret_cast<uintptr_t>(p) + kHugePage - 1) / kHugePage * kHugePage;
    char* aligned = reinterpret_cast<char*>(a);
    if (aligned > start) munmap(start, static_cast<size_t>(aligned - start));
    const size_t tail = static_cast<size_t>(start + reserve - (aligned + size));
    if (tail > 0) munmap(aligned + size, tail);
    start = aligned;
#if defined(MADV_HUGEPAGE)
    madvise(start, size, MADV_HUGEPAGE);  // advice: refused or unavailable changes nothing
#endif
  }
  out.reset(start);
  out.get_deleter().bytes = size;
  return out;
}

void run_step(void* steps, size_t i, ThreadSlice ts) { static_cast<Step* const*>(steps)[i]->run(ts); }

}  // namespace

void Session::set_deadline(double ms, bool stop) {
  if (!(ms >= 0 && ms <= 1e9)) throw Error("session: the deadline must be 0 to 1e9 ms");
  if (ms > 0 && openmp_engine_) throw Error("session: the openmp engine does not check deadlines");
  deadline_ms_ = ms;
  stop_at_deadline_ = stop && ms > 0;
}

void Session::run() {
  if (!plan_) throw Error("session: compile() has not been called");
  Step* const* steps = step_ptrs_.data();
  const size_t n = step_ptrs_.size();
  const int64_t t0 = WorkerPool::now_ns();
  const int64_t deadline = deadline_ms_ > 0 ? t0 + static_cast<int64_t>(deadline_ms_ * 1e6) : 0;
  size_t ran = n, late = n;
  if (threads_ == 1 && !pool_) {  // a one-thread pool exists only to pin or prioritise the caller
    for (size_t i = 0; i < n; ++i) {
      if (deadline != 0 && late == n && WorkerPool::now_ns() > deadline) {
        late = i;
        if (stop_at_deadline_) {
          ran = i;
          break;
        }
      }
      steps[i]->run({0, 1});
      if (profiling_) node_end_ns_[i].store(WorkerPool::now_ns(), std::memory_order_relaxed);
    }
  } else if (openmp_engine_) {
    // The former engine, kept to compare against under co-tenant loads: one OpenMP region, a
    // barrier after every node, thread t always computing slice t. No deadline checks.
    auto steps_of_thread = [&](ThreadSlice ts) {
      for (size_t i = 0; i < n; ++i) {
        steps[i]->run(ts);
#pragma omp barrier
        if (profiling_ && ts.ith == 0) node_end_ns_[i].store(WorkerPool::now_ns(), std::memory_order_relaxed);
      }
    };
#pragma omp parallel num_threads(threads_)
    steps_of_thread({omp_get_thread_num(), omp_get_num_threads()});
  } else {
    PoolJob job;
    job.run = run_step;
    job.ctx = const_cast<Step**>(steps);
    job.tasks = n;
    job.task_end_ns = profiling_ ? node_end_ns_.get() : nullptr;
    job.deadline_ns = deadline;
    job.stop_at_deadline = stop_at_deadline_;
    const PoolRunResult pr = pool_->run(job);
    ran = pr.tasks_run;
    late = pr.late_task;
  }
  const int64_t t1 = WorkerPool::now_ns();
  if (profiling_) {
    int64_t prev = t0;
    for (size_t i = 0; i < n; ++i) {
      const int64_t end = i < ran ? node_end_ns_[i].load(std::memory_order_relaxed) : prev;
      node_ms_[i] = static_cast<double>(end - prev) * 1e-6;
      prev = end;
    }
  }
  last_run_ms_ = static_cast<double>(t1 - t0) * 1e-6;
  deadline_report_ = DeadlineReport{};
  deadline_report_.deadline_ms = deadline_ms_;
  if (deadline != 0 && (late < n || t1 > deadline)) {
    deadline_report_.overrun = true;
    deadline_report_.stopped = ran < n;
    deadline_report_.first_late_node = late;
    deadline_report_.over_ms = static_cast<double>(t1 - deadline) * 1e-6;
  }
}

void Session::run_nodes(size_t begin, size_t end) {
  if (!plan_) throw Error("session: compile() has not been called");
  if (threads_ != 1) throw Error("session: run_nodes() needs a one-thread session");
  if (begin > end || end > step_ptrs_.size()) throw Error("session: run_nodes() range out of the plan");
  for (size_t i = begin; i < end; ++i) step_ptrs_[i]->run({0, 1});
}

uint64_t fnv1a64(const void* data, size_t n, uint64_t h) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace dvr
