#pragma once
// The session's own threads: a persistent pool that runs a plan as an ordered list of tasks, each
// cut into `nth` slices (ThreadSlice {k, nth}), with claimable slices instead of a barrier per
// node.
//
// Why not one OpenMP region with a barrier after every node: when a co-tenant deschedules one
// worker, every other worker spins at each barrier until it runs again, so a cycle of a few hundred
// nodes can cost a few hundred scheduler slices. Here every thread (the caller included) claims the
// next unclaimed slice in plan order and runs it, so the slices of a descheduled thread are taken
// by the others; a thread waits only for the slices of the previous task that are still running,
// spinning for a bounded time and then sleeping on a futex, so a waiting thread gives its core
// back instead of holding it.
//
// Exactness: slice k of task i always computes ThreadSlice {k, nth}, whichever thread runs it, and
// task i starts only when every slice of task i - 1 has finished, so the bytes a plan writes are
// those of the one-thread-per-slice order: they depend on sizes and nth alone. Scratch memory that
// a kernel indexes by ts.ith is used by one slice at a time.
#include <pthread.h>

#include <atomic>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

#include "kernels/core/slice.h"

namespace dvr {

struct WorkerPoolOptions {
  int threads = 1;        // slices per task and threads taking part (the caller is one of them)
  int spin_us = 50;       // how long a waiting thread spins before it sleeps (0: sleep at once)
  std::vector<int> cpus;  // empty: no pinning; else thread t runs on cpus[t % size] (thread 0 is
                          // the thread calling run(), pinned at its first run)
  int fifo_priority = 0;  // > 0: every thread of the pool (thread 0 from its first run) runs
                          // SCHED_FIFO at this priority
};

// One run: tasks 0 .. tasks-1, each cut into nth slices; run(ctx, task, ts) computes one slice.
struct PoolJob {
  void (*run)(void* ctx, size_t task, ThreadSlice ts) = nullptr;
  void* ctx = nullptr;
  size_t tasks = 0;
  // Optional (`tasks` entries): task_end_ns[i] = steady-clock time (ns, now_ns()) when the last
  // slice of task i finished.
  std::atomic<int64_t>* task_end_ns = nullptr;
  // Optional deadline (now_ns() clock; 0: none), checked whenever a slice is about to start. The
  // task of a slice that starts after it is noted in PoolRunResult::late_task; with
  // stop_at_deadline, no slice starts after it (the slices already running finish) and the run
  // returns early.
  int64_t deadline_ns = 0;
  bool stop_at_deadline = false;
};

struct PoolRunResult {
  size_t tasks_run = 0;  // tasks 0 .. tasks_run-1 ran in full (all of them unless stopped)
  bool stopped = false;  // the deadline stopped the run: task tasks_run ran in part or not at all
  // The first task with a slice that started after the deadline (tasks when none did): the
  // deadline passed while the task before it was running.
  size_t late_task = 0;
};

class WorkerPool {
 public:
  // Starts threads - 1 workers. Throws dvr::Error when a CPU of `cpus` is not one this process
  // may run on, or when the FIFO priority is refused (saying what permission it needs). A calling
  // thread pinned or prioritised by run() keeps that affinity and policy afterwards.
  explicit WorkerPool(const WorkerPoolOptions& options);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Runs `job` on the pool; the calling thread takes part. Returns when every slice has finished
  // (or, stopped at the deadline, every slice that started). No heap allocation. Not reentrant:
  // one run at a time per pool.
  PoolRunResult run(const PoolJob& job);

  int threads() const { return threads_; }

  // Steady-clock nanoseconds (the clock of PoolJob::task_end_ns).
  static int64_t now_ns();

 private:
  void worker(int index);
  void take_slices(uint32_t generation);
  void finish_slice(uint32_t task, uint32_t nth, bool ran);
  void close_run(uint32_t generation);
  // Waits until `word` differs from `seen` (spin, then futex).
  void wait_change(std::atomic<uint32_t>& word, uint32_t seen,
                   std::atomic<uint32_t>& sleepers) const;

  int threads_;
  int spin_us_;
  int fifo_priority_;
  int cpu0_ = -1;  // the CPU of thread 0 (the caller of run), or -1
  pthread_t caller_{};
  bool has_caller_ = false;
  std::vector<std::thread> workers_;

  // The current job (written by run() before the generation is published).
  PoolJob job_;

  // (generation << 32) | next slice to claim: a slice is claimed with a CAS that also checks the
  // generation, so a thread late for run g can never take a slice of run g + 1.
  alignas(64) std::atomic<uint64_t> ticket_{0};
  alignas(64) std::atomic<uint32_t> generation_{0};  // futex word of idle workers
  std::atomic<uint32_t> idle_sleepers_{0};
  std::atomic<uint32_t> late_task_{0};   // the first task that started after the deadline
  std::atomic<uint32_t> stopped_at_{0};  // the first task not run when stopped, else total tasks
  alignas(64) std::atomic<uint32_t> done_{0};  // finished slices of the current run (futex word)
  std::atomic<uint32_t> done_sleepers_{0};
  std::atomic<bool> stop_{false};
};

// The CPUs this process may run on (its affinity mask), ascending.
std::vector<int> usable_cpus();

// Writes a CPU list as parse_cpu_list reads it, consecutive CPUs as a range: {0,1,2,3,6} ->
// "0-3,6".
std::string format_cpu_list(const std::vector<int>& cpus);

// Parses a CPU list such as "0-3,6" (ascending or not, no duplicates). Throws dvr::Error naming
// the problem.
std::vector<int> parse_cpu_list(const std::string& text);

}  // namespace dvr
