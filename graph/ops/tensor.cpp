// Element-wise and data-movement ops.
//   add           (a, b) same shape -> a + b                                   (in place on a)
//   add_rows      (x [..., n], e [E, n] or [n][, e2]) -> act((x + e[row]) + e2[row2]) on every
//                 row; attributes row (0), row2 (0), act ("none" | "relu")    (in place on x)
//   channel_gate  (x [N, H, W, C], g [N, 1, 1, C] or [N, C][, residual like x]) ->
//                 x * hsigmoid(g) (+ residual), the VoVNet eSE gate          (in place on x)
//   activation    x -> act(x); attribute act (gelu | quick_gelu | silu | sigmoid | tanh)
//   reshape       x -> the same bytes with attribute shape                    (in place on x)
//   concat        (x_0, x_1, ...) -> rows of outer_dims leading dimensions concatenated: channel
//                 concatenation with outer_dims = rank - 1, flat with 0; attribute shape (optional)
//                 gives the result's shape
#include <cstring>

#include "graph/ops/op_list.h"
#include "graph/ops/op_util.h"
#include "kernels/broadcast/broadcast.h"
#include "kernels/elementwise/elementwise.h"
#include "kernels/layout/layout.h"

namespace dvr {

namespace {

using namespace ops;

// add -------------------------------------------------------------------------------------------

void infer_add(const Node& n, Graph& g) {
  expect_inputs(n, 2, 2, "(a, b)");
  const Tensor& a = input_of(n, g, 0, DType::f32, -1, "a");
  const Tensor& b = input_of(n, g, 1, DType::f32, -1, "b");
  if (a.shape != b.shape)
    fail_node(n, "shapes differ: " + shape_str(a.shape) + " and " + shape_str(b.shape));
  set_output(g, n, 0, DType::f32, a.shape);
}

Cost cost_add(const Node& n, const Graph& g) {
  return {static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_add(const BindContext& c) {
  ResidualAddArgs a;
  a.n = c.graph.tensor(c.node.outputs[0]).numel();
  a.a = static_cast<const float*>(c.in[0]);
  a.b = static_cast<const float*>(c.in[1]);
  a.y = static_cast<float*>(c.out[0]);
  return kernel_step(c.kernels.residual_add, a);
}

// add_rows --------------------------------------------------------------------------------------

bool rows_relu(const Node& n) {
  const std::string act = n.attrs.count("act") ? n.attr_s("act") : "none";
  if (act == "none") return false;
  if (act == "relu") return true;
  fail_node(n, "unknown activation '" + act + "'");
}

// Checks embedding input i (a [n] vector or an [E, n] table with row attribute `key`); returns the
// float offset of the selected row.
int64_t embedding_row(const Node& n, const Graph& g, size_t i, const char* key, int64_t width) {
  const Tensor& e = input_of(n, g, i, DType::f32, -1, "embedding");
  const int64_t row = n.attr_i(key, 0);
  if (e.shape.size() == 1 && e.shape[0] == width && row == 0) return 0;
  if (e.shape.size() == 2 && e.shape[1] == width && row >= 0 && row < e.shape[0])
    return row * width;
  fail_node(n, "embedding '" + e.name + "' " + shape_str(e.shape) + " has no row " +
                   std::to_string(row) + " of width " + std::to_string(width));
}

void infer_add_rows(const Node& n, Graph& g) {
  expect_inputs(n, 2, 3, "(x, e[, e2])");
  const Tensor& x = input_of(n, g, 0, DType::f32, -1, "x");
  embedding_row(n, g, 1, "row", x.shape.back());
  if (n.inputs.size() == 3) embedding_row(n, g, 2, "row2", x.shape.back());
  rows_relu(n);
  set_output(g, n, 0, DType::f32, x.shape);
}

Cost cost_add_rows(const Node& n, const Graph& g) {
  return {static_cast<double>(g.tensor(n.outputs[0]).numel() * (n.inputs.size() - 1)),
          node_bytes(n, g)};
}

std::unique_ptr<Step> bind_add_rows(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  const int64_t width = x.shape.back();
  AddRowsArgs a;
  a.rows = rows_of(x);
  a.n = width;
  a.x = static_cast<const float*>(c.in[0]);
  a.e = static_cast<const float*>(c.in[1]) + embedding_row(c.node, c.graph, 1, "row", width);
  if (c.in.size() == 3)
    a.e2 = static_cast<const float*>(c.in[2]) + embedding_row(c.node, c.graph, 2, "row2", width);
  a.relu = rows_relu(c.node);
  a.y = static_cast<float*>(c.out[0]);
  return kernel_step(c.kernels.add_rows, a);
}

// channel_gate ----------------------------------------------------------------------------------

void infer_gate(const Node& n, Graph& g) {
  expect_inputs(n, 2, 3, "(x, gate[, residual])");
  const Tensor& x = input_of(n, g, 0, DType::f32, 4, "x");
  const Tensor& gt = input_of(n, g, 1, DType::f32, -1, "gate");
  const int64_t N = x.shape[0], C = x.shape[3];
  if (gt.shape != std::vector<int64_t>{N, 1, 1, C} && gt.shape != std::vector<int64_t>{N, C})
    fail_node(n, "gate '" + gt.name + "' must be [" + std::to_string(N) + ", 1, 1, " +
                     std::to_string(C) + "], got " + shape_str(gt.shape));
  if (n.inputs.size() == 3)
    expect_shape(n, input_of(n, g, 2, DType::f32, 4, "residual"), x.shape, "residual");
  set_output(g, n, 0, DType::f32, x.shape);
}

Cost cost_gate(const Node& n, const Graph& g) {
  return {static_cast<double>(g.tensor(n.outputs[0]).numel() * (n.inputs.size() - 1)),
          node_bytes(n, g)};
}

std::unique_ptr<Step> bind_gate(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  ChannelGateArgs a;
  a.batch = x.shape[0];
  a.pixels = x.shape[1] * x.shape[2];
  a.C = x.shape[3];
  a.x = static_cast<const float*>(c.in[0]);
  a.gate = static_cast<const float*>(c.in[1]);
  a.residual = c.in.size() == 3 ? static_cast<const float*>(c.in[2]) : nullptr;
  a.y = static_cast<float*>(c.out[0]);
  return kernel_step(c.kernels.channel_gate, a);
}

// activation ------------------------------------------------------------------------------------

Activation parse_activation(const Node& n) {
  const std::string& s = n.attr_s("act");
  for (Activation a : {Activation::gelu, Activation::quick_gelu, Activation::silu,
                       Activation::sigmoid, Activation::tanh}) {
    if (s == activation_name(a)) return a;
  }
  fail_node(n, "unknown activation '" + s + "'");
}

void infer_activation(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  const Tensor& x = input_of(n, g, 0, DType::f32, -1, "x");
  parse_activation(n);
  set_output(g, n, 0, DType::f32, x.shape);
}

Cost cost_activation(const Node& n, const Graph& g) {
  return {20.0 * static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_activation(const BindContext& c) {
  ActivationArgs a;
  a.n = c.graph.tensor(c.node.outputs[0]).numel();
  a.x = static_cast<const float*>(c.in[0]);
  a.y = static_cast<float*>(c.out[0]);
  a.act = parse_activation(c.node);
  return kernel_step(c.kernels.activation, a);
}

// reshape ---------------------------------------------------------------------------------------

void infer_reshape(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  const Tensor& x = g.tensor(n.inputs[0]);
  if (x.layout != "row_major") fail_node(n, "x '" + x.name + "' must be row_major");
  const std::vector<int64_t>& shape = n.attr_ints("shape");
  if (numel_of(shape) != x.numel())
    fail_node(n, "cannot view " + shape_str(x.shape) + " as " + shape_str(shape));
  set_output(g, n, 0, x.dtype, shape);
}

Cost cost_reshape(const Node&, const Graph&) { return {}; }

class NoStep : public Step {
 public:
  void run(ThreadSlice) override {}
};

std::unique_ptr<Step> bind_reshape(const BindContext& c) {
  if (c.in[0] == c.out[0]) return std::make_unique<NoStep>();
  ConcatArgs a;
  a.outer = 1;
  a.parts = 1;
  a.src[0] = c.in[0];
  a.bytes[0] = static_cast<int64_t>(c.graph.tensor(c.node.outputs[0]).nbytes);
  a.dst = c.out[0];
  return kernel_step(c.kernels.concat, a);
}

// concat ----------------------------------------------------------------------------------------

void infer_concat(const Node& n, Graph& g) {
  if (n.inputs.empty() || n.inputs.size() > static_cast<size_t>(kConcatMaxParts))
    fail_node(n, "expects 1 to " + std::to_string(kConcatMaxParts) + " inputs");
  const Tensor& first = g.tensor(n.inputs[0]);
  const int64_t k = n.attr_i("outer_dims");
  if (k < 0 || k >= static_cast<int64_t>(first.shape.size()) + 1)
    fail_node(n, "outer_dims " + std::to_string(k) + " is out of range for rank " +
                     std::to_string(first.shape.size()));
  const std::vector<int64_t> outer(first.shape.begin(), first.shape.begin() + k);
  int64_t rest = 0;
  for (size_t i = 0; i < n.inputs.size(); ++i) {
    const Tensor& t = g.tensor(n.inputs[i]);
    if (t.dtype != first.dtype || t.layout != "row_major" ||
        t.shape.size() < static_cast<size_t>(k) ||
        std::vector<int64_t>(t.shape.begin(), t.shape.begin() + k) != outer)
      fail_node(n, "input '" + t.name + "' " + dtype_name(t.dtype) + " " + shape_str(t.shape) +
                       " does not match the leading dimensions " + shape_str(outer) + " of '" +
                       first.name + "'");
    rest += t.numel() / numel_of(outer);
  }
  std::vector<int64_t> shape = outer;
  shape.push_back(rest);
  if (n.attrs.count("shape")) {
    const std::vector<int64_t>& s = n.attr_ints("shape");
    if (numel_of(s) != numel_of(shape))
      fail_node(n, "the result " + shape_str(shape) + " cannot be viewed as " + shape_str(s));
    shape = s;
  }
  set_output(g, n, 0, first.dtype, shape);
}

Cost cost_concat(const Node& n, const Graph& g) { return {0, node_bytes(n, g)}; }

std::unique_ptr<Step> bind_concat(const BindContext& c) {
  const int64_t k = c.node.attr_i("outer_dims");
  const Tensor& first = c.graph.tensor(c.node.inputs[0]);
  ConcatArgs a;
  a.outer = numel_of(std::vector<int64_t>(first.shape.begin(), first.shape.begin() + k));
  a.parts = static_cast<int32_t>(c.in.size());
  for (size_t i = 0; i < c.in.size(); ++i) {
    a.src[i] = c.in[i];
    a.bytes[i] = static_cast<int64_t>(c.graph.tensor(c.node.inputs[i]).nbytes) / a.outer;
  }
  a.dst = c.out[0];
  return kernel_step(c.kernels.concat, a);
}

}  // namespace

void register_tensor_ops(std::vector<OpDef>& ops) {
  ops.push_back(make_op("add", infer_add, cost_add, {"residual_add"}, bind_add, 0));
  ops.push_back(make_op("add_rows", infer_add_rows, cost_add_rows, {"add_rows"}, bind_add_rows, 0));
  ops.push_back(make_op("channel_gate", infer_gate, cost_gate, {"channel_gate"}, bind_gate, 0));
  ops.push_back(
      make_op("activation", infer_activation, cost_activation, {"activation"}, bind_activation, 0));
  ops.push_back(make_op("reshape", infer_reshape, cost_reshape, {"concat"}, bind_reshape, 0));
  ops.push_back(make_op("concat", infer_concat, cost_concat, {"concat"}, bind_concat));
}

}  // namespace dvr
