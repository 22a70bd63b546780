#pragma once
// The session: load a model file (mmap) -> compile a plan within a memory budget -> run cycles ->
// read results. After compile() a run performs no heap allocation.
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "graph/builders/builder.h"
#include "graph/calibration.h"
#include "graph/plan.h"
#include "kernels/core/level.h"
#include "kernels/core/profile.h"
#include "weights/model_file.h"

namespace dvr {

class WorkerPool;
struct ImageView;
struct KernelTable;

enum class Engine : uint8_t { pool, openmp };

// Unmaps a session's arena (an anonymous mapping of `bytes`).
struct ArenaUnmap {
  size_t bytes;
  void operator()(void* p) const;
};

struct SessionOptions {
  uint64_t budget_bytes = 0;             // 0: no limit
  bool budget_includes_weights = false;  // count the mapped weights against the budget
  int threads = 0;                       // 0: the CPUs this process may run on (its affinity mask)
  // The session's worker threads (runtime/worker_pool.h): how long a waiting thread spins before
  // it sleeps; the CPUs to pin thread t to (cpus[t % size]; thread 0 is the thread that compiles
  // and runs); a SCHED_FIFO priority for them (0: the default policy).
  int spin_us = 50;
  std::vector<int> cpus;
  int fifo_priority = 0;
  // pool: the session's worker pool (runtime/worker_pool.h). openmp: the former engine, one
  // OpenMP parallel region with a barrier after every node and a fixed slice per thread, kept to
  // compare against (bench/cotenant.sh); the same bytes, no deadlines, no pinning.
  Engine engine = Engine::pool;
  // Memory residency. prefault: read every page of the mapped weights at compile, so that no run
  // page-faults on them. lock_memory: mlock the weights, the constants and the arena (compile
  // throws, naming RLIMIT_MEMLOCK, when the kernel refuses). huge_pages: back an arena of 2 MiB or
  // more with transparent huge pages where the kernel allows (advice; never an error). warm_up:
  // run one cycle at the end of compile (on the zeroed inputs; the arena is zeroed again after), so
  // that the first real cycle is a steady one.
  bool prefault = true;
  bool lock_memory = false;
  bool huge_pages = true;
  bool warm_up = true;
  Profile profile = Profile::exact;
  std::optional<Level> level;            // default: the best level this CPU supports
  bool profiling = false;                // time every node of every run
  // The scene's camera calibration; default: the rig stored in the model file.
  std::optional<Calibration> calibration;
  // E2E: the caller supplies the drivable-area mask (input "drivable_mask", u8 [h, w], drivable
  // where non-zero) instead of the built-in network (graph/builders/builder.h).
  std::optional<std::pair<int64_t, int64_t>> drivable_mask_size;
  // E2E: also expose intermediate tensors as outputs (graph/builders/builder.h).
  bool expose_intermediates = false;
  // DiffVLA++: which branches the plan holds (graph/builders/builder.h).
  Branches branches = Branches::all;
};

// The threads a session with these options runs on: options.threads, else one per CPU of
// options.cpus, else one per CPU this process may run on.
int default_threads(const SessionOptions& options);

// A typed view of an arena tensor (an input to fill or an output to read).
struct TensorRef {
  void* data = nullptr;
  const Tensor* desc = nullptr;
  float* f32() const;  // throws unless the tensor is f32
  int64_t numel() const { return desc->numel(); }
  uint64_t nbytes() const { return desc->nbytes; }
};

class Session {
 public:
  // Maps and validates the file (checksums included unless verify_checksums is false).
  static std::unique_ptr<Session> load(const std::string& path, bool verify_checksums = true);
  // A session over a file another session has mapped (its plans share the weights).
  static std::unique_ptr<Session> attach(std::shared_ptr<ModelFile> model);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  // Builds the graph from the file's hyper-parameters, compiles the plan, allocates the arena and
  // binds every node. Throws dvr::Error (e.g. when the budget is too small, saying how much is
  // needed, or when the level is not supported by this CPU). May be called again to recompile.
  void compile(const SessionOptions& options);

  const ModelFile& model() const { return *model_; }
  const std::shared_ptr<ModelFile>& shared_model() const { return model_; }
  const Plan& plan() const;
  int threads() const { return threads_; }

  TensorRef input(const std::string& name);
  TensorRef output(const std::string& name) const;
  std::vector<std::string> input_names() const;
  std::vector<std::string> output_names() const;
  bool has_input(const std::string& name) const;
  bool has_output(const std::string& name) const;

  // Camera images read in place (kernels/image/pixel_format.h): binds the caller's image to the
  // u8 [h, w, 3] input `name`, so that every later run reads it there (in its pixel format, with
  // its strides) instead of the input's arena bytes; nullptr unbinds. The view is validated
  // against the input's size (dvr::Error names the problem) and copied; the pixels it points to
  // must stay valid while bound. compile() clears every binding.
  void bind_image(const std::string& name, const ImageView* view);
  // The binding slot of image input `name` (its data is nullptr while unbound; the address is
  // stable until the next compile), or nullptr when `name` is not an image input.
  const ImageView* image_binding(const std::string& name) const;
  // The kernels the plan was bound with.
  const KernelTable& kernels() const;

  // One cycle over the compiled plan on the session's threads. No heap allocation.
  void run();
  // Plan nodes [begin, end) on the calling thread alone, in plan order; no timing. Only a
  // one-thread session (threads() == 1) runs whole nodes this way; otherwise it throws. Running
  // every node in consecutive ranges is one run(): instruction counts per stage use it.
  void run_nodes(size_t begin, size_t end);

  // A time limit for each run (ms from the start of run(); 0: none). It is checked before every
  // node starts. Without `stop` a late run still runs to the end and last_deadline() says so;
  // with `stop` no node starts after the deadline (the nodes already running finish), so the
  // outputs of a stopped run are incomplete and must not be read as a result.
  void set_deadline(double ms, bool stop);
  struct DeadlineReport {
    double deadline_ms = 0;  // 0: no deadline was set
    bool overrun = false;    // the run (or a node start) passed the deadline
    bool stopped = false;    // ... and the run stopped before node `first_late_node`
    // The first node that started (or, stopped, would have started) after the deadline; the
    // deadline passed during the node before it. The node count when only the end was late.
    size_t first_late_node = 0;
    double over_ms = 0;  // run time - deadline, when overrun
  };
  const DeadlineReport& last_deadline() const { return deadline_report_; }

  // Wall time of the last run and, with profiling on, of each node (ms, in plan order).
  double last_run_ms() const { return last_run_ms_; }
  const std::vector<double>& node_ms() const { return node_ms_; }

 private:
  Session() = default;
  TensorRef ref(int tensor) const;

  std::shared_ptr<ModelFile> model_;
  std::unique_ptr<Plan> plan_;
  void unlock_constants();
  std::unique_ptr<void, ArenaUnmap> arena_;
  std::vector<std::unique_ptr<Step>> steps_;
  std::vector<Step*> step_ptrs_;
  std::vector<double> node_ms_;
  std::unique_ptr<WorkerPool> pool_;
  std::unique_ptr<std::atomic<int64_t>[]> node_end_ns_;
  std::vector<std::pair<void*, size_t>> locked_constants_;  // page ranges mlock'ed
  // One binding slot per image input (graph tensor id, view), read by the steps that take it.
  std::vector<std::pair<int, std::unique_ptr<ImageView>>> image_views_;
  ImageView* image_slot(const std::string& name) const;  // nullptr: not an image input
  int threads_ = 1;
  bool profiling_ = false;
  double last_run_ms_ = 0;
  double deadline_ms_ = 0;
  bool stop_at_deadline_ = false;
  bool openmp_engine_ = false;
  DeadlineReport deadline_report_;
};

// FNV-1a 64-bit digest of bytes, for golden-output hashes.
uint64_t fnv1a64(const void* data, size_t n, uint64_t h = 1469598103934665603ull);

}  // namespace dvr
