#pragma once
// Arena planning: places buffers with known lifetimes at offsets of one arena so that buffers
// alive at the same step never overlap. Greedy by size (largest first, each into the smallest gap
// that fits among the buffers it overlaps in time), tried with a few tie-breaking orders; the
// smallest arena wins. The lower bound is the largest total size of buffers alive at one step.
#include <cstdint>
#include <string>
#include <vector>

namespace dvr {

struct BufferRequest {
  uint64_t bytes = 0;
  int first_step = 0;  // first step that writes or reads it
  int last_step = 0;   // last step that reads it (inclusive)
};

struct MemoryPlan {
  std::vector<uint64_t> offsets;  // one per request, multiples of the alignment
  uint64_t arena_bytes = 0;
  uint64_t lower_bound = 0;
  std::string strategy;  // the order that produced the plan
};

constexpr uint64_t kArenaAlignment = 64;

MemoryPlan plan_memory(const std::vector<BufferRequest>& requests,
                       uint64_t alignment = kArenaAlignment);

// The largest total (aligned) size of buffers alive at one step.
uint64_t memory_lower_bound(const std::vector<BufferRequest>& requests,
                            uint64_t alignment = kArenaAlignment);

// True when no two buffers alive at a common step overlap in the arena and all fit in it.
bool memory_plan_is_valid(const std::vector<BufferRequest>& requests, const MemoryPlan& plan);

}  // namespace dvr
