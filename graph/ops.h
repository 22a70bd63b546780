#pragma once
// Op definitions: for every op type, shape inference, cost, in-place and scratch needs, the
// registry kernels it calls, and how a node is bound to a runnable step once the arena exists.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "kernels/core/slice.h"
#include "kernels/image/pixel_format.h"
#include "kernels/registry.h"

namespace dvr {

struct Cost {
  double flops = 0;  // floating-point or integer arithmetic operations (a multiply-add is 2)
  double bytes = 0;  // bytes read and written, counting each operand once
};

// A node bound to concrete buffers: run() computes this thread's share of the node's outputs.
class Step {
 public:
  virtual ~Step() = default;
  virtual void run(ThreadSlice ts) = 0;
};

struct BindContext {
  const Node& node;
  const Graph& graph;
  const KernelTable& kernels;
  std::vector<void*> in;   // one pointer per node input
  std::vector<void*> out;  // one pointer per node output
  void* scratch = nullptr;
  uint64_t scratch_bytes = 0;
  int threads = 1;
  // One per node input, or empty: a camera view (kernels/image/pixel_format.h) that a kernel
  // reads at run time instead of the input's arena buffer when it is bound.
  std::vector<const ImageView*> in_views = {};
};

struct OpDef {
  std::string name;
  // Sets dtype, shape and nbytes of the node's outputs; throws dvr::Error naming the node on bad
  // input shapes.
  void (*infer)(const Node& node, Graph& graph) = nullptr;
  Cost (*cost)(const Node& node, const Graph& graph) = nullptr;
  // Output 0 may share the buffer of this input when that input dies at this node (-1: never).
  int inplace_input = -1;
  // Scratch bytes the node needs while it runs, for a given thread count (nullptr: none).
  uint64_t (*scratch_bytes)(const Node& node, const Graph& graph, int threads) = nullptr;
  // Registry ops the node calls; the plan records the variant chosen for each.
  std::vector<std::string> kernels;
  std::unique_ptr<Step> (*bind)(const BindContext& ctx) = nullptr;
};

// Throws dvr::Error for an unknown op.
const OpDef& op_def(const std::string& name);
std::vector<std::string> op_names();

// Helpers for op implementations.
uint64_t dense_bytes(DType dtype, const std::vector<int64_t>& shape);
void set_output(Graph& g, const Node& n, int index, DType dtype, std::vector<int64_t> shape);
[[noreturn]] void fail_node(const Node& n, const std::string& what);

}  // namespace dvr
