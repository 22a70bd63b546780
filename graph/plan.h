#pragma once
// The compiled plan: a graph after shape inference, with a kernel variant chosen for every node
// and every intermediate tensor placed in one arena. Immutable once compiled; a Session binds it to
// an arena and runs it.
#include <cstdint>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "graph/ops.h"
#include "kernels/core/level.h"
#include "kernels/core/profile.h"

namespace dvr {

struct PlanOptions {
  uint64_t budget_bytes = 0;             // 0: no limit
  bool budget_includes_weights = false;  // count memory-mapped weights against the budget
  int threads = 1;
  Profile profile = Profile::exact;
  Level level = Level::scalar;
};

struct PlannedTensor {
  int64_t offset = -1;  // arena offset (arena-resident tensors), else -1
  int first_step = -1;
  int last_step = -1;
  int shares_with = -1;  // tensor whose buffer this one reuses in place, else -1
};

struct PlannedNode {
  Cost cost;
  std::vector<std::string> variants;  // chosen variant of each registry op the node calls
  int64_t scratch_offset = -1;
  uint64_t scratch_bytes = 0;
};

class Plan {
 public:
  // Runs shape inference, kernel selection, lifetime analysis, in-place reuse, arena planning and
  // the budget check. Throws dvr::Error naming the problem (for a budget: how much is needed).
  static Plan compile(Graph graph, const PlanOptions& options);

  const Graph& graph() const { return graph_; }
  const PlanOptions& options() const { return options_; }
  const std::vector<PlannedNode>& nodes() const { return nodes_; }
  const std::vector<PlannedTensor>& tensors() const { return tensors_; }

  uint64_t arena_bytes() const { return arena_bytes_; }
  uint64_t arena_lower_bound() const { return lower_bound_; }
  uint64_t weight_bytes() const { return weight_bytes_; }
  uint64_t constant_bytes() const { return constant_bytes_; }
  // Total bytes of tensors of a budget category ("kv", "activation", ...), not deduplicated.
  uint64_t category_bytes(const std::string& category) const;
  // The most bytes of that category's arena tensors alive at one step (a tensor reusing another's
  // buffer in place counted once): e.g. the K/V of one LLM layer, where category_bytes("kv")
  // counts every layer's.
  uint64_t category_peak_bytes(const std::string& category) const;
  // Bytes counted against the budget.
  uint64_t budget_need() const;
  double total_flops() const;
  const std::string& memory_strategy() const { return strategy_; }

  // Per-node table and totals, for people.
  std::string table() const;
  // The same as JSON, for tools.
  std::string json() const;

 private:
  Graph graph_;
  PlanOptions options_;
  std::vector<PlannedNode> nodes_;
  std::vector<PlannedTensor> tensors_;
  uint64_t arena_bytes_ = 0, lower_bound_ = 0, weight_bytes_ = 0, constant_bytes_ = 0;
  std::string strategy_;
};

// "1.50 MiB"-style rendering and parsing of sizes ("64M", "1.5G", "4096", "512K").
std::string format_bytes(uint64_t bytes);
bool parse_bytes(const std::string& text, uint64_t* out);

}  // namespace dvr
