#pragma once
// The planner: planning cycles over a DiffVLA++ file with the VLA branch at one of two rates
// (ARCHITECTURE §9).
//
// - every cycle: one static plan holds the VLA branch, the E2E branch, the scoring of the VLA
//   trajectory and the arbiter (Branches::all). The outputs are bit-identical across ISA levels and
//   thread counts, like every exact plan.
// - asynchronously: two plans over the same mapped weights, each with its own arena and threads: a
//   cycle plan (the E2E branch, the scoring of a VLA trajectory given as an input, the arbiter;
//   Branches::e2e_scoring) that runs every cycle on the caller's thread, and a VLA plan
//   (Branches::vla) that a worker thread runs on a copy of a cycle's inputs, at most every
//   `vla_every` cycles and never twice at once. A finished VLA trajectory is published through a
//   double buffer with the time and ego pose of the inputs it came from; each cycle takes the
//   latest one, re-expresses it in the current ego frame (the SE(2) ego motion since its inputs) and
//   binds it, or marks it unavailable when it is older than `staleness_ms` (or there is none yet),
//   in which case the arbiter returns the E2E choice.
// - off: the E2E branch alone (diffvla run --no-vla).
// No heap allocation per cycle in any mode: the worker, its wake-up and the buffers exist from
// create() on.
#include <array>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "runtime/planning_result.h"
#include "runtime/session.h"

namespace dvr {

// The ego pose in a fixed odometry frame: position in metres, heading in radians
// (counter-clockwise from +x).
struct EgoPose {
  double x = 0, y = 0, yaw = 0;
};

// Re-expresses `poses` (x, y, heading) given in the ego frame at `from` in the ego frame at `to`:
//   p' = R(yaw_from - yaw_to) p + R(-yaw_to) (t_from - t_to),  h' = h + yaw_from - yaw_to
// with h' wrapped to (-pi, pi]. Computed in double precision with the IEEE-only sine and cosine
// of kernels/math/sincos_f64.h, rounded once to float, so it gives the same bits on every
// machine; `out` may be `traj`.
void reexpress_trajectory(const float* traj, int64_t poses, const EgoPose& from, const EgoPose& to,
                          float* out);
// The motion from `from` to `to` in the frame of `from`: (dx, dy, dyaw), dyaw wrapped.
EgoPose ego_motion(const EgoPose& from, const EgoPose& to);

enum class VlaRate : uint8_t { off, every_cycle, asynchronous };
const char* vla_rate_name(VlaRate r);

struct PlannerOptions {
  SessionOptions session;  // threads: every thread the planner uses
  VlaRate vla = VlaRate::every_cycle;  // off when the file has no VLA branch
  int vla_every = 4;                   // asynchronous: a VLA pass starts at most every N cycles
  int vla_threads = 0;  // asynchronous: the VLA plan's threads (0: half, at least 1); the cycle
                        // plan takes the others (at least 1)
  double staleness_ms = 2000;  // asynchronous: older VLA results are ignored
  // A per-cycle deadline for the cycle plan (ms; 0: none). A cycle that passes it reports the
  // overrun (stage, node, ms over) in its result; with stop_at_deadline no node starts after it
  // and the cycle fails with CycleStatus::deadline_exceeded (no plan is returned).
  double deadline_ms = 0;
  bool stop_at_deadline = false;
};

// One cycle's time (ms, any fixed origin) and ego pose, supplied by the caller.
struct CycleInfo {
  double time_ms = 0;
  EgoPose pose;
};

// Which VLA result a cycle's arbiter saw.
struct VlaUsage {
  bool available = false;   // a VLA trajectory was scored and offered to the arbiter
  bool stale = false;       // asynchronous: the latest result was past the staleness limit
  int64_t pass = -1;        // the VLA pass (0, 1, ...) that produced it
  int64_t input_cycle = -1; // the cycle whose inputs it was computed from
  double age_ms = 0;        // time since those inputs
  double pass_ms = 0;       // wall time of that pass
  EgoPose motion;           // ego motion applied (in the frame of those inputs)
  bool pass_running = false;  // asynchronous: a pass is running after this cycle
};

class Planner {
 public:
  // Maps the file, builds and compiles the plan(s) for `options` and, asynchronously, starts the
  // worker. A budget covers both arenas (and the constants) in the asynchronous mode.
  static std::unique_ptr<Planner> create(const std::string& path, const PlannerOptions& options,
                                         bool verify_checksums = true);
  // The same over a file already mapped (ModelFile::open or open_memory).
  static std::unique_ptr<Planner> create(std::shared_ptr<ModelFile> model, const PlannerOptions& options);
  ~Planner();
  Planner(const Planner&) = delete;
  Planner& operator=(const Planner&) = delete;

  VlaRate vla_rate() const { return rate_; }
  const PlannerOptions& options() const { return options_; }
  // The plan that runs every cycle: bind its inputs before run_cycle, read its outputs after.
  Session& cycle() { return *cycle_; }
  const Session& cycle() const { return *cycle_; }
  // Binds a camera image to the cycle plan (Session::bind_image). Asynchronously, a VLA pass
  // starts from a copy of it converted to packed RGB (kernels/image/pixel_format.h), the same bytes
  // the cycle plan reads, so the caller may reuse its buffer once run_cycle returns.
  void bind_image(const std::string& name, const ImageView* view);
  // The asynchronous mode's VLA plan (nullptr otherwise).
  const Session* vla_plan() const { return vla_.get(); }
  // Arena bytes of every plan together.
  uint64_t arena_bytes() const;

  // One planning cycle on the inputs bound to cycle(). First the bound inputs are validated
  // (ego_status: runtime/input_limits.h); a cycle whose inputs fail is not run, and its result has
  // status invalid_input. Asynchronously: hands these inputs to the worker when it is idle and a
  // pass is due, then binds the latest VLA result (re-expressed at info.pose) or marks it
  // unavailable, and runs the cycle plan.
  void run_cycle(const CycleInfo& info);
  const VlaUsage& last_vla_usage() const { return usage_; }
  // The last cycle's result: read_planning_result of the cycle plan, with the VLA trajectory the
  // arbiter saw and, asynchronously, which VLA result that was. Its status says whether it holds a
  // plan (the output contract: runtime/planning_result.h).
  PlanningResult read_result() const;
  // Blocks until no VLA pass is running.
  void wait_vla_idle();
  int64_t cycles() const { return cycle_count_; }
  // What read_result reads besides the cycle plan's outputs (for a reader that must not allocate,
  // include/diffvla/diffvla.h): why the last cycle's inputs were refused (empty: they were not),
  // the VLA trajectory the asynchronous cycle plan bound, and the navigation command of its pass.
  const std::string& input_error() const { return input_error_; }
  const std::array<float, 24>& bound_vla_trajectory() const { return bound_trajectory_; }
  int32_t used_vla_command() const { return used_command_; }

 private:
  Planner() = default;
  void worker_loop();
  void start_pass(const CycleInfo& info);
  void bind_checked_inputs();

  struct VlaResult {
    std::array<float, 24> trajectory{};
    double time_ms = 0;
    EgoPose pose;
    int64_t pass = -1, input_cycle = -1;
    double pass_ms = 0;
    int32_t command = -1;  // vla.command of the pass
  };

  PlannerOptions options_;
  VlaRate rate_ = VlaRate::off;
  std::unique_ptr<Session> cycle_;
  std::unique_ptr<Session> vla_;
  VlaUsage usage_;
  int64_t cycle_count_ = 0;
  int64_t last_start_cycle_ = -1;

  // Asynchronous state. The worker owns vla_ while busy_; results_[published_] is the latest
  // finished pass (published_ = -1: none yet), the other slot the one the worker writes next.
  std::thread worker_;
  std::mutex mu_;
  std::condition_variable wake_, idle_;
  bool busy_ = false, pending_ = false, stop_ = false;
  CycleInfo job_;
  int64_t job_cycle_ = -1, passes_ = 0;
  VlaResult results_[2];
  int published_ = -1;
  // Input copies for a pass: (cycle plan input, VLA plan input, bytes).
  struct InputCopy {
    const void* from;
    void* to;
    uint64_t bytes;
    const ImageView* view;  // the cycle plan's binding slot of an image input (else nullptr)
    int32_t h, w;
  };
  void (*image_to_rgb_)(const ImageView&, int32_t, int32_t, uint8_t*) = nullptr;
  std::vector<InputCopy> copies_;
  float* vla_trajectory_in_ = nullptr;  // the cycle plan's inputs
  int32_t* vla_available_in_ = nullptr;
  const float* vla_trajectory_out_ = nullptr;  // the VLA plan's outputs
  const int32_t* vla_command_out_ = nullptr;
  int32_t used_command_ = -1;  // vla.command of the result the last cycle used
  const float* ego_status_in_ = nullptr;  // the cycle plan's ego_status input, when it has one
  static constexpr size_t kInputErrorChars = 256;
  std::string input_error_;    // why the last cycle's inputs were refused (empty: they were not)
  std::array<float, 24> bound_trajectory_{};  // what the last cycle bound
};

}  // namespace dvr
