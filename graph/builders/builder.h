#pragma once
// Graph builders: assemble the graph a model file describes from its hyper-parameters
// (`diffvla_pp.*` metadata). Every shape comes from the file; a file whose tensors disagree with its
// hyper-parameters is rejected with a message naming the tensor.
#include <cstring>
#include <optional>
#include <utility>
#include <vector>

#include "graph/calibration.h"
#include "graph/ir.h"
#include "kernels/core/level.h"
#include "weights/model_file.h"

namespace dvr {

// Which branches of a DiffVLA++ file a graph holds (weights/VLA.md, ARCHITECTURE §9).
enum class Branches : uint8_t {
  // Every branch of the file; with both, the VLA trajectory, its scoring through the planning head
  // and the arbiter in the same graph as the E2E branch (the every-cycle mode).
  all,
  e2e,  // the E2E branch alone
  // E2E + the scoring of a VLA trajectory bound at run time (inputs "vla.trajectory" f32 [8, 3],
  // "vla.available" i32 [1]) + the arbiter: the cycle plan of the asynchronous mode.
  e2e_scoring,
  vla,  // the VLA trajectory alone: the VLA plan of the asynchronous mode
};

struct BuildOptions {
  Branches branches = Branches::all;
  // Replaces the camera rig stored in the file (cameras the graph uses must all be present).
  std::optional<Calibration> calibration;
  // ISA level of the kernels that compute compile-time constants. Their exact variants give the
  // same bytes at every level; this only chooses how fast the constants are made.
  Level level = Level::scalar;
  // E2E: a drivable-area mask the caller supplies replaces the built-in network in the projection
  // filter. The graph then takes the input "drivable_mask" (u8 [h, w] of this (h, w), drivable where
  // non-zero) and has no "drivable_logits" output.
  std::optional<std::pair<int64_t, int64_t>> drivable_mask_size;
  // E2E: also expose intermediate tensors as outputs, for comparisons with the reference:
  // "input.<CAM>" [1, H, W, 3] (preprocessed camera inputs), "drivable_input" [1, h, w, 3],
  // "neck_values" [N, S, d], "agent_features" [A, d].
  bool expose_intermediates = false;
};

// Dispatches on `diffvla_pp.graph` ("mlp", "diffvla_pp").
Graph build_graph(const ModelFile& model, const BuildOptions& options = {});

// A DiffVLA++ file: the branches of `diffvla_pp.branches` that options.branches selects
// (builders/vla.cpp). VLA inputs: image.<CAM> for the VLA views (shared with the E2E branch) and
// ego_status. VLA outputs: vla.trajectory [8, 3], vla.action_hidden [8, D], vla.command i32 [1];
// with the scoring: vla.plan_features [1, d], vla.scores [1, metrics], vla.rank_score [1] and the
// arbiter's arbiter.decision i32 [2] (source 0 E2E / 1 VLA, ArbiterReason), arbiter.trajectory
// [8, 3], arbiter.score [1]. With expose_intermediates also vla.input.<CAM> [1, S, S, 3],
// vla.clip_output [V, 1 + T, d] (class token first), vla.adapter_out [V, t, d],
// vla.visual_tokens [V, t, D], vla.llm_input [L, D], vla.waypoint_raw [8, 3].
Graph build_diffvla_pp(const ModelFile& model, const BuildOptions& options);
// True when the file holds `branch` ("e2e" or "vla"; a file without diffvla_pp.branches holds e2e).
bool model_has_branch(const ModelFile& model, const std::string& branch);

// The E2E branch of DiffVLA++ (weights/E2E.md). Inputs: image.<CAM> (u8 [h, w, 3] at the camera's
// native size) for every E2E camera and the drivable-area camera, ego_status (f32 [32]) and, when
// asked for, drivable_mask. Outputs: bev, agent_boxes, agent_logits, seg_logits, plan_features,
// traj_pred, scores, rank_score, drivable_logits, the filter (filter.keep u8 [V], filter.counts
// i32 [kept, dropped], filter.all_dropped) and the choice (choice.index, choice.trajectory,
// choice.score, choice.topk: best first, -1 past the number of candidates).
Graph build_e2e(const ModelFile& model, const BuildOptions& options);

// A stack of Linear(+ReLU) layers: input "x" [rows, input_dim] -> output "y" [rows, output_dim].
// Keys: diffvla_pp.mlp.{rows, input_dim, hidden_dims, output_dim}; tensors
// mlp.layers.<i>.{weight [out, in] gemm_f32_nr16, bias [out]}.
Graph build_mlp(const ModelFile& model);

// Adds a weight tensor after checking it against the shape the hyper-parameters imply.
int add_checked_weight(Graph& g, const ModelFile& model, const std::string& name, DType dtype,
                       const std::vector<int64_t>& shape, const std::string& layout = "row_major");

// A real hyper-parameter as f32, finite and within [lo, hi] (the plausible range the component's
// builder documents); throws dvr::Error naming the key, its value and the range. The overload with
// `def` is for optional keys.
float hyper_float(const ModelFile& model, const std::string& key, double lo, double hi);
float hyper_float(const ModelFile& model, const std::string& key, double lo, double hi, double def);
// Every element of an f32 array hyper-parameter, each checked as hyper_float does.
std::vector<float> hyper_floats(const ModelFile& model, const std::string& key, double lo,
                                double hi);

// The bytes of `v`, for Graph::add_constant.
template <class T>
std::vector<unsigned char> as_bytes(const std::vector<T>& v) {
  std::vector<unsigned char> b(v.size() * sizeof(T));
  if (!v.empty()) std::memcpy(b.data(), v.data(), b.size());
  return b;
}

// Rows [k0, k1) of a packed K x N GEMM operand (gemm_f32_nr16), packed again.
std::vector<float> packed_rows(const float* packed, int64_t K, int64_t N, int64_t k0, int64_t k1);

}  // namespace dvr
