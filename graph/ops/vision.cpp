// Image-space ops over NHWC fp32 maps.
//   resize_normalize    (image u8 [h, w, 3], mean_std f32 [2, 3]) -> [1, out_h, out_w, 3];
//                       attributes out_h, out_w
//   conv2d              (x [N, H, W, C] or [H, W, C], weight (conv2d_f32 layout, logical
//                       [C_out, C_in / groups, k, k]) [, bias [C_out]]) -> same rank;
//                       attributes kernel, stride, pad, groups (1), act ("none" | "relu")
//   max_pool            x -> pooled; attributes kernel, stride, ceil (0 | 1); padding 0
//   global_avg_pool     [N, H, W, C] -> [N, 1, 1, C]
//   upsample_nearest2x  [N, H, W, C] -> [N, 2H, 2W, C]
#include "graph/ops/op_list.h"
#include "graph/ops/op_util.h"
#include "kernels/conv/conv2d_f32.h"
#include "kernels/image/resize_normalize.h"
#include "kernels/layout/layout.h"
#include "kernels/pool/pool.h"

namespace dvr {

namespace {

using namespace ops;

// NHWC view of a rank-3 or rank-4 map: {N, H, W, C}.
struct Nhwc {
  int64_t N = 1, H = 0, W = 0, C = 0;
};

Nhwc nhwc_of(const Node& n, const Tensor& t, const char* role) {
  if (t.dtype != DType::f32 || (t.shape.size() != 3 && t.shape.size() != 4) ||
      t.layout != "row_major")
    fail_node(n, std::string(role) + " '" + t.name +
                     "' must be an f32 NHWC map [N, H, W, C] or [H, W, C], got " +
                     dtype_name(t.dtype) + " " + shape_str(t.shape) + " " + t.layout);
  const size_t o = t.shape.size() - 3;
  return {o ? t.shape[0] : 1, t.shape[o], t.shape[o + 1], t.shape[o + 2]};
}

std::vector<int64_t> nhwc_shape(const Tensor& like, int64_t N, int64_t H, int64_t W, int64_t C) {
  if (like.shape.size() == 3) return {H, W, C};
  return {N, H, W, C};
}

// resize_normalize ------------------------------------------------------------------------------

void infer_resize(const Node& n, Graph& g) {
  expect_inputs(n, 2, 2, "(image, mean_std)");
  const Tensor& img = input_of(n, g, 0, DType::u8, 3, "image");
  if (img.shape[2] != 3)
    fail_node(n, "image '" + img.name + "' must be [h, w, 3], got " + shape_str(img.shape));
  expect_shape(n, input_of(n, g, 1, DType::f32, 2, "mean_std"), {2, 3}, "mean_std");
  const int64_t oh = positive_attr(n, "out_h"), ow = positive_attr(n, "out_w");
  if (img.shape[0] >= (1 << 30) || img.shape[1] >= (1 << 30) || oh >= (1 << 30) || ow >= (1 << 30))
    fail_node(n, "image size out of range");
  set_output(g, n, 0, DType::f32, {1, oh, ow, 3});
}

Cost cost_resize(const Node& n, const Graph& g) {
  const double values = static_cast<double>(g.tensor(n.outputs[0]).numel());
  return {values * 11, node_bytes(n, g)};
}

uint64_t scratch_resize(const Node& n, const Graph& g, int threads) {
  const int64_t in_w = g.tensor(n.inputs[0]).shape[1];
  return resize_normalize_scratch_bytes(in_w, n.attr_i("out_w"), threads);
}

std::unique_ptr<Step> bind_resize(const BindContext& c) {
  const Tensor& img = c.graph.tensor(c.node.inputs[0]);
  ResizeNormalizeArgs a;
  a.image = static_cast<const uint8_t*>(c.in[0]);
  a.in_h = static_cast<int32_t>(img.shape[0]);
  a.in_w = static_cast<int32_t>(img.shape[1]);
  a.out_h = static_cast<int32_t>(c.node.attr_i("out_h"));
  a.out_w = static_cast<int32_t>(c.node.attr_i("out_w"));
  a.mean = static_cast<const float*>(c.in[1]);
  a.stddev = a.mean + 3;
  a.out = static_cast<float*>(c.out[0]);
  a.scratch = static_cast<float*>(c.scratch);
  a.view = c.in_views.size() > 0 ? c.in_views[0] : nullptr;
  return kernel_step(c.kernels.resize_normalize, a);
}

// conv2d ------------------------------------------------------------------------------------------

GemmAct conv_act(const Node& n) {
  const std::string act = n.attrs.count("act") ? n.attr_s("act") : "none";
  if (act == "none") return GemmAct::none;
  if (act == "relu") return GemmAct::relu;
  fail_node(n, "unknown activation '" + act + "'");
}

Conv2dF32Args conv_args(const Node& n, const Graph& g) {
  const Nhwc x = nhwc_of(n, g.tensor(n.inputs[0]), "x");
  const Tensor& w = g.tensor(n.inputs[1]);
  Conv2dF32Args a;
  a.batch = x.N;
  a.H = x.H;
  a.W = x.W;
  a.C_in = x.C;
  a.C_out = w.shape.empty() ? 0 : w.shape[0];
  a.KH = a.KW = n.attr_i("kernel");
  a.stride_h = a.stride_w = n.attr_i("stride");
  a.pad_h = a.pad_w = n.attr_i("pad");
  a.groups = n.attr_i("groups", 1);
  a.act = conv_act(n);
  return a;
}

void infer_conv(const Node& n, Graph& g) {
  expect_inputs(n, 2, 3, "(x, weight[, bias])");
  const Tensor& w = g.tensor(n.inputs[1]);
  const int64_t k = positive_attr(n, "kernel");
  positive_attr(n, "stride");
  const int64_t pad = n.attr_i("pad"), groups = n.attr_i("groups", 1);
  if (pad < 0 || pad >= k)
    fail_node(
        n, "padding " + std::to_string(pad) + " is out of range for kernel " + std::to_string(k));
  const Nhwc x = nhwc_of(n, g.tensor(n.inputs[0]), "x");
  if (groups <= 0 || x.C % groups)
    fail_node(n, "groups " + std::to_string(groups) + " does not divide " + std::to_string(x.C) +
                     " input channels");
  if (w.dtype != DType::f32 || w.layout != "conv2d_f32" || w.shape.size() != 4 ||
      w.shape[1] != x.C / groups || w.shape[2] != k || w.shape[3] != k || w.shape[0] % groups)
    fail_node(n, "weight '" + w.name + "' must be f32 [C_out, " + std::to_string(x.C / groups) +
                     ", " + std::to_string(k) + ", " + std::to_string(k) +
                     "] in layout conv2d_f32, got " + dtype_name(w.dtype) + " " +
                     shape_str(w.shape) + " " + w.layout);
  const int64_t C_out = w.shape[0];
  const uint64_t packed =
      static_cast<uint64_t>(conv2d_f32_packed_size(x.C, C_out, k, k, groups)) * 4;
  if (w.nbytes != packed)
    fail_node(n, "weight '" + w.name + "' holds " + std::to_string(w.nbytes) + " bytes, packed " +
                     shape_str(w.shape) + " needs " + std::to_string(packed));
  if (n.inputs.size() == 3)
    expect_shape(n, input_of(n, g, 2, DType::f32, 1, "bias"), {C_out}, "bias");
  conv_act(n);
  const Conv2dF32Args a = conv_args(n, g);
  const int64_t OH = a.H + 2 * pad >= k ? conv2d_f32_out_h(a) : 0;
  const int64_t OW = a.W + 2 * pad >= k ? conv2d_f32_out_w(a) : 0;
  if (OH <= 0 || OW <= 0)
    fail_node(n, "input " + shape_str(g.tensor(n.inputs[0]).shape) + " is smaller than the kernel");
  set_output(g, n, 0, DType::f32, nhwc_shape(g.tensor(n.inputs[0]), x.N, OH, OW, C_out));
}

Cost cost_conv(const Node& n, const Graph& g) {
  const Conv2dF32Args a = conv_args(n, g);
  const double out_pixels = static_cast<double>(g.tensor(n.outputs[0]).numel() / a.C_out);
  const double k = static_cast<double>(a.KH * a.KW * (a.C_in / a.groups));
  return {2.0 * out_pixels * static_cast<double>(a.C_out) * k, node_bytes(n, g)};
}

uint64_t scratch_conv(const Node& n, const Graph& g, int threads) {
  return conv2d_f32_scratch_bytes(conv_args(n, g), threads);
}

std::unique_ptr<Step> bind_conv(const BindContext& c) {
  Conv2dF32Args a = conv_args(c.node, c.graph);
  a.input = static_cast<const float*>(c.in[0]);
  a.weights = static_cast<const float*>(c.in[1]);
  a.bias = c.in.size() == 3 ? static_cast<const float*>(c.in[2]) : nullptr;
  a.output = static_cast<float*>(c.out[0]);
  a.scratch = static_cast<float*>(c.scratch);
  return kernel_step(c.kernels.conv2d_f32, a);
}

// max_pool --------------------------------------------------------------------------------------

MaxPool2dArgs pool_args(const Node& n, const Graph& g) {
  const Nhwc x = nhwc_of(n, g.tensor(n.inputs[0]), "x");
  MaxPool2dArgs a;
  a.batch = x.N;
  a.H = x.H;
  a.W = x.W;
  a.C = x.C;
  a.kernel = n.attr_i("kernel");
  a.stride = n.attr_i("stride");
  const bool ceil_mode = n.attr_i("ceil", 0) != 0;
  a.OH = pool_out_size(x.H, a.kernel, a.stride, ceil_mode);
  a.OW = pool_out_size(x.W, a.kernel, a.stride, ceil_mode);
  return a;
}

void infer_pool(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  positive_attr(n, "kernel");
  positive_attr(n, "stride");
  const MaxPool2dArgs a = pool_args(n, g);
  if (a.OH <= 0 || a.OW <= 0)
    fail_node(n, "input " + shape_str(g.tensor(n.inputs[0]).shape) + " is smaller than the window");
  set_output(g, n, 0, DType::f32, nhwc_shape(g.tensor(n.inputs[0]), a.batch, a.OH, a.OW, a.C));
}

Cost cost_pool(const Node& n, const Graph& g) {
  const MaxPool2dArgs a = pool_args(n, g);
  return {static_cast<double>(g.tensor(n.outputs[0]).numel() * a.kernel * a.kernel),
          node_bytes(n, g)};
}

std::unique_ptr<Step> bind_pool(const BindContext& c) {
  MaxPool2dArgs a = pool_args(c.node, c.graph);
  a.x = static_cast<const float*>(c.in[0]);
  a.y = static_cast<float*>(c.out[0]);
  return kernel_step(c.kernels.max_pool2d, a);
}

// global_avg_pool -------------------------------------------------------------------------------

void infer_gap(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  const Nhwc x = nhwc_of(n, g.tensor(n.inputs[0]), "x");
  set_output(g, n, 0, DType::f32, nhwc_shape(g.tensor(n.inputs[0]), x.N, 1, 1, x.C));
}

Cost cost_gap(const Node& n, const Graph& g) {
  return {static_cast<double>(g.tensor(n.inputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_gap(const BindContext& c) {
  const Nhwc x = nhwc_of(c.node, c.graph.tensor(c.node.inputs[0]), "x");
  return kernel_step(c.kernels.global_avg_pool,
                     GlobalAvgPoolArgs{x.N, x.H * x.W, x.C, static_cast<const float*>(c.in[0]),
                                       static_cast<float*>(c.out[0])});
}

// upsample_nearest2x ----------------------------------------------------------------------------

void infer_upsample(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  const Nhwc x = nhwc_of(n, g.tensor(n.inputs[0]), "x");
  set_output(g, n, 0, DType::f32, nhwc_shape(g.tensor(n.inputs[0]), x.N, 2 * x.H, 2 * x.W, x.C));
}

Cost cost_upsample(const Node& n, const Graph& g) { return {0, node_bytes(n, g)}; }

std::unique_ptr<Step> bind_upsample(const BindContext& c) {
  const Nhwc x = nhwc_of(c.node, c.graph.tensor(c.node.inputs[0]), "x");
  return kernel_step(c.kernels.upsample_nearest2x,
                     UpsampleNearest2xArgs{x.N, x.H, x.W, x.C, static_cast<const float*>(c.in[0]),
                                           static_cast<float*>(c.out[0])});
}

}  // namespace

void register_vision_ops(std::vector<OpDef>& ops) {
  OpDef resize =
      make_op("resize_normalize", infer_resize, cost_resize, {"resize_normalize"}, bind_resize);
  resize.scratch_bytes = scratch_resize;
  ops.push_back(resize);
  OpDef conv = make_op("conv2d", infer_conv, cost_conv, {"conv2d_f32"}, bind_conv);
  conv.scratch_bytes = scratch_conv;
  ops.push_back(conv);
  ops.push_back(make_op("max_pool", infer_pool, cost_pool, {"max_pool2d"}, bind_pool));
  ops.push_back(make_op("global_avg_pool", infer_gap, cost_gap, {"global_avg_pool"}, bind_gap));
  ops.push_back(make_op("upsample_nearest2x", infer_upsample, cost_upsample, {"upsample_nearest2x"},
                        bind_upsample));
}

}  // namespace dvr
