#pragma once
// Helpers shared by the op definitions in graph/ops/: input checks that name the node, and the
// step that calls one kernel with arguments fixed at bind time.
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "graph/ops.h"
#include "kernels/bev_sample/bev_sample.h"

namespace dvr::ops {

// A step calling fn(args, ts): the arguments are complete once the arena exists.
template <class Fn, class Args>
class KernelStep : public Step {
 public:
  KernelStep(Fn fn, const Args& args) : fn_(fn), args_(args) {}
  void run(ThreadSlice ts) override { fn_(args_, ts); }

 private:
  Fn fn_;
  Args args_;
};

template <class Fn, class Args>
std::unique_ptr<Step> kernel_step(Fn fn, const Args& args) {
  return std::make_unique<KernelStep<Fn, Args>>(fn, args);
}

inline int64_t numel_of(const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

// Product of every dimension but the last.
inline int64_t rows_of(const Tensor& t) {
  int64_t m = 1;
  for (size_t i = 0; i + 1 < t.shape.size(); ++i) m *= t.shape[i];
  return m;
}

inline void expect_inputs(const Node& n, size_t lo, size_t hi, const char* what) {
  if (n.inputs.size() < lo || n.inputs.size() > hi)
    fail_node(n, std::string("expects inputs ") + what);
}

// The input's tensor, checked to be of `dtype` and (when rank >= 0) of that rank.
inline const Tensor& input_of(const Node& n, const Graph& g, size_t i, DType dtype, int rank,
                              const char* role) {
  const Tensor& t = g.tensor(n.inputs.at(i));
  if (t.dtype != dtype || (rank >= 0 && static_cast<int>(t.shape.size()) != rank) ||
      t.shape.empty())
    fail_node(n,
              std::string(role) + " '" + t.name + "' must be " + dtype_name(dtype) +
                  (rank >= 0 ? " of rank " + std::to_string(rank) : std::string(" of rank >= 1")) +
                  ", got " + dtype_name(t.dtype) + " " + shape_str(t.shape));
  if (t.layout != "row_major")
    fail_node(n, std::string(role) + " '" + t.name + "' must be row_major, got " + t.layout);
  return t;
}

inline void expect_shape(const Node& n, const Tensor& t, const std::vector<int64_t>& shape,
                         const char* role) {
  if (t.shape != shape)
    fail_node(n, std::string(role) + " '" + t.name + "' must have shape " + shape_str(shape) +
                     ", got " + shape_str(t.shape));
}

inline int64_t positive_attr(const Node& n, const std::string& key) {
  const int64_t v = n.attr_i(key);
  if (v <= 0) fail_node(n, "attribute '" + key + "' must be positive, got " + std::to_string(v));
  return v;
}

inline double bytes_of(const Graph& g, const std::vector<int>& tensors) {
  double b = 0;
  for (int t : tensors) b += static_cast<double>(g.tensor(t).nbytes);
  return b;
}

// Bytes read and written by a node, each operand once.
inline double node_bytes(const Node& n, const Graph& g) {
  return bytes_of(g, n.inputs) + bytes_of(g, n.outputs);
}

// (H_l, W_l) pairs of attribute `levels`.
inline std::vector<std::pair<int64_t, int64_t>> levels_attr(const Node& n) {
  const std::vector<int64_t>& v = n.attr_ints("levels");
  if (v.empty() || v.size() % 2) fail_node(n, "attribute 'levels' must list (H, W) pairs");
  std::vector<std::pair<int64_t, int64_t>> out;
  for (size_t i = 0; i < v.size(); i += 2) {
    if (v[i] <= 0 || v[i + 1] <= 0) fail_node(n, "attribute 'levels' holds a non-positive size");
    out.emplace_back(v[i], v[i + 1]);
  }
  return out;
}

// A bev_sample table (u8 [points, sizeof(BevSampleTableEntry)]) over a [R, C, d] map: the shape
// and, for a constant table, every index.
inline void check_bev_table(const Node& n, const Tensor& bev, const Tensor& table) {
  if (table.dtype != DType::u8 || table.shape.size() != 2 ||
      table.shape[1] != static_cast<int64_t>(sizeof(BevSampleTableEntry)))
    fail_node(n, "table '" + table.name + "' must be u8 [points, " +
                     std::to_string(sizeof(BevSampleTableEntry)) + "], got " +
                     shape_str(table.shape));
  if (!table.data) return;
  const int64_t cells = bev.shape[0] * bev.shape[1];
  for (int64_t p = 0; p < table.shape[0]; ++p) {
    BevSampleTableEntry e;
    std::memcpy(&e, static_cast<const unsigned char*>(table.data) + p * sizeof e, sizeof e);
    for (int k = 0; k < 4; ++k)
      if (e.index[k] < -1 || e.index[k] >= cells)
        fail_node(n, "table entry " + std::to_string(p) + " points outside the " +
                         shape_str(bev.shape) + " map");
  }
}

inline OpDef make_op(const char* name, void (*infer)(const Node&, Graph&),
                     Cost (*cost)(const Node&, const Graph&), std::vector<std::string> kernels,
                     std::unique_ptr<Step> (*bind)(const BindContext&), int inplace_input = -1) {
  OpDef d;
  d.name = name;
  d.infer = infer;
  d.cost = cost;
  d.kernels = std::move(kernels);
  d.bind = bind;
  d.inplace_input = inplace_input;
  return d;
}

}  // namespace dvr::ops
