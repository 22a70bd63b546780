// The session's worker pool (runtime/worker_pool.h): every slice runs once with its own
// ThreadSlice, a task starts only after every slice of the one before has finished, whatever the
// number of threads (more than the cores included) and however long a slice is held up.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "kernels/core/error.h"
#include "runtime/worker_pool.h"

namespace dvr {
namespace {

struct Recorder {
  int nth = 0;
  size_t tasks = 0;
  std::vector<std::atomic<int>> hits;      // [task * nth + k]: times slice k of task ran
  std::vector<std::atomic<int>> finished;  // [task]: slices of the task that have finished
  std::atomic<int> order_violations{0};
  std::atomic<int> wrong_nth{0};
  int sleep_task = -1, sleep_slice = -1;  // this slice sleeps, as a descheduled thread would
  int sleep_ms = 20;
  std::thread::id caller;          // the thread calling run()
  std::atomic<int> by_workers{0};  // slices run by a thread other than the caller

  Recorder(size_t t, int n) : nth(n), tasks(t), hits(t * static_cast<size_t>(n)), finished(t) {}

  static void run(void* ctx, size_t task, ThreadSlice ts) {
    Recorder& r = *static_cast<Recorder*>(ctx);
    if (ts.nth != r.nth || ts.ith < 0 || ts.ith >= r.nth) {
      r.wrong_nth.fetch_add(1);
      return;
    }
    if (task > 0 && r.finished[task - 1].load() != r.nth) r.order_violations.fetch_add(1);
    if (static_cast<int>(task) == r.sleep_task && ts.ith == r.sleep_slice)
      std::this_thread::sleep_for(std::chrono::milliseconds(r.sleep_ms));
    // A little work, so that the workers wake up in time to take slices.
    const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(2);
    while (std::chrono::steady_clock::now() < until) {
    }
    if (std::this_thread::get_id() != r.caller) r.by_workers.fetch_add(1);
    r.hits[task * static_cast<size_t>(r.nth) + static_cast<size_t>(ts.ith)].fetch_add(1);
    r.finished[task].fetch_add(1);
  }

  void reset() {
    for (auto& h : hits) h.store(0);
    for (auto& f : finished) f.store(0);
  }
};

void expect_each_slice_once(const Recorder& r, const std::string& what) {
  EXPECT_EQ(r.order_violations.load(), 0) << what;
  EXPECT_EQ(r.wrong_nth.load(), 0) << what;
  for (size_t i = 0; i < r.hits.size(); ++i)
    ASSERT_EQ(r.hits[i].load(), 1) << what << ": slice " << i;
}

TEST(WorkerPool, EverySliceOnceInTaskOrder) {
  for (int threads : {1, 2, 3, 8}) {
    for (int spin_us : {0, 50}) {
      WorkerPoolOptions o;
      o.threads = threads;
      o.spin_us = spin_us;
      WorkerPool pool(o);
      Recorder rec(37, threads);
      rec.caller = std::this_thread::get_id();
      PoolJob job;
      job.run = Recorder::run;
      job.ctx = &rec;
      job.tasks = rec.tasks;
#if defined(DVR_TEST_EMULATED)
      const int runs = 40;
#else
      const int runs = 300;
#endif
      for (int k = 0; k < runs; ++k) {
        rec.reset();
        pool.run(job);
        expect_each_slice_once(rec, std::to_string(threads) + " threads, spin " +
                                        std::to_string(spin_us) + " us, run " + std::to_string(k));
        if (::testing::Test::HasFailure()) return;
      }
      // The slices are shared out: with more than one thread the workers ran some of them.
      if (threads > 1)
        EXPECT_GT(rec.by_workers.load(), 0) << threads << " threads";
      else
        EXPECT_EQ(rec.by_workers.load(), 0);
    }
  }
}

TEST(WorkerPool, AHeldUpSliceDelaysOnlyWhatDependsOnIt) {
  WorkerPoolOptions o;
  o.threads = 3;
  WorkerPool pool(o);
  Recorder rec(5, 3);
  rec.sleep_task = 2;
  rec.sleep_slice = 1;
  PoolJob job;
  job.run = Recorder::run;
  job.ctx = &rec;
  job.tasks = rec.tasks;
  pool.run(job);
  expect_each_slice_once(rec, "held-up slice");
}

TEST(WorkerPool, TaskEndTimesAreOrderedAndInsideTheRun) {
  WorkerPoolOptions o;
  o.threads = 2;
  WorkerPool pool(o);
  Recorder rec(20, 2);
  std::unique_ptr<std::atomic<int64_t>[]> ends(new std::atomic<int64_t>[rec.tasks]);
  PoolJob job;
  job.run = Recorder::run;
  job.ctx = &rec;
  job.tasks = rec.tasks;
  job.task_end_ns = ends.get();
  const int64_t t0 = WorkerPool::now_ns();
  pool.run(job);
  const int64_t t1 = WorkerPool::now_ns();
  int64_t prev = t0;
  for (size_t i = 0; i < rec.tasks; ++i) {
    EXPECT_GE(ends[i].load(), prev) << "task " << i;
    prev = ends[i].load();
  }
  EXPECT_LE(prev, t1);
}

TEST(WorkerPool, DeadlineIsReportedAndCanStopTheRun) {
  for (int threads : {1, 2, 3}) {
    for (bool stop : {false, true}) {
      WorkerPoolOptions o;
      o.threads = threads;
      WorkerPool pool(o);
      Recorder rec(6, threads);
      rec.sleep_task = 2;  // slice 0 of task 2 sleeps 150 ms; the deadline is at 50 ms
      rec.sleep_slice = 0;
      rec.sleep_ms = 150;
      rec.caller = std::this_thread::get_id();
      PoolJob job;
      job.run = Recorder::run;
      job.ctx = &rec;
      job.tasks = rec.tasks;
      job.deadline_ns = WorkerPool::now_ns() + 50'000'000;
      job.stop_at_deadline = stop;
      const PoolRunResult r = pool.run(job);
      const std::string what = std::to_string(threads) + " threads, stop " + std::to_string(stop);
      EXPECT_EQ(r.late_task, 3u) << what;  // task 3 cannot start before task 2's long slice ends
      EXPECT_EQ(rec.order_violations.load(), 0) << what;
      if (!stop) {
        EXPECT_FALSE(r.stopped) << what;
        EXPECT_EQ(r.tasks_run, 6u) << what;
        expect_each_slice_once(rec, what);
      } else {
        EXPECT_TRUE(r.stopped) << what;
        EXPECT_EQ(r.tasks_run, 3u) << what;
        for (size_t task = 0; task < rec.tasks; ++task)
          EXPECT_EQ(rec.finished[task].load(), task < 3 ? threads : 0) << what << ": task " << task;
      }
    }
  }
  // A deadline that is not reached changes nothing.
  WorkerPoolOptions o;
  o.threads = 2;
  WorkerPool pool(o);
  Recorder rec(6, 2);
  PoolJob job;
  job.run = Recorder::run;
  job.ctx = &rec;
  job.tasks = rec.tasks;
  job.deadline_ns = WorkerPool::now_ns() + 60'000'000'000;
  job.stop_at_deadline = true;
  const PoolRunResult r = pool.run(job);
  EXPECT_FALSE(r.stopped);
  EXPECT_EQ(r.tasks_run, 6u);
  EXPECT_EQ(r.late_task, 6u);
  expect_each_slice_once(rec, "deadline not reached");
}

TEST(WorkerPool, ZeroTasksAndRepeatedConstruction) {
  for (int k = 0; k < 20; ++k) {
    WorkerPoolOptions o;
    o.threads = 4;
    WorkerPool pool(o);
    PoolJob job;
    job.run = Recorder::run;
    job.tasks = 0;
    pool.run(job);  // returns at once
  }
}

TEST(WorkerPool, RefusesBadOptions) {
  WorkerPoolOptions o;
  o.threads = 0;
  EXPECT_THROW(WorkerPool p(o), Error);
  o.threads = 2;
  o.spin_us = -1;
  EXPECT_THROW(WorkerPool p(o), Error);
  o.spin_us = 50;
  o.fifo_priority = 100;
  EXPECT_THROW(WorkerPool p(o), Error);
  o.fifo_priority = 0;
  o.cpus = {CPU_SETSIZE - 1};  // not in this process's affinity mask on any test machine
  try {
    WorkerPool p(o);
    FAIL() << "a CPU outside the affinity mask was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("is not one this process may run on"), std::string::npos)
        << e.what();
  }
}

TEST(WorkerPool, PinnedToTheUsableCpus) {
  const std::vector<int> cpus = usable_cpus();
  ASSERT_FALSE(cpus.empty());
  WorkerPoolOptions o;
  o.threads = 2;
  o.cpus = cpus;
  // Run from a fresh thread: run() pins its caller to cpus[0].
  std::thread t([&] {
    WorkerPool pool(o);
    Recorder rec(10, 2);
    PoolJob job;
    job.run = Recorder::run;
    job.ctx = &rec;
    job.tasks = rec.tasks;
    pool.run(job);
    expect_each_slice_once(rec, "pinned");
    cpu_set_t set;
    CPU_ZERO(&set);
    ASSERT_EQ(pthread_getaffinity_np(pthread_self(), sizeof set, &set), 0);
    EXPECT_EQ(CPU_COUNT(&set), 1);
    EXPECT_TRUE(CPU_ISSET(cpus[0], &set));
  });
  t.join();
}

TEST(WorkerPool, ParsesCpuLists) {
  EXPECT_EQ(parse_cpu_list("0-3,6"), (std::vector<int>{0, 1, 2, 3, 6}));
  EXPECT_EQ(parse_cpu_list("5,1"), (std::vector<int>{5, 1}));
  EXPECT_EQ(parse_cpu_list("7"), (std::vector<int>{7}));
  EXPECT_EQ(format_cpu_list({0, 1, 2, 3, 6}), "0-3,6");
  EXPECT_EQ(format_cpu_list({5, 1}), "5,1");
  EXPECT_EQ(format_cpu_list({}), "");
  EXPECT_EQ(parse_cpu_list(format_cpu_list({2, 3, 9, 10, 11, 0})),
            (std::vector<int>{2, 3, 9, 10, 11, 0}));
  for (const char* bad : {"", ",", "a", "1,,2", "3-1", "1,1", "0-2,2", "-1", "99999", "1-"})
    EXPECT_THROW(parse_cpu_list(bad), Error) << bad;
}

}  // namespace
}  // namespace dvr
