// Row normalisations.
//   layer_norm  (x [..., n], gamma [n], beta [n]) -> LayerNorm over the last dimension; attribute
//               eps (1e-5)                                                     (in place on x)
//   softmax     x -> softmax over consecutive groups of attribute group (the last dimension by
//               default) values, scaled by attribute scale (1)                (in place on x)
#include "kernels/norm/norm.h"

#include "graph/ops/op_list.h"
#include "graph/ops/op_util.h"

namespace dvr {

namespace {

using namespace ops;

void infer_layer_norm(const Node& n, Graph& g) {
  expect_inputs(n, 3, 3, "(x, gamma, beta)");
  const Tensor& x = input_of(n, g, 0, DType::f32, -1, "x");
  const int64_t width = x.shape.back();
  expect_shape(n, input_of(n, g, 1, DType::f32, 1, "gamma"), {width}, "gamma");
  expect_shape(n, input_of(n, g, 2, DType::f32, 1, "beta"), {width}, "beta");
  set_output(g, n, 0, DType::f32, x.shape);
}

Cost cost_layer_norm(const Node& n, const Graph& g) {
  return {8.0 * static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_layer_norm(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  LayerNormArgs a;
  a.rows = rows_of(x);
  a.n = x.shape.back();
  a.x = static_cast<const float*>(c.in[0]);
  a.ldx = a.n;
  a.gamma = static_cast<const float*>(c.in[1]);
  a.beta = static_cast<const float*>(c.in[2]);
  a.eps = static_cast<float>(c.node.attrs.count("eps") ? c.node.attr_f("eps") : 1e-5);
  a.y = static_cast<float*>(c.out[0]);
  a.ldy = a.n;
  return kernel_step(c.kernels.layer_norm, a);
}

int64_t softmax_group(const Node& n, const Tensor& x) {
  const int64_t group = n.attr_i("group", x.shape.back());
  if (group <= 0 || x.numel() % group)
    fail_node(n, "group " + std::to_string(group) + " does not divide " + shape_str(x.shape));
  return group;
}

void infer_softmax(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  const Tensor& x = input_of(n, g, 0, DType::f32, -1, "x");
  softmax_group(n, x);
  set_output(g, n, 0, DType::f32, x.shape);
}

Cost cost_softmax(const Node& n, const Graph& g) {
  return {25.0 * static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_softmax(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  SoftmaxArgs a;
  a.n = softmax_group(c.node, x);
  a.rows = x.numel() / a.n;
  a.x = static_cast<const float*>(c.in[0]);
  a.ldx = a.n;
  a.scale = static_cast<float>(c.node.attrs.count("scale") ? c.node.attr_f("scale") : 1.0);
  a.y = static_cast<float*>(c.out[0]);
  a.ldy = a.n;
  return kernel_step(c.kernels.softmax, a);
}

}  // namespace

void register_norm_ops(std::vector<OpDef>& ops) {
  ops.push_back(
      make_op("layer_norm", infer_layer_norm, cost_layer_norm, {"layer_norm"}, bind_layer_norm, 0));
  ops.push_back(make_op("softmax", infer_softmax, cost_softmax, {"softmax"}, bind_softmax, 0));
}

}  // namespace dvr
