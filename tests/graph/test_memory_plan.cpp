#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <random>

#include "graph/passes/memory_plan.h"

namespace dvr {
namespace {

TEST(MemoryPlan, DisjointLifetimesShareOneBuffer) {
  const std::vector<BufferRequest> req = {{1000, 0, 1}, {1000, 2, 3}, {1000, 4, 5}};
  const MemoryPlan p = plan_memory(req);
  EXPECT_TRUE(memory_plan_is_valid(req, p));
  EXPECT_EQ(p.arena_bytes, 1024u);
  EXPECT_EQ(p.lower_bound, 1024u);
}

TEST(MemoryPlan, ChainNeedsTwoBuffersAtATime) {
  // x0 -> x1 -> x2 -> x3: each step has its input and output alive.
  std::vector<BufferRequest> req;
  for (int i = 0; i < 4; ++i) req.push_back({4096, i, i + 1});
  const MemoryPlan p = plan_memory(req);
  EXPECT_TRUE(memory_plan_is_valid(req, p));
  EXPECT_EQ(p.lower_bound, 8192u);
  EXPECT_EQ(p.arena_bytes, 8192u);
}

TEST(MemoryPlan, OffsetsAreAligned) {
  const std::vector<BufferRequest> req = {{1, 0, 2}, {3, 0, 2}, {65, 1, 2}};
  const MemoryPlan p = plan_memory(req);
  for (uint64_t off : p.offsets) EXPECT_EQ(off % kArenaAlignment, 0u);
  EXPECT_TRUE(memory_plan_is_valid(req, p));
}

TEST(MemoryPlan, ValidityCheckCatchesAnOverlap) {
  const std::vector<BufferRequest> req = {{128, 0, 1}, {128, 1, 2}};
  MemoryPlan p;
  p.offsets = {0, 64};
  p.arena_bytes = 256;
  EXPECT_FALSE(memory_plan_is_valid(req, p));
  p.offsets = {0, 128};
  EXPECT_TRUE(memory_plan_is_valid(req, p));
}

// Lifetimes of a random DAG executed in order: every node reads 1-3 earlier tensors (mostly recent
// ones, sometimes long skips like residual connections) and writes one new tensor; plus a scratch
// buffer for some nodes.
std::vector<BufferRequest> random_graph(std::mt19937_64& rng, int nodes) {
  std::uniform_real_distribution<double> logsize(10.0, 22.0);  // 1 KiB .. 4 MiB
  std::vector<BufferRequest> req;
  std::vector<int> tensor_of_step;
  req.push_back({static_cast<uint64_t>(std::exp2(logsize(rng))), 0, 0});  // graph input
  for (int s = 0; s < nodes; ++s) {
    const int ninputs = 1 + static_cast<int>(rng() % 3);
    for (int k = 0; k < ninputs; ++k) {
      const int avail = static_cast<int>(req.size());
      int pick;
      if (rng() % 4 == 0) {
        pick = static_cast<int>(rng() % static_cast<uint64_t>(avail));  // long skip
      } else {
        pick = std::max(0, avail - 1 - static_cast<int>(rng() % 3));  // recent
      }
      if (req[static_cast<size_t>(pick)].first_step > s) continue;  // scratch of a later step
      req[static_cast<size_t>(pick)].last_step = std::max(req[static_cast<size_t>(pick)].last_step, s);
    }
    req.push_back({static_cast<uint64_t>(std::exp2(logsize(rng))), s, s});
    if (rng() % 5 == 0) req.push_back({static_cast<uint64_t>(std::exp2(logsize(rng))), s, s});
  }
  req.back().last_step = nodes - 1;  // the graph output
  return req;
}

TEST(MemoryPlan, RandomGraphsStayWithinTenPercentOfTheLowerBound) {
  std::mt19937_64 rng(20261214);
  double worst = 1.0;
  int graphs = 0;
#if defined(DVR_TEST_EMULATED)
  const int trials = 5;  // the planner is architecture-independent; x86 runs the full sweep
#else
  const int trials = 100;
#endif
  for (int nodes : {5, 20, 60, 200}) {
    for (int trial = 0; trial < trials; ++trial) {
      const std::vector<BufferRequest> req = random_graph(rng, nodes);
      const MemoryPlan p = plan_memory(req);
      ASSERT_TRUE(memory_plan_is_valid(req, p)) << "nodes " << nodes << " trial " << trial;
      ASSERT_GE(p.arena_bytes, p.lower_bound);
      const double ratio = static_cast<double>(p.arena_bytes) / static_cast<double>(p.lower_bound);
      worst = std::max(worst, ratio);
      EXPECT_LE(ratio, 1.10) << "nodes " << nodes << " trial " << trial;
      ++graphs;
    }
  }
  std::printf("worst arena / lower bound over %d random graphs: %.4f\n", graphs, worst);
}

}  // namespace
}  // namespace dvr
