// The planning head after its dense layers, the scorer's combination, the projection filter and the
// choice (weights/E2E.md).
//   waypoint_pool      (a [V, K], samples [V * K, C]) -> [V, C], sum_k a_k s_k
//   bev_waypoint_pool  (a [V, K], bev [R, C', C], table u8 [V * K, 32]) -> [V, C]: the same with
//                      the samples taken through a bev_sample table and never stored
//   traj_offset        (vocabulary [V, P, 3], offsets [V, P * 3]) -> v + (o_x, o_y, tanh(o_h) pi)
//   scorer_combine     (weights f32 [M], in_0, ..., in_{M-1}) -> (scores [V, M], rank [V]);
//                      attribute kinds [M]: 0 = ternary (in_m [V, 3] probabilities of 0, 0.5, 1),
//                      1 = value (in_m [V, 1], used as is)
//   projection_filter  (traj [V, P, 3], mask (f32 logits or u8) [h, w], camera f32 [23]) ->
//                      (keep u8 [V], informative u8 [V]); attribute ground_z; camera = K (9),
//                      R_c2e (9), t_c2e (3), width, height (a compile-time constant)
//   choose_candidate   (rank [V], keep u8 [V], traj [V, P, 3], scores [V, M], informative u8 [V])
//                      -> (index i32 [1], trajectory [P, 3], score [1], counts i32 [2],
//                      all_dropped i32 [1], topk i32 [k], status i32 [3]); attribute topk
#include "kernels/planning/planning.h"

#include <cstring>

#include "graph/ops/op_list.h"
#include "graph/ops/op_util.h"

namespace dvr {

namespace {

using namespace ops;

// waypoint_pool ---------------------------------------------------------------------------------

void infer_pool(const Node& n, Graph& g) {
  expect_inputs(n, 2, 2, "(a, samples)");
  const Tensor& a = input_of(n, g, 0, DType::f32, 2, "a");
  const Tensor& s = input_of(n, g, 1, DType::f32, 2, "samples");
  if (s.shape[0] != a.shape[0] * a.shape[1])
    fail_node(n, "samples " + shape_str(s.shape) + " must have " +
                     std::to_string(a.shape[0] * a.shape[1]) + " rows for weights " +
                     shape_str(a.shape));
  set_output(g, n, 0, DType::f32, {a.shape[0], s.shape[1]});
}

Cost cost_pool(const Node& n, const Graph& g) {
  return {2.0 * static_cast<double>(g.tensor(n.inputs[1]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_pool(const BindContext& c) {
  const Tensor& a = c.graph.tensor(c.node.inputs[0]);
  return kernel_step(
      c.kernels.waypoint_pool,
      WaypointPoolArgs{a.shape[0], a.shape[1], c.graph.tensor(c.node.inputs[1]).shape[1],
                       static_cast<const float*>(c.in[0]), static_cast<const float*>(c.in[1]),
                       static_cast<float*>(c.out[0])});
}

// bev_waypoint_pool -----------------------------------------------------------------------------

void infer_bev_pool(const Node& n, Graph& g) {
  expect_inputs(n, 3, 3, "(a, bev, table)");
  const Tensor& a = input_of(n, g, 0, DType::f32, 2, "a");
  const Tensor& bev = input_of(n, g, 1, DType::f32, 3, "bev");
  const Tensor& table = input_of(n, g, 2, DType::u8, 2, "table");
  check_bev_table(n, bev, table);
  if (table.shape[0] != a.shape[0] * a.shape[1])
    fail_node(n, "table '" + table.name + "' must hold " + std::to_string(a.shape[0] * a.shape[1]) +
                     " waypoints for weights " + shape_str(a.shape) + ", got " +
                     shape_str(table.shape));
  set_output(g, n, 0, DType::f32, {a.shape[0], bev.shape[2]});
}

Cost cost_bev_pool(const Node& n, const Graph& g) {
  const double samples = static_cast<double>(g.tensor(n.inputs[2]).shape[0]);
  const double C = static_cast<double>(g.tensor(n.inputs[1]).shape[2]);
  return {10.0 * samples * C,
          static_cast<double>(g.tensor(n.inputs[0]).nbytes + g.tensor(n.inputs[2]).nbytes) +
              4.0 * samples * C * 4.0 + static_cast<double>(g.tensor(n.outputs[0]).nbytes)};
}

std::unique_ptr<Step> bind_bev_pool(const BindContext& c) {
  const Tensor& a = c.graph.tensor(c.node.inputs[0]);
  BevWaypointPoolArgs args;
  args.rows = a.shape[0];
  args.waypoints = a.shape[1];
  args.channels = c.graph.tensor(c.node.inputs[1]).shape[2];
  args.a = static_cast<const float*>(c.in[0]);
  args.bev = static_cast<const float*>(c.in[1]);
  args.table = static_cast<const BevSampleTableEntry*>(c.in[2]);
  args.out = static_cast<float*>(c.out[0]);
  return kernel_step(c.kernels.bev_waypoint_pool, args);
}

// traj_offset -----------------------------------------------------------------------------------

void infer_offset(const Node& n, Graph& g) {
  expect_inputs(n, 2, 2, "(vocabulary, offsets)");
  const Tensor& v = input_of(n, g, 0, DType::f32, 3, "vocabulary");
  if (v.shape[2] != 3)
    fail_node(n, "vocabulary '" + v.name + "' must be [V, poses, 3], got " + shape_str(v.shape));
  expect_shape(n, input_of(n, g, 1, DType::f32, 2, "offsets"), {v.shape[0], v.shape[1] * 3},
               "offsets");
  set_output(g, n, 0, DType::f32, v.shape);
}

Cost cost_offset(const Node& n, const Graph& g) {
  return {10.0 * static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_offset(const BindContext& c) {
  return kernel_step(
      c.kernels.traj_offset,
      TrajOffsetArgs{c.graph.tensor(c.node.outputs[0]).numel(), static_cast<const float*>(c.in[0]),
                     static_cast<const float*>(c.in[1]), static_cast<float*>(c.out[0])});
}

// scorer_combine --------------------------------------------------------------------------------

void infer_combine(const Node& n, Graph& g) {
  const std::vector<int64_t>& kinds = n.attr_ints("kinds");
  const size_t M = kinds.size();
  if (M == 0 || M > static_cast<size_t>(kScorerMaxMetrics) || n.inputs.size() != M + 1)
    fail_node(n, "expects inputs (weights, one score input per entry of 'kinds'), 1 to " +
                     std::to_string(kScorerMaxMetrics) + " metrics");
  expect_shape(n, input_of(n, g, 0, DType::f32, 1, "weights"), {static_cast<int64_t>(M)},
               "weights");
  const int64_t V = g.tensor(n.inputs[1]).shape.empty() ? 0 : g.tensor(n.inputs[1]).shape[0];
  for (size_t m = 0; m < M; ++m) {
    if (kinds[m] != 0 && kinds[m] != 1)
      fail_node(n, "kind " + std::to_string(kinds[m]) + " is neither 0 nor 1");
    expect_shape(n, input_of(n, g, m + 1, DType::f32, 2, "score input"), {V, kinds[m] == 0 ? 3 : 1},
                 "score input");
  }
  set_output(g, n, 0, DType::f32, {V, static_cast<int64_t>(M)});
  set_output(g, n, 1, DType::f32, {V});
}

Cost cost_combine(const Node& n, const Graph& g) {
  return {4.0 * static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_combine(const BindContext& c) {
  const std::vector<int64_t>& kinds = c.node.attr_ints("kinds");
  ScorerCombineArgs a;
  a.rows = c.graph.tensor(c.node.outputs[1]).shape[0];
  a.metrics = static_cast<int32_t>(kinds.size());
  for (size_t m = 0; m < kinds.size(); ++m) {
    a.in[m] = static_cast<const float*>(c.in[m + 1]);
    a.ld[m] = kinds[m] == 0 ? 3 : 1;
    a.kind[m] = kinds[m] == 0 ? ScoreKind::ternary : ScoreKind::value;
  }
  a.weights = static_cast<const float*>(c.in[0]);
  a.scores = static_cast<float*>(c.out[0]);
  a.rank = static_cast<float*>(c.out[1]);
  return kernel_step(c.kernels.scorer_combine, a);
}

// projection_filter -----------------------------------------------------------------------------

constexpr int64_t kCameraFloats = 23;

void infer_filter(const Node& n, Graph& g) {
  expect_inputs(n, 3, 3, "(traj, mask, camera)");
  const Tensor& traj = input_of(n, g, 0, DType::f32, 3, "traj");
  if (traj.shape[2] != 3)
    fail_node(n, "traj '" + traj.name + "' must be [V, poses, 3], got " + shape_str(traj.shape));
  const Tensor& mask = g.tensor(n.inputs[1]);
  if ((mask.dtype != DType::f32 && mask.dtype != DType::u8) || mask.shape.size() != 2 ||
      mask.layout != "row_major")
    fail_node(n, "mask '" + mask.name + "' must be f32 logits or u8 [h, w], got " +
                     dtype_name(mask.dtype) + " " + shape_str(mask.shape));
  const Tensor& cam = input_of(n, g, 2, DType::f32, 1, "camera");
  expect_shape(n, cam, {kCameraFloats}, "camera");
  if (!cam.data) fail_node(n, "camera '" + cam.name + "' must be a compile-time constant");
  n.attr_f("ground_z");
  if (n.outputs.size() != 2) fail_node(n, "has 2 outputs (keep, informative)");
  set_output(g, n, 0, DType::u8, {traj.shape[0]});
  set_output(g, n, 1, DType::u8, {traj.shape[0]});
}

Cost cost_filter(const Node& n, const Graph& g) {
  return {40.0 * static_cast<double>(g.tensor(n.inputs[0]).numel() / 3), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_filter(const BindContext& c) {
  const Tensor& traj = c.graph.tensor(c.node.inputs[0]);
  const Tensor& mask = c.graph.tensor(c.node.inputs[1]);
  ProjectionFilterArgs a;
  a.candidates = traj.shape[0];
  a.poses = traj.shape[1];
  a.traj = static_cast<const float*>(c.in[0]);
  a.ground_z = static_cast<float>(c.node.attr_f("ground_z"));
  a.mask_h = static_cast<int32_t>(mask.shape[0]);
  a.mask_w = static_cast<int32_t>(mask.shape[1]);
  if (mask.dtype == DType::u8)
    a.mask = static_cast<const uint8_t*>(c.in[1]);
  else
    a.mask_logits = static_cast<const float*>(c.in[1]);
  a.keep = static_cast<uint8_t*>(c.out[0]);
  a.informative = static_cast<uint8_t*>(c.out[1]);
  const float* cam = static_cast<const float*>(c.in[2]);
  std::memcpy(a.camera.K, cam, 9 * sizeof(float));
  std::memcpy(a.camera.R, cam + 9, 9 * sizeof(float));
  std::memcpy(a.camera.t, cam + 18, 3 * sizeof(float));
  a.camera.width = cam[21];
  a.camera.height = cam[22];
  return kernel_step(c.kernels.projection_filter, a);
}

// choose_candidate ------------------------------------------------------------------------------

void infer_choose(const Node& n, Graph& g) {
  expect_inputs(n, 5, 5, "(rank, keep, traj, scores, informative)");
  const Tensor& rank = input_of(n, g, 0, DType::f32, 1, "rank");
  const int64_t V = rank.shape[0];
  expect_shape(n, input_of(n, g, 1, DType::u8, 1, "keep"), {V}, "keep");
  const Tensor& traj = input_of(n, g, 2, DType::f32, 3, "traj");
  if (traj.shape[0] != V || traj.shape[2] != 3)
    fail_node(n, "traj '" + traj.name + "' must be [" + std::to_string(V) + ", poses, 3], got " +
                     shape_str(traj.shape));
  const Tensor& scores = input_of(n, g, 3, DType::f32, 2, "scores");
  if (scores.shape[0] != V || scores.shape[1] > kScorerMaxMetrics)
    fail_node(n, "scores '" + scores.name + "' must be [" + std::to_string(V) + ", metrics <= " +
                     std::to_string(kScorerMaxMetrics) + "], got " + shape_str(scores.shape));
  expect_shape(n, input_of(n, g, 4, DType::u8, 1, "informative"), {V}, "informative");
  if (V >= (int64_t{1} << 31)) fail_node(n, "too many candidates");
  const int64_t k = positive_attr(n, "topk");
  if (n.outputs.size() != 7)
    fail_node(n, "has 7 outputs (index, trajectory, score, counts, all_dropped, topk, status)");
  set_output(g, n, 0, DType::i32, {1});
  set_output(g, n, 1, DType::f32, {traj.shape[1], 3});
  set_output(g, n, 2, DType::f32, {1});
  set_output(g, n, 3, DType::i32, {2});
  set_output(g, n, 4, DType::i32, {1});
  set_output(g, n, 5, DType::i32, {k});
  set_output(g, n, 6, DType::i32, {3});
}

Cost cost_choose(const Node& n, const Graph& g) {
  return {static_cast<double>(g.tensor(n.inputs[0]).numel() * (1 + n.attr_i("topk"))),
          node_bytes(n, g)};
}

std::unique_ptr<Step> bind_choose(const BindContext& c) {
  const Tensor& traj = c.graph.tensor(c.node.inputs[2]);
  ChooseCandidateArgs a;
  a.candidates = traj.shape[0];
  a.poses = traj.shape[1];
  a.rank = static_cast<const float*>(c.in[0]);
  a.keep = static_cast<const uint8_t*>(c.in[1]);
  a.traj = static_cast<const float*>(c.in[2]);
  a.scores = static_cast<const float*>(c.in[3]);
  a.metrics = static_cast<int32_t>(c.graph.tensor(c.node.inputs[3]).shape[1]);
  a.informative = static_cast<const uint8_t*>(c.in[4]);
  a.topk = static_cast<int32_t>(c.node.attr_i("topk"));
  a.index = static_cast<int32_t*>(c.out[0]);
  a.trajectory = static_cast<float*>(c.out[1]);
  a.score = static_cast<float*>(c.out[2]);
  a.counts = static_cast<int32_t*>(c.out[3]);
  a.all_dropped = static_cast<int32_t*>(c.out[4]);
  a.topk_index = static_cast<int32_t*>(c.out[5]);
  a.status = static_cast<int32_t*>(c.out[6]);
  a.eligible = static_cast<uint8_t*>(c.scratch);
  return kernel_step(c.kernels.choose_candidate, a);
}

// One byte per candidate, on the one thread that chooses.
uint64_t scratch_choose(const Node& n, const Graph& g, int) {
  return static_cast<uint64_t>(g.tensor(n.inputs[0]).numel());
}

}  // namespace

void register_planning_ops(std::vector<OpDef>& ops) {
  ops.push_back(make_op("waypoint_pool", infer_pool, cost_pool, {"waypoint_pool"}, bind_pool));
  ops.push_back(make_op("bev_waypoint_pool", infer_bev_pool, cost_bev_pool, {"bev_waypoint_pool"},
                        bind_bev_pool));
  ops.push_back(make_op("traj_offset", infer_offset, cost_offset, {"traj_offset"}, bind_offset));
  ops.push_back(
      make_op("scorer_combine", infer_combine, cost_combine, {"scorer_combine"}, bind_combine));
  ops.push_back(
      make_op("projection_filter", infer_filter, cost_filter, {"projection_filter"}, bind_filter));
  OpDef choose =
      make_op("choose_candidate", infer_choose, cost_choose, {"choose_candidate"}, bind_choose);
  choose.scratch_bytes = scratch_choose;
  ops.push_back(choose);
}

}  // namespace dvr
