#include "runtime/worker_pool.h"

#include <linux/futex.h>
#include <pthread.h>
#include <sched.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <climits>
#include <cstring>

#include "kernels/core/error.h"

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace dvr {

namespace {

// The claim word: generation (20 bits) | slices of the run (22 bits) | next slice (22 bits).
// Holding the run's size in the same word as the claim means a thread decides "no more work" from
// the word it claims with, never from a field the next run may be rewriting.
constexpr int kNextBits = 22, kTotalBits = 22;
constexpr uint64_t kFieldMask = (uint64_t{1} << kNextBits) - 1;
constexpr uint32_t kGenerationMask = (uint32_t{1} << (64 - kNextBits - kTotalBits)) - 1;
constexpr uint32_t kMaxSlices = static_cast<uint32_t>(kFieldMask);

uint64_t pack(uint32_t generation, uint32_t total, uint32_t next) {
  return (uint64_t{generation & kGenerationMask} << (kNextBits + kTotalBits)) |
         (uint64_t{total} << kNextBits) | next;
}
uint32_t generation_of(uint64_t t) { return static_cast<uint32_t>(t >> (kNextBits + kTotalBits)); }
uint32_t total_of(uint64_t t) { return static_cast<uint32_t>((t >> kNextBits) & kFieldMask); }
uint32_t next_of(uint64_t t) { return static_cast<uint32_t>(t & kFieldMask); }

void min_store(std::atomic<uint32_t>& a, uint32_t v) {
  uint32_t cur = a.load(std::memory_order_relaxed);
  while (v < cur && !a.compare_exchange_weak(cur, v, std::memory_order_relaxed)) {
  }
}

inline void cpu_relax() {
#if defined(__x86_64__)
  _mm_pause();
#elif defined(__aarch64__)
  __asm__ __volatile__("yield" ::: "memory");
#endif
}

uint32_t* futex_word(std::atomic<uint32_t>& w) {
  static_assert(sizeof(std::atomic<uint32_t>) == sizeof(uint32_t), "futex word layout");
  return reinterpret_cast<uint32_t*>(&w);
}

void futex_wait(std::atomic<uint32_t>& w, uint32_t expected) {
  syscall(SYS_futex, futex_word(w), FUTEX_WAIT_PRIVATE, expected, nullptr, nullptr, 0);
}

void futex_wake_all(std::atomic<uint32_t>& w) {
  syscall(SYS_futex, futex_word(w), FUTEX_WAKE_PRIVATE, INT_MAX, nullptr, nullptr, 0);
}

// Pins the calling thread to `cpu` (0, or the error number).
int pin_current_thread(int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  return pthread_setaffinity_np(pthread_self(), sizeof set, &set);
}

// Puts the calling thread under SCHED_FIFO at `priority` (0, or the error number).
int set_fifo(int priority) {
  sched_param sp{};
  sp.sched_priority = priority;
  return pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
}

}  // namespace

int64_t WorkerPool::now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

std::vector<int> usable_cpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  std::vector<int> out;
  if (sched_getaffinity(0, sizeof set, &set) != 0) return out;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &set)) out.push_back(c);
  return out;
}

std::string format_cpu_list(const std::vector<int>& cpus) {
  std::string out;
  for (size_t i = 0; i < cpus.size(); ++i) {
    size_t e = i;  // a run of consecutive ascending CPUs is written as a range
    while (e + 1 < cpus.size() && cpus[e + 1] == cpus[e] + 1) ++e;
    if (!out.empty()) out += ",";
    out += std::to_string(cpus[i]);
    if (e > i) out += "-" + std::to_string(cpus[e]);
    i = e;
  }
  return out;
}

std::vector<int> parse_cpu_list(const std::string& text) {
  std::vector<int> out;
  auto fail = [&](const std::string& why) { throw Error("CPU list '" + text + "': " + why); };
  auto number = [&](const std::string& s) {
    if (s.empty() || s.size() > 4 || s.find_first_not_of("0123456789") != std::string::npos)
      fail("'" + s + "' is not a CPU number");
    const int v = std::stoi(s);
    if (v >= CPU_SETSIZE)
      fail("CPU " + s + " is beyond the largest CPU number " + std::to_string(CPU_SETSIZE - 1));
    return v;
  };
  if (text.empty()) fail("empty");
  size_t start = 0;
  while (start <= text.size()) {
    size_t comma = text.find(',', start);
    if (comma == std::string::npos) comma = text.size();
    const std::string item = text.substr(start, comma - start);
    const size_t dash = item.find('-');
    if (dash == std::string::npos) {
      out.push_back(number(item));
    } else {
      const int lo = number(item.substr(0, dash)), hi = number(item.substr(dash + 1));
      if (hi < lo) fail("range " + item + " runs backwards");
      for (int c = lo; c <= hi; ++c) out.push_back(c);
    }
    start = comma + 1;
  }
  std::vector<int> sorted = out;
  std::sort(sorted.begin(), sorted.end());
  if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end())
    fail("a CPU is listed twice");
  return out;
}

WorkerPool::WorkerPool(const WorkerPoolOptions& o)
    : threads_(o.threads), spin_us_(o.spin_us), fifo_priority_(o.fifo_priority) {
  if (threads_ < 1 || threads_ > 1024)
    throw Error("worker pool: " + std::to_string(threads_) + " threads");
  if (spin_us_ < 0 || spin_us_ > 1000000)
    throw Error("worker pool: spin budget " + std::to_string(spin_us_) + " us");
  if (o.fifo_priority < 0 || o.fifo_priority > 99)
    throw Error("scheduling priority " + std::to_string(o.fifo_priority) +
                " is outside SCHED_FIFO's 1 .. 99");
  if (!o.cpus.empty()) {
    const std::vector<int> allowed = usable_cpus();
    for (int c : o.cpus)
      if (std::find(allowed.begin(), allowed.end(), c) == allowed.end())
        throw Error("CPU " + std::to_string(c) + " is not one this process may run on (" +
                    format_cpu_list(allowed) + ")");
    cpu0_ = o.cpus[0];
  }
  if (fifo_priority_ > 0) {
    // Try the policy on this thread and put the old one back: a refusal is reported here, at
    // compile, not from a worker thread.
    int old_policy = 0;
    sched_param old_param{};
    pthread_getschedparam(pthread_self(), &old_policy, &old_param);
    const int rc = set_fifo(fifo_priority_);
    if (rc != 0)
      throw Error("cannot run at SCHED_FIFO priority " + std::to_string(fifo_priority_) + ": " +
                  std::strerror(rc) +
                  (rc == EPERM
                       ? " (needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority)"
                       : ""));
    pthread_setschedparam(pthread_self(), old_policy, &old_param);
  }
  workers_.reserve(static_cast<size_t>(threads_ - 1));
  for (int t = 1; t < threads_; ++t) {
    const int cpu = o.cpus.empty() ? -1 : o.cpus[static_cast<size_t>(t) % o.cpus.size()];
    workers_.emplace_back([this, t, cpu] {
      if (cpu >= 0) pin_current_thread(cpu);             // checked above: the CPU is allowed
      if (fifo_priority_ > 0) set_fifo(fifo_priority_);  // checked above: permitted
      worker(t);
    });
  }
}

WorkerPool::~WorkerPool() {
  stop_.store(true, std::memory_order_seq_cst);
  generation_.fetch_add(1, std::memory_order_seq_cst);
  futex_wake_all(generation_);
  for (std::thread& w : workers_) w.join();
}

void WorkerPool::wait_change(std::atomic<uint32_t>& word, uint32_t seen,
                             std::atomic<uint32_t>& sleepers) const {
  if (word.load(std::memory_order_acquire) != seen) return;
  if (spin_us_ > 0) {
    const int64_t deadline = now_ns() + int64_t{spin_us_} * 1000;
    for (uint32_t i = 1;; ++i) {
      cpu_relax();
      if (word.load(std::memory_order_acquire) != seen) return;
      if ((i & 63) == 0 && now_ns() >= deadline) break;
    }
  }
  // Announce the sleep, then re-check: the waker changes the word before it reads the count
  // (both sequentially consistent), so one of the two always sees the other.
  sleepers.fetch_add(1, std::memory_order_seq_cst);
  while (word.load(std::memory_order_seq_cst) == seen) futex_wait(word, seen);
  sleepers.fetch_sub(1, std::memory_order_relaxed);
}

void WorkerPool::finish_slice(uint32_t task, uint32_t nth, bool ran) {
  if (ran && job_.task_end_ns) {
    std::atomic<int64_t>& end = job_.task_end_ns[task];
    const int64_t now = now_ns();
    int64_t prev = end.load(std::memory_order_relaxed);
    while (prev < now && !end.compare_exchange_weak(prev, now, std::memory_order_relaxed)) {
    }
  }
  const uint32_t finished = done_.fetch_add(1, std::memory_order_seq_cst) + 1;
  if (finished % nth == 0 && done_sleepers_.load(std::memory_order_seq_cst) > 0)
    futex_wake_all(done_);
}

void WorkerPool::close_run(uint32_t generation) {
  uint64_t t = ticket_.load(std::memory_order_acquire);
  while (generation_of(t) == (generation & kGenerationMask) && next_of(t) < total_of(t)) {
    const uint64_t closed = pack(generation, total_of(t), total_of(t));
    if (ticket_.compare_exchange_weak(t, closed, std::memory_order_acq_rel,
                                      std::memory_order_acquire)) {
      // The unclaimed slices count as finished: nobody will run them.
      done_.fetch_add(total_of(t) - next_of(t), std::memory_order_seq_cst);
      if (done_sleepers_.load(std::memory_order_seq_cst) > 0) futex_wake_all(done_);
      return;
    }
  }
}

void WorkerPool::take_slices(uint32_t generation) {
  const uint32_t nth = static_cast<uint32_t>(threads_);
  for (;;) {
    uint64_t t = ticket_.load(std::memory_order_acquire);
    for (;;) {
      if (generation_of(t) != (generation & kGenerationMask) || next_of(t) >= total_of(t)) return;
      if (ticket_.compare_exchange_weak(t, t + 1, std::memory_order_acq_rel,
                                        std::memory_order_acquire))
        break;
    }
    // Slice k of the run is ours; the run cannot end before we finish it, so job_ is stable.
    const uint32_t k = next_of(t);
    const size_t task = k / nth;
    const int part = static_cast<int>(k % nth);
    const uint32_t need = static_cast<uint32_t>(task) * nth;  // every slice of the tasks before
    for (uint32_t d = done_.load(std::memory_order_acquire); d < need;
         d = done_.load(std::memory_order_acquire))
      wait_change(done_, d, done_sleepers_);
    if (job_.deadline_ns != 0 && now_ns() > job_.deadline_ns) {
      // This slice starts after the deadline: note its task; with stop, skip it and close the
      // run so that nothing else starts (the slices already running finish).
      min_store(late_task_, static_cast<uint32_t>(task));
      if (job_.stop_at_deadline) {
        min_store(stopped_at_, static_cast<uint32_t>(task));
        close_run(generation);
        finish_slice(static_cast<uint32_t>(task), nth, /*ran=*/false);
        continue;
      }
    }
    job_.run(job_.ctx, task, ThreadSlice{part, threads_});
    finish_slice(static_cast<uint32_t>(task), nth, /*ran=*/true);
  }
}

void WorkerPool::worker(int) {
  uint32_t seen = 0;
  for (;;) {
    wait_change(generation_, seen, idle_sleepers_);
    seen = generation_.load(std::memory_order_acquire);
    if (stop_.load(std::memory_order_acquire)) return;
    take_slices(seen);
  }
}

PoolRunResult WorkerPool::run(const PoolJob& job) {
  const uint64_t total = static_cast<uint64_t>(job.tasks) * static_cast<uint64_t>(threads_);
  if (total > kMaxSlices)
    throw Error("worker pool: " + std::to_string(job.tasks) + " tasks x " +
                std::to_string(threads_) + " threads is more slices than a run holds (" +
                std::to_string(kMaxSlices) + ")");
  PoolRunResult result;
  result.tasks_run = job.tasks;
  result.late_task = job.tasks;
  if (total == 0) return result;
  // Thread 0 is whichever thread calls run(): pin it and set its policy when that thread changes.
  if ((cpu0_ >= 0 || fifo_priority_ > 0) &&
      !(has_caller_ && pthread_equal(caller_, pthread_self()))) {
    if (cpu0_ >= 0) {
      const int rc = pin_current_thread(cpu0_);
      if (rc != 0)
        throw Error("cannot pin the calling thread to CPU " + std::to_string(cpu0_) + ": " +
                    std::strerror(rc));
    }
    if (fifo_priority_ > 0) set_fifo(fifo_priority_);
    caller_ = pthread_self();
    has_caller_ = true;
  }
  if (job.task_end_ns)
    for (size_t i = 0; i < job.tasks; ++i) job.task_end_ns[i].store(0, std::memory_order_relaxed);
  // The previous run has ended (every slice claimed and finished): nobody reads job_ now.
  job_ = job;
  done_.store(0, std::memory_order_relaxed);
  late_task_.store(static_cast<uint32_t>(job.tasks), std::memory_order_relaxed);
  stopped_at_.store(static_cast<uint32_t>(job.tasks), std::memory_order_relaxed);
  const uint32_t generation = generation_.load(std::memory_order_relaxed) + 1;
  ticket_.store(pack(generation, static_cast<uint32_t>(total), 0), std::memory_order_seq_cst);
  generation_.store(generation, std::memory_order_seq_cst);
  if (idle_sleepers_.load(std::memory_order_seq_cst) > 0) futex_wake_all(generation_);
  take_slices(generation);
  for (uint32_t d = done_.load(std::memory_order_acquire); d < total;
       d = done_.load(std::memory_order_acquire))
    wait_change(done_, d, done_sleepers_);
  result.tasks_run = stopped_at_.load(std::memory_order_relaxed);
  result.stopped = result.tasks_run < job.tasks;
  result.late_task = late_task_.load(std::memory_order_relaxed);
  return result;
}

}  // namespace dvr
