// Attention and sampling ops.
//   mha                 (q [Lq, d], k [Lk, d], v [Lk, d]) -> [Lq, d]; attributes heads, scale
//                       (1 / sqrt(d / heads))
//   sampling_locations  (offsets [Q, heads * L * P * 2][, ref [Q, 2]]) ->
//                       (ref +) offsets / (W_l, H_l) per level; attributes heads, points, levels
//                       ([H_0, W_0, H_1, W_1, ...])
//   msda                (value [S, d], locations [Q, heads * L * P * 2],
//                       weights [Q, heads * L * P]) -> [Q, d], S = sum H_l W_l; attributes heads,
//                       points, levels
//   msda_cameras        (value [N, S, d], query_begin i32 [Q + 1], pair_camera i32 [pairs],
//                       pair_ref f32 [pairs, anchors, 2], offsets (normalised), weights) -> [Q, d];
//                       the pair tables are msda_camera_pairs_build's (kernels/msda/msda.h)
//   bev_sample          (bev [R, C, d], table u8 [points, 32] of BevSampleTableEntry) ->
//                       [points, d]
#include "kernels/attention/attention.h"

#include <cstring>

#include "graph/ops/op_list.h"
#include "graph/ops/op_util.h"
#include "kernels/bev_sample/bev_sample.h"
#include "kernels/broadcast/broadcast.h"
#include "kernels/msda/msda.h"

namespace dvr {

namespace {

using namespace ops;

// mha -------------------------------------------------------------------------------------------

int64_t heads_of(const Node& n, int64_t width) {
  const int64_t heads = positive_attr(n, "heads");
  if (width % heads)
    fail_node(n, std::to_string(heads) + " heads do not divide width " + std::to_string(width));
  return heads;
}

void infer_mha(const Node& n, Graph& g) {
  expect_inputs(n, 3, 3, "(q, k, v)");
  const Tensor& q = input_of(n, g, 0, DType::f32, 2, "q");
  const Tensor& k = input_of(n, g, 1, DType::f32, 2, "k");
  const Tensor& v = input_of(n, g, 2, DType::f32, 2, "v");
  if (k.shape[1] != q.shape[1] || v.shape != k.shape)
    fail_node(n, "q " + shape_str(q.shape) + ", k " + shape_str(k.shape) + ", v " +
                     shape_str(v.shape) + " must be [Lq, d], [Lk, d], [Lk, d]");
  heads_of(n, q.shape[1]);
  set_output(g, n, 0, DType::f32, q.shape);
}

Cost cost_mha(const Node& n, const Graph& g) {
  const Tensor& q = g.tensor(n.inputs[0]);
  const Tensor& k = g.tensor(n.inputs[1]);
  const double Lq = static_cast<double>(q.shape[0]), Lk = static_cast<double>(k.shape[0]);
  const double d = static_cast<double>(q.shape[1]);
  return {4.0 * Lq * Lk * d, node_bytes(n, g)};
}

uint64_t scratch_mha(const Node& n, const Graph& g, int threads) {
  const Tensor& q = g.tensor(n.inputs[0]);
  const int64_t heads = n.attr_i("heads");
  return mha_scratch_bytes(g.tensor(n.inputs[1]).shape[0], heads, q.shape[1] / heads, threads);
}

std::unique_ptr<Step> bind_mha(const BindContext& c) {
  const Tensor& q = c.graph.tensor(c.node.inputs[0]);
  const int64_t d = q.shape[1];
  MhaArgs a;
  a.Lq = q.shape[0];
  a.Lk = c.graph.tensor(c.node.inputs[1]).shape[0];
  a.heads = c.node.attr_i("heads");
  a.head_dim = d / a.heads;
  a.Q = static_cast<const float*>(c.in[0]);
  a.K = static_cast<const float*>(c.in[1]);
  a.V = static_cast<const float*>(c.in[2]);
  a.ldq = a.ldk = a.ldv = a.ldo = d;
  a.scale = c.node.attrs.count("scale") ? static_cast<float>(c.node.attr_f("scale"))
                                        : attention_scale(a.head_dim);
  a.O = static_cast<float*>(c.out[0]);
  a.scratch = static_cast<float*>(c.scratch);
  return kernel_step(c.kernels.mha, a);
}

// Deformable attention geometry ---------------------------------------------------------------

struct Deform {
  int64_t heads = 0, points = 0;
  std::vector<std::pair<int64_t, int64_t>> levels;  // (H, W)
  int64_t samples() const { return heads * static_cast<int64_t>(levels.size()) * points; }
};

Deform deform_of(const Node& n) {
  Deform d;
  d.heads = positive_attr(n, "heads");
  d.points = positive_attr(n, "points");
  d.levels = levels_attr(n);
  if (d.levels.size() > static_cast<size_t>(kMsdaMaxLevels) ||
      static_cast<int64_t>(d.levels.size()) * d.points > kMsdaMaxSamplesPerHead)
    fail_node(n, std::to_string(d.levels.size()) + " levels x " + std::to_string(d.points) +
                     " points exceed the kernel's limits (" + std::to_string(kMsdaMaxLevels) +
                     " levels, " + std::to_string(kMsdaMaxSamplesPerHead) + " samples per head)");
  return d;
}

void expect_samples(const Node& n, const Graph& g, size_t i, int64_t queries, int64_t per_query,
                    const char* role) {
  expect_shape(n, input_of(n, g, i, DType::f32, 2, role), {queries, per_query}, role);
}

// sampling_locations ----------------------------------------------------------------------------

void infer_locations(const Node& n, Graph& g) {
  expect_inputs(n, 1, 2, "(offsets[, ref])");
  const Deform d = deform_of(n);
  const Tensor& off = input_of(n, g, 0, DType::f32, 2, "offsets");
  expect_shape(n, off, {off.shape[0], 2 * d.samples()}, "offsets");
  if (n.inputs.size() == 2)
    expect_shape(n, input_of(n, g, 1, DType::f32, 2, "ref"), {off.shape[0], 2}, "ref");
  set_output(g, n, 0, DType::f32, off.shape);
}

Cost cost_locations(const Node& n, const Graph& g) {
  return {static_cast<double>(g.tensor(n.outputs[0]).numel() * n.inputs.size()), node_bytes(n, g)};
}

class LocationsStep : public Step {
 public:
  LocationsStep(SamplingLocationsFn fn, SamplingLocationsArgs a, std::vector<float> norm)
      : fn_(fn), args_(a), norm_(std::move(norm)) {
    args_.norm = norm_.data();
  }
  void run(ThreadSlice ts) override { fn_(args_, ts); }

 private:
  SamplingLocationsFn fn_;
  SamplingLocationsArgs args_;
  std::vector<float> norm_;
};

std::unique_ptr<Step> bind_locations(const BindContext& c) {
  const Deform d = deform_of(c.node);
  std::vector<float> norm;
  for (int64_t h = 0; h < d.heads; ++h)
    for (const auto& lv : d.levels)
      for (int64_t p = 0; p < d.points; ++p) {
        norm.push_back(static_cast<float>(lv.second));
        norm.push_back(static_cast<float>(lv.first));
      }
  SamplingLocationsArgs a;
  a.rows = c.graph.tensor(c.node.inputs[0]).shape[0];
  a.n = static_cast<int64_t>(norm.size());
  a.offsets = static_cast<const float*>(c.in[0]);
  a.ref = c.in.size() == 2 ? static_cast<const float*>(c.in[1]) : nullptr;
  a.y = static_cast<float*>(c.out[0]);
  return std::make_unique<LocationsStep>(c.kernels.sampling_locations, a, std::move(norm));
}

// msda ------------------------------------------------------------------------------------------

std::vector<MsdaLevel> msda_levels(const Deform& d) {
  std::vector<MsdaLevel> v;
  int64_t start = 0;
  for (const auto& lv : d.levels) {
    v.push_back({static_cast<int32_t>(lv.first), static_cast<int32_t>(lv.second), start});
    start += lv.first * lv.second;
  }
  return v;
}

int64_t pixels_of(const Deform& d) {
  int64_t s = 0;
  for (const auto& lv : d.levels) s += lv.first * lv.second;
  return s;
}

int64_t head_dim_of(const Node& n, const Deform& d, int64_t width) {
  if (width % d.heads || !msda_head_dim_supported(width / d.heads))
    fail_node(n, "width " + std::to_string(width) + " over " + std::to_string(d.heads) +
                     " heads gives an unsupported head dimension (a multiple of 8 from 8 to 64)");
  return width / d.heads;
}

void infer_msda(const Node& n, Graph& g) {
  expect_inputs(n, 3, 3, "(value, locations, weights)");
  const Deform d = deform_of(n);
  const Tensor& v = input_of(n, g, 0, DType::f32, -1, "value");
  const int64_t width = v.shape.back();
  head_dim_of(n, d, width);
  if (rows_of(v) != pixels_of(d))
    fail_node(n, "value '" + v.name + "' " + shape_str(v.shape) + " must hold " +
                     std::to_string(pixels_of(d)) + " pixel rows (the levels' maps)");
  const int64_t Q = g.tensor(n.inputs[1]).shape.empty() ? 0 : g.tensor(n.inputs[1]).shape[0];
  expect_samples(n, g, 1, Q, 2 * d.samples(), "locations");
  expect_samples(n, g, 2, Q, d.samples(), "weights");
  set_output(g, n, 0, DType::f32, {Q, width});
}

Cost cost_msda(const Node& n, const Graph& g) {
  const Deform d = deform_of(n);
  const double Q = static_cast<double>(g.tensor(n.outputs[0]).shape[0]);
  const double dh = static_cast<double>(g.tensor(n.outputs[0]).shape[1] / d.heads);
  return {Q * static_cast<double>(d.samples()) * (8.0 * dh + 20.0), node_bytes(n, g)};
}

template <class Fn, class Args>
class MsdaStep : public Step {
 public:
  MsdaStep(Fn fn, Args a, std::vector<MsdaLevel> levels)
      : fn_(fn), args_(a), levels_(std::move(levels)) {
    args_.level = levels_.data();
  }
  void run(ThreadSlice ts) override { fn_(args_, ts); }

 private:
  Fn fn_;
  Args args_;
  std::vector<MsdaLevel> levels_;
};

std::unique_ptr<Step> bind_msda(const BindContext& c) {
  const Deform d = deform_of(c.node);
  const Tensor& v = c.graph.tensor(c.node.inputs[0]);
  MsdaArgs a;
  a.queries = c.graph.tensor(c.node.outputs[0]).shape[0];
  a.heads = static_cast<int32_t>(d.heads);
  a.head_dim = static_cast<int32_t>(v.shape.back() / d.heads);
  a.levels = static_cast<int32_t>(d.levels.size());
  a.points = static_cast<int32_t>(d.points);
  a.value = static_cast<const float*>(c.in[0]);
  a.ldv = v.shape.back();
  a.locations = static_cast<const float*>(c.in[1]);
  a.weights = static_cast<const float*>(c.in[2]);
  a.out = static_cast<float*>(c.out[0]);
  a.ldo = v.shape.back();
  return std::make_unique<MsdaStep<MsdaFn, MsdaArgs>>(c.kernels.msda, a, msda_levels(d));
}

// msda_cameras ----------------------------------------------------------------------------------

void infer_msda_cameras(const Node& n, Graph& g) {
  expect_inputs(n, 6, 6, "(value, query_begin, pair_camera, pair_ref, offsets, weights)");
  const Deform d = deform_of(n);
  const Tensor& v = input_of(n, g, 0, DType::f32, 3, "value");
  const int64_t cameras = v.shape[0], width = v.shape[2];
  head_dim_of(n, d, width);
  if (v.shape[1] != pixels_of(d))
    fail_node(n, "value '" + v.name + "' " + shape_str(v.shape) + " must hold " +
                     std::to_string(pixels_of(d)) + " pixel rows per camera");
  const Tensor& qb = g.tensor(n.inputs[1]);
  const Tensor& pc = g.tensor(n.inputs[2]);
  const Tensor& pr = g.tensor(n.inputs[3]);
  if (qb.dtype != DType::i32 || qb.shape.size() != 1 || qb.shape[0] < 2 || pc.dtype != DType::i32 ||
      pc.shape.size() != 1 || pr.dtype != DType::f32 || pr.shape.size() != 3 ||
      pr.shape[0] != pc.shape[0] || pr.shape[2] != 2 || pr.shape[1] <= 0)
    fail_node(n, "pair tables must be i32 [Q + 1], i32 [pairs], f32 [pairs, anchors, 2], got " +
                     shape_str(qb.shape) + ", " + shape_str(pc.shape) + ", " + shape_str(pr.shape));
  const int64_t Q = qb.shape[0] - 1, pairs = pc.shape[0];
  if (qb.data && pc.data) {
    const int32_t* begin = static_cast<const int32_t*>(qb.data);
    const int32_t* cam = static_cast<const int32_t*>(pc.data);
    if (begin[0] != 0 || begin[Q] != pairs)
      fail_node(n, "query_begin does not span the pair table");
    for (int64_t q = 0; q < Q; ++q)
      if (begin[q + 1] < begin[q])
        fail_node(n, "query_begin decreases at query " + std::to_string(q));
    for (int64_t k = 0; k < pairs; ++k)
      if (cam[k] < 0 || cam[k] >= cameras)
        fail_node(n, "pair " + std::to_string(k) + " names camera " + std::to_string(cam[k]));
  }
  expect_samples(n, g, 4, Q, 2 * d.samples(), "offsets");
  expect_samples(n, g, 5, Q, d.samples(), "weights");
  set_output(g, n, 0, DType::f32, {Q, width});
}

Cost cost_msda_cameras(const Node& n, const Graph& g) {
  const Deform d = deform_of(n);
  const double pairs = static_cast<double>(g.tensor(n.inputs[2]).shape[0]);
  const double dh = static_cast<double>(g.tensor(n.outputs[0]).shape[1] / d.heads);
  return {pairs * static_cast<double>(d.samples()) * (8.0 * dh + 20.0), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_msda_cameras(const BindContext& c) {
  const Deform d = deform_of(c.node);
  const Tensor& v = c.graph.tensor(c.node.inputs[0]);
  MsdaCamerasArgs a;
  a.heads = static_cast<int32_t>(d.heads);
  a.head_dim = static_cast<int32_t>(v.shape[2] / d.heads);
  a.levels = static_cast<int32_t>(d.levels.size());
  a.points = static_cast<int32_t>(d.points);
  a.value = static_cast<const float*>(c.in[0]);
  a.ldv = v.shape[2];
  a.camera_stride = v.shape[1] * v.shape[2];
  a.pairs.queries = c.graph.tensor(c.node.inputs[1]).shape[0] - 1;
  a.pairs.cameras = static_cast<int32_t>(v.shape[0]);
  a.pairs.anchors = static_cast<int32_t>(c.graph.tensor(c.node.inputs[3]).shape[1]);
  a.pairs.query_begin = static_cast<const int32_t*>(c.in[1]);
  a.pairs.pair_camera = static_cast<const int32_t*>(c.in[2]);
  a.pairs.pair_ref = static_cast<const float*>(c.in[3]);
  a.offsets = static_cast<const float*>(c.in[4]);
  a.weights = static_cast<const float*>(c.in[5]);
  a.out = static_cast<float*>(c.out[0]);
  a.ldo = v.shape[2];
  return std::make_unique<MsdaStep<MsdaCamerasFn, MsdaCamerasArgs>>(c.kernels.msda_cameras, a,
                                                                    msda_levels(d));
}

// bev_sample ------------------------------------------------------------------------------------

void infer_bev_sample(const Node& n, Graph& g) {
  expect_inputs(n, 2, 2, "(bev, table)");
  const Tensor& bev = input_of(n, g, 0, DType::f32, 3, "bev");
  const Tensor& table = input_of(n, g, 1, DType::u8, 2, "table");
  check_bev_table(n, bev, table);
  set_output(g, n, 0, DType::f32, {table.shape[0], bev.shape[2]});
}

Cost cost_bev_sample(const Node& n, const Graph& g) {
  const Tensor& out = g.tensor(n.outputs[0]);
  return {8.0 * static_cast<double>(out.numel()),
          static_cast<double>(g.tensor(n.inputs[1]).nbytes + 5 * out.nbytes)};
}

std::unique_ptr<Step> bind_bev_sample(const BindContext& c) {
  const Tensor& bev = c.graph.tensor(c.node.inputs[0]);
  BevSampleTableArgs a;
  a.bev = static_cast<const float*>(c.in[0]);
  a.channels = static_cast<int32_t>(bev.shape[2]);
  a.points = c.graph.tensor(c.node.inputs[1]).shape[0];
  a.table = static_cast<const BevSampleTableEntry*>(c.in[1]);
  a.out = static_cast<float*>(c.out[0]);
  a.ldo = bev.shape[2];
  return kernel_step(c.kernels.bev_sample_table, a);
}

}  // namespace

void register_attention_ops(std::vector<OpDef>& ops) {
  OpDef mha = make_op("mha", infer_mha, cost_mha, {"mha"}, bind_mha);
  mha.scratch_bytes = scratch_mha;
  ops.push_back(mha);
  ops.push_back(make_op("sampling_locations", infer_locations, cost_locations,
                        {"sampling_locations"}, bind_locations, 0));
  ops.push_back(make_op("msda", infer_msda, cost_msda, {"msda"}, bind_msda));
  ops.push_back(make_op("msda_cameras", infer_msda_cameras, cost_msda_cameras, {"msda_cameras"},
                        bind_msda_cameras));
  ops.push_back(make_op("bev_sample", infer_bev_sample, cost_bev_sample, {"bev_sample_table"},
                        bind_bev_sample));
}

}  // namespace dvr
