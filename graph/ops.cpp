#include "graph/ops.h"

#include <algorithm>

#include "graph/ops/op_list.h"
#include "kernels/core/error.h"

namespace dvr {

namespace {
const std::vector<OpDef>& all_ops() {
  static const std::vector<OpDef> ops = [] {
    std::vector<OpDef> v;
    register_dense_ops(v);
    register_vision_ops(v);
    register_tensor_ops(v);
    register_norm_ops(v);
    register_attention_ops(v);
    register_planning_ops(v);
    register_llm_ops(v);
    return v;
  }();
  return ops;
}
}  // namespace

const OpDef& op_def(const std::string& name) {
  for (const OpDef& d : all_ops()) {
    if (d.name == name) return d;
  }
  throw Error("unknown op '" + name + "'");
}

std::vector<std::string> op_names() {
  std::vector<std::string> names;
  for (const OpDef& d : all_ops()) names.push_back(d.name);
  return names;
}

uint64_t dense_bytes(DType dtype, const std::vector<int64_t>& shape) {
  uint64_t n = dtype_size(dtype);
  for (int64_t d : shape) n *= static_cast<uint64_t>(d);
  return n;
}

void set_output(Graph& g, const Node& n, int index, DType dtype, std::vector<int64_t> shape) {
  for (int64_t d : shape) {
    if (d <= 0) fail_node(n, "output " + std::to_string(index) + " would have shape " + shape_str(shape));
  }
  Tensor& t = g.tensor(n.outputs.at(static_cast<size_t>(index)));
  t.dtype = dtype;
  t.nbytes = dense_bytes(dtype, shape);
  t.shape = std::move(shape);
}

void fail_node(const Node& n, const std::string& what) {
  throw Error("node '" + n.name + "' (" + n.op + "): " + what);
}

}  // namespace dvr
