// Ops of the VLA branch (weights/VLA.md): the CLIP tower, the LLM prefill, sequence assembly and
// the scoring of the VLA trajectory.
//   quantize_q8        x f32 [..., K] -> u8 [M, q8_rows_stride(K)] in layout q8_rows (the 8-bit
//                      activation rows of kernels/qgemm/qgemm.h; K a multiple of 32)
//   qlinear_q8_0,      (x q8_rows [M, stride(K)], weight u8 [N, K] in layout q8_0_x16 / q4_0_x16
//   qlinear_q4_0       [, bias f32 [N]]) -> f32 [M, c1 - c0]: output columns [c0, c1) of
//                      x · Wᵀ (+ b); attributes col_begin (0, a multiple of 16), col_end (N)
//   rms_norm           (x [..., n], w [n]) -> RMSNorm over the last dimension; attribute eps
//                      (1e-5)                                                     (in place on x)
//   rope               (x [T, W], positions i32 [T], cos [P, dh/2], sin [P, dh/2]) -> x with the
//                      first `heads` heads of head_dim columns of every row rotated; the other
//                      columns copied                                             (in place on x)
//   flash_attention    (q_src [B * Lq, Wq], kv_src [B * Lk, Wkv][, index i32 [1]]) ->
//                      [B * Lq, heads * head_dim]: per batch entry, softmax(q kᵀ / √dh) v over
//                      the heads with q, k, v at columns q_col, k_col, v_col of their rows;
//                      attributes heads, kv_heads (heads), head_dim, causal (0 | 1), batch (1);
//                      with an index, kv_lengths[index] keys of each entry are used (queries are
//                      the last Lq of them)
//   swiglu             gu [..., 2F] ([gate | up]) -> silu(gate) · up [..., F]
//   patch_embed        (weight conv2d_f32 [d, 3, P, P], class [d], position [1 + T, d], image_0,
//                      ..., image_{V-1} [1, H, W, 3]) -> [V, 1 + T, d]: class token + patches +
//                      position embedding per view
//   transpose_rows     x [B, R, C] -> [B, C, rows]: rows [row_begin, row_begin + rows) of every
//                      entry, transposed; attributes row_begin (0), rows (R - row_begin)
//   gather_rows        (src_0, ..., src_{S-1}, layout i32 [variants, n, 2][, index i32 [1]]) ->
//                      [n, W]: row r is row layout[v, r, 1] of source layout[v, r, 0] (a zero row
//                      for source -1), v = the index (0 without one; clamped); the sources share
//                      dtype, layout and row width W; attribute shape (optional) views the result
//   navigation_command ego_status f32 [>= 4] -> i32 [1] (kernels/arbiter/arbiter.h)
//   bev_sample_points  (bev [R, C, d], points [P, k >= 2]: ego x, y in the first two columns) ->
//                      [P, d]: the direct bilinear form of bev_sample; attribute half_extent_m
//   arbiter            (e2e_trajectory [P, 3], e2e_score [1], vla_trajectory [P, 3], vla_score [1]
//                      [, vla_available i32 [1]]) -> (decision i32 [2], trajectory [P, 3],
//                      score [1])
#include <algorithm>
#include <cstring>

#include "graph/ops/op_list.h"
#include "graph/ops/op_util.h"
#include "kernels/arbiter/arbiter.h"
#include "kernels/attention/attention.h"
#include "kernels/bev_sample/bev_sample.h"
#include "kernels/conv/conv2d_f32.h"
#include "kernels/elementwise/elementwise.h"
#include "kernels/elementwise/rope.h"
#include "kernels/norm/norm.h"
#include "kernels/patch/patch_embed_f32.h"
#include "kernels/qgemm/qgemm.h"
#include "kernels/rows/rows.h"

namespace dvr {

namespace {

using namespace ops;

constexpr const char* kQ8Rows = "q8_rows";

// quantize_q8 -----------------------------------------------------------------------------------

void infer_quantize(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  const Tensor& x = input_of(n, g, 0, DType::f32, -1, "x");
  const int64_t K = x.shape.back();
  if (K % kQBlock)
    fail_node(n, "row width " + std::to_string(K) + " of '" + x.name + "' is not a multiple of " +
                     std::to_string(kQBlock));
  set_output(g, n, 0, DType::u8, {rows_of(x), q8_rows_stride(K)});
  g.tensor(n.outputs[0]).layout = kQ8Rows;
}

Cost cost_quantize(const Node& n, const Graph& g) {
  return {4.0 * static_cast<double>(g.tensor(n.inputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_quantize(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  QuantizeQ8RowsArgs a;
  a.M = rows_of(x);
  a.K = x.shape.back();
  a.x = static_cast<const float*>(c.in[0]);
  a.ldx = a.K;
  a.out = static_cast<uint8_t*>(c.out[0]);
  return kernel_step(c.kernels.quantize_q8_rows, a);
}

// qlinear ---------------------------------------------------------------------------------------

QWeightType qweight_of(const Node& n) {
  return n.op == "qlinear_q8_0" ? QWeightType::q8_0 : QWeightType::q4_0;
}

struct QColumns {
  int64_t begin = 0, end = 0;
};

QColumns qcolumns(const Node& n, int64_t N) {
  QColumns c{n.attr_i("col_begin", 0), n.attr_i("col_end", N)};
  if (c.begin < 0 || c.begin % kQPanelCols || c.end <= c.begin || c.end > N)
    fail_node(n, "columns [" + std::to_string(c.begin) + ", " + std::to_string(c.end) +
                     ") are not a range of the " + std::to_string(N) +
                     " outputs starting at a multiple of " + std::to_string(kQPanelCols));
  return c;
}

void infer_qlinear(const Node& n, Graph& g) {
  expect_inputs(n, 2, 3, "(x, weight[, bias])");
  const QWeightType t = qweight_of(n);
  const Tensor& x = g.tensor(n.inputs[0]);
  const Tensor& w = g.tensor(n.inputs[1]);
  if (w.dtype != DType::u8 || w.shape.size() != 2 || w.layout != qweight_layout_name(t))
    fail_node(n, "weight '" + w.name + "' must be u8 [N, K] in layout " +
                     qweight_layout_name(t) + ", got " + dtype_name(w.dtype) + " " +
                     shape_str(w.shape) + " " + w.layout);
  const int64_t N = w.shape[0], K = w.shape[1];
  if (K <= 0 || K % kQBlock || N <= 0)
    fail_node(n, "weight '" + w.name + "' " + shape_str(w.shape) + ": K must be a multiple of " +
                     std::to_string(kQBlock));
  const uint64_t need = static_cast<uint64_t>(qgemm_packed_bytes(t, N, K));
  if (w.nbytes != need)
    fail_node(n, "weight '" + w.name + "' holds " + std::to_string(w.nbytes) + " bytes, " +
                     qweight_layout_name(t) + " " + shape_str(w.shape) + " needs " +
                     std::to_string(need));
  if (x.dtype != DType::u8 || x.layout != kQ8Rows || x.shape.size() != 2 ||
      x.shape[1] != q8_rows_stride(K))
    fail_node(n, "x '" + x.name + "' must be q8 activation rows of width " + std::to_string(K) +
                     " (u8 [M, " + std::to_string(q8_rows_stride(K)) + "], quantize_q8), got " +
                     dtype_name(x.dtype) + " " + shape_str(x.shape) + " " + x.layout);
  if (n.inputs.size() == 3)
    expect_shape(n, input_of(n, g, 2, DType::f32, 1, "bias"), {N}, "bias");
  const QColumns c = qcolumns(n, N);
  set_output(g, n, 0, DType::f32, {x.shape[0], c.end - c.begin});
}

Cost cost_qlinear(const Node& n, const Graph& g) {
  const Tensor& w = g.tensor(n.inputs[1]);
  const QColumns c = qcolumns(n, w.shape[0]);
  const double M = static_cast<double>(g.tensor(n.inputs[0]).shape[0]);
  const double N = static_cast<double>(c.end - c.begin), K = static_cast<double>(w.shape[1]);
  const double wbytes = static_cast<double>(w.nbytes) * N / static_cast<double>(w.shape[0]);
  return {2.0 * M * N * K,
          static_cast<double>(g.tensor(n.inputs[0]).nbytes + g.tensor(n.outputs[0]).nbytes) +
              wbytes};
}

std::unique_ptr<Step> bind_qlinear(const BindContext& c) {
  const QWeightType t = qweight_of(c.node);
  const Tensor& w = c.graph.tensor(c.node.inputs[1]);
  const QColumns cols = qcolumns(c.node, w.shape[0]);
  QGemmArgs a;
  a.M = c.graph.tensor(c.node.inputs[0]).shape[0];
  a.N = cols.end - cols.begin;
  a.K = w.shape[1];
  a.x = static_cast<const uint8_t*>(c.in[0]);
  a.w = static_cast<const uint8_t*>(c.in[1]) +
        (cols.begin / kQPanelCols) * qgemm_panel_bytes(t, a.K);
  a.bias = c.in.size() == 3 ? static_cast<const float*>(c.in[2]) + cols.begin : nullptr;
  a.y = static_cast<float*>(c.out[0]);
  a.ldy = a.N;
  return kernel_step(t == QWeightType::q8_0 ? c.kernels.qgemm_q8_0 : c.kernels.qgemm_q4_0, a);
}

// rms_norm --------------------------------------------------------------------------------------

void infer_rms_norm(const Node& n, Graph& g) {
  expect_inputs(n, 2, 2, "(x, w)");
  const Tensor& x = input_of(n, g, 0, DType::f32, -1, "x");
  expect_shape(n, input_of(n, g, 1, DType::f32, 1, "w"), {x.shape.back()}, "w");
  set_output(g, n, 0, DType::f32, x.shape);
}

Cost cost_rms_norm(const Node& n, const Graph& g) {
  return {4.0 * static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_rms_norm(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  RmsNormArgs a;
  a.rows = rows_of(x);
  a.n = x.shape.back();
  a.x = static_cast<const float*>(c.in[0]);
  a.ldx = a.n;
  a.w = static_cast<const float*>(c.in[1]);
  a.eps = static_cast<float>(c.node.attrs.count("eps") ? c.node.attr_f("eps") : 1e-5);
  a.y = static_cast<float*>(c.out[0]);
  a.ldy = a.n;
  return kernel_step(c.kernels.rms_norm, a);
}

// rope ------------------------------------------------------------------------------------------

void infer_rope(const Node& n, Graph& g) {
  expect_inputs(n, 4, 4, "(x, positions, cos, sin)");
  const Tensor& x = input_of(n, g, 0, DType::f32, 2, "x");
  const int64_t heads = positive_attr(n, "heads"), dh = positive_attr(n, "head_dim");
  if (dh % 2 || heads * dh > x.shape[1])
    fail_node(n, std::to_string(heads) + " heads of " + std::to_string(dh) +
                     " (even) do not fit rows of " + std::to_string(x.shape[1]));
  const Tensor& pos = g.tensor(n.inputs[1]);
  if (pos.dtype != DType::i32 || pos.numel() != x.shape[0])
    fail_node(n, "positions '" + pos.name + "' must be i32 with one value per row (" +
                     std::to_string(x.shape[0]) + "), got " + dtype_name(pos.dtype) + " " +
                     shape_str(pos.shape));
  const Tensor& cs = input_of(n, g, 2, DType::f32, 2, "cos");
  expect_shape(n, input_of(n, g, 3, DType::f32, 2, "sin"), cs.shape, "sin");
  if (cs.shape[1] != dh / 2)
    fail_node(n, "tables '" + cs.name + "' " + shape_str(cs.shape) + " must have " +
                     std::to_string(dh / 2) + " columns");
  if (pos.data) {
    const int32_t* p = static_cast<const int32_t*>(pos.data);
    for (int64_t t = 0; t < pos.numel(); ++t)
      if (p[t] < 0 || p[t] >= cs.shape[0])
        fail_node(n, "position " + std::to_string(p[t]) + " is outside the " +
                         std::to_string(cs.shape[0]) + " rows of the tables");
  }
  set_output(g, n, 0, DType::f32, x.shape);
}

Cost cost_rope(const Node& n, const Graph& g) {
  const double pairs = static_cast<double>(g.tensor(n.inputs[0]).shape[0] * n.attr_i("heads") *
                                           n.attr_i("head_dim") / 2);
  return {6.0 * pairs, node_bytes(n, g)};
}

// Out of place, the rows of this thread's share (the kernel's split) are first copied, so the
// columns the rotation does not touch arrive too.
class RopeStep : public Step {
 public:
  RopeStep(RopeFn fn, const RopeArgs& a, int64_t width) : fn_(fn), a_(a), width_(width) {}
  void run(ThreadSlice ts) override {
    if (a_.x != a_.y) {
      const Range rows = split_range(a_.tokens, ts);
      if (!rows.empty())
        std::memcpy(a_.y + rows.begin * width_, a_.x + rows.begin * width_,
                    static_cast<size_t>(rows.size() * width_) * sizeof(float));
    }
    fn_(a_, ts);
  }

 private:
  RopeFn fn_;
  RopeArgs a_;
  int64_t width_;
};

std::unique_ptr<Step> bind_rope(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  RopeArgs a;
  a.tokens = x.shape[0];
  a.heads = c.node.attr_i("heads");
  a.head_dim = c.node.attr_i("head_dim");
  a.x = static_cast<const float*>(c.in[0]);
  a.ldx = x.shape[1];
  a.y = static_cast<float*>(c.out[0]);
  a.ldy = x.shape[1];
  a.positions = static_cast<const int32_t*>(c.in[1]);
  a.cos_table = static_cast<const float*>(c.in[2]);
  a.sin_table = static_cast<const float*>(c.in[3]);
  return std::make_unique<RopeStep>(c.kernels.rope, a, x.shape[1]);
}

// flash_attention -------------------------------------------------------------------------------

struct AttentionShape {
  int64_t batch = 1, heads = 0, kv_heads = 0, dh = 0, Lq = 0, Lk = 0;
  int64_t q_col = 0, k_col = 0, v_col = 0;
  bool causal = true;
  std::vector<int64_t> kv_lengths;  // per index value, when the node takes an index
};

AttentionShape attention_shape(const Node& n, const Graph& g) {
  AttentionShape s;
  s.batch = n.attr_i("batch", 1);
  s.heads = positive_attr(n, "heads");
  s.kv_heads = n.attr_i("kv_heads", s.heads);
  s.dh = positive_attr(n, "head_dim");
  s.causal = n.attr_i("causal") != 0;
  s.q_col = n.attr_i("q_col", 0);
  s.k_col = n.attr_i("k_col", 0);
  s.v_col = n.attr_i("v_col", s.k_col + s.kv_heads * s.dh);
  if (s.batch <= 0 || s.kv_heads <= 0 || s.heads % s.kv_heads)
    fail_node(n, "batch " + std::to_string(s.batch) + ", " + std::to_string(s.heads) +
                     " query heads over " + std::to_string(s.kv_heads) +
                     " key/value heads: the batch must be positive and kv_heads divide heads");
  const Tensor& q = g.tensor(n.inputs[0]);
  const Tensor& kv = g.tensor(n.inputs[1]);
  if (q.shape.size() != 2 || kv.shape.size() != 2 || q.shape[0] % s.batch ||
      kv.shape[0] % s.batch)
    fail_node(n, "q '" + q.name + "' " + shape_str(q.shape) + " and kv '" + kv.name + "' " +
                     shape_str(kv.shape) + " must be matrices of batch x rows");
  s.Lq = q.shape[0] / s.batch;
  s.Lk = kv.shape[0] / s.batch;
  if (s.q_col < 0 || s.q_col + s.heads * s.dh > q.shape[1] || s.k_col < 0 ||
      s.k_col + s.kv_heads * s.dh > kv.shape[1] || s.v_col < 0 ||
      s.v_col + s.kv_heads * s.dh > kv.shape[1])
    fail_node(n, "the heads' columns (q at " + std::to_string(s.q_col) + ", k at " +
                     std::to_string(s.k_col) + ", v at " + std::to_string(s.v_col) +
                     ") do not fit rows of " + std::to_string(q.shape[1]) + " and " +
                     std::to_string(kv.shape[1]));
  if (n.inputs.size() == 3) {
    s.kv_lengths = n.attr_ints("kv_lengths");
    if (s.kv_lengths.empty()) fail_node(n, "an index needs attribute kv_lengths");
    for (int64_t l : s.kv_lengths)
      if (l < s.Lq || l > s.Lk)
        fail_node(n, "key length " + std::to_string(l) + " is outside [" + std::to_string(s.Lq) +
                         ", " + std::to_string(s.Lk) + "]");
  }
  return s;
}

void infer_attention(const Node& n, Graph& g) {
  expect_inputs(n, 2, 3, "(q_src, kv_src[, index])");
  input_of(n, g, 0, DType::f32, 2, "q_src");
  input_of(n, g, 1, DType::f32, 2, "kv_src");
  if (n.inputs.size() == 3) {
    const Tensor& idx = g.tensor(n.inputs[2]);
    if (idx.dtype != DType::i32 || idx.numel() != 1)
      fail_node(n, "index '" + idx.name + "' must be one i32");
  }
  const AttentionShape s = attention_shape(n, g);
  set_output(g, n, 0, DType::f32, {s.batch * s.Lq, s.heads * s.dh});
}

Cost cost_attention(const Node& n, const Graph& g) {
  const AttentionShape s = attention_shape(n, g);
  double pairs = static_cast<double>(s.Lq) * static_cast<double>(s.Lk);
  if (s.causal) pairs -= static_cast<double>(s.Lq) * static_cast<double>(s.Lq - 1) / 2.0;
  return {4.0 * static_cast<double>(s.batch * s.heads * s.dh) * pairs, node_bytes(n, g)};
}

uint64_t scratch_attention(const Node& n, const Graph& g, int threads) {
  const AttentionShape s = attention_shape(n, g);
  return flash_attention_scratch_bytes(s.Lk, s.dh, threads);
}

class AttentionStep : public Step {
 public:
  AttentionStep(FlashAttentionFn fn, std::vector<FlashAttentionArgs> per_batch,
                const int32_t* index, std::vector<int64_t> kv_lengths)
      : fn_(fn), args_(std::move(per_batch)), index_(index), kv_lengths_(std::move(kv_lengths)) {}
  void run(ThreadSlice ts) override {
    int64_t Lk = -1;
    if (index_) {
      const int64_t v = std::clamp<int64_t>(index_[0], 0,
                                            static_cast<int64_t>(kv_lengths_.size()) - 1);
      Lk = kv_lengths_[static_cast<size_t>(v)];
    }
    for (FlashAttentionArgs a : args_) {
      if (Lk >= 0) a.Lk = Lk;
      fn_(a, ts);
    }
  }

 private:
  FlashAttentionFn fn_;
  std::vector<FlashAttentionArgs> args_;
  const int32_t* index_;
  std::vector<int64_t> kv_lengths_;
};

std::unique_ptr<Step> bind_attention(const BindContext& c) {
  const AttentionShape s = attention_shape(c.node, c.graph);
  const int64_t wq = c.graph.tensor(c.node.inputs[0]).shape[1];
  const int64_t wkv = c.graph.tensor(c.node.inputs[1]).shape[1];
  const float* q = static_cast<const float*>(c.in[0]);
  const float* kv = static_cast<const float*>(c.in[1]);
  float* o = static_cast<float*>(c.out[0]);
  std::vector<FlashAttentionArgs> per_batch;
  for (int64_t b = 0; b < s.batch; ++b) {
    FlashAttentionArgs a;
    a.Lq = s.Lq;
    a.Lk = s.Lk;
    a.heads = s.heads;
    a.kv_heads = s.kv_heads;
    a.head_dim = s.dh;
    a.causal = s.causal;
    a.Q = q + b * s.Lq * wq + s.q_col;
    a.ldq = wq;
    a.K = kv + b * s.Lk * wkv + s.k_col;
    a.V = kv + b * s.Lk * wkv + s.v_col;
    a.ldk = a.ldv = wkv;
    a.scale = attention_scale(s.dh);
    a.O = o + b * s.Lq * s.heads * s.dh;
    a.ldo = s.heads * s.dh;
    a.scratch = static_cast<float*>(c.scratch);
    per_batch.push_back(a);
  }
  const int32_t* index = c.in.size() == 3 ? static_cast<const int32_t*>(c.in[2]) : nullptr;
  return std::make_unique<AttentionStep>(c.kernels.flash_attention, std::move(per_batch), index,
                                         s.kv_lengths);
}

// swiglu ----------------------------------------------------------------------------------------

void infer_swiglu(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(gate_up)");
  const Tensor& x = input_of(n, g, 0, DType::f32, -1, "gate_up");
  if (x.shape.back() % 2) fail_node(n, "gate_up '" + x.name + "' has an odd row width");
  std::vector<int64_t> shape = x.shape;
  shape.back() /= 2;
  set_output(g, n, 0, DType::f32, shape);
}

Cost cost_swiglu(const Node& n, const Graph& g) {
  return {22.0 * static_cast<double>(g.tensor(n.outputs[0]).numel()), node_bytes(n, g)};
}

std::unique_ptr<Step> bind_swiglu(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  SwigluArgs a;
  a.rows = rows_of(x);
  a.n = x.shape.back() / 2;
  a.gate = static_cast<const float*>(c.in[0]);
  a.up = a.gate + a.n;
  a.ldg = a.ldu = 2 * a.n;
  a.y = static_cast<float*>(c.out[0]);
  a.ldy = a.n;
  return kernel_step(c.kernels.swiglu, a);
}

// patch_embed -----------------------------------------------------------------------------------

PatchEmbedF32Args patch_args(const Node& n, const Graph& g) {
  const Tensor& w = g.tensor(n.inputs[0]);
  const Tensor& img = g.tensor(n.inputs[3]);
  PatchEmbedF32Args a;
  a.H = img.shape.size() >= 3 ? img.shape[img.shape.size() - 3] : 0;
  a.W = img.shape.size() >= 3 ? img.shape[img.shape.size() - 2] : 0;
  a.C = 3;
  a.patch = w.shape.size() == 4 ? w.shape[2] : 0;
  a.D = w.shape.empty() ? 0 : w.shape[0];
  return a;
}

void infer_patch_embed(const Node& n, Graph& g) {
  if (n.inputs.size() < 4) fail_node(n, "expects inputs (weight, class, position, image...)");
  const Tensor& w = g.tensor(n.inputs[0]);
  if (w.dtype != DType::f32 || w.layout != "conv2d_f32" || w.shape.size() != 4 ||
      w.shape[1] != 3 || w.shape[2] != w.shape[3] || w.shape[2] <= 0)
    fail_node(n, "weight '" + w.name + "' must be f32 [d, 3, P, P] in layout conv2d_f32, got " +
                     dtype_name(w.dtype) + " " + shape_str(w.shape) + " " + w.layout);
  const Tensor& img0 = input_of(n, g, 3, DType::f32, -1, "image");
  PatchEmbedF32Args a = patch_args(n, g);
  const uint64_t need = static_cast<uint64_t>(patch_embed_f32_packed_size(3, a.patch, a.D)) * 4;
  if (w.nbytes != need)
    fail_node(n, "weight '" + w.name + "' holds " + std::to_string(w.nbytes) + " bytes, " +
                     shape_str(w.shape) + " packed needs " + std::to_string(need));
  for (size_t i = 3; i < n.inputs.size(); ++i) {
    const Tensor& img = input_of(n, g, i, DType::f32, -1, "image");
    if (img.shape != img0.shape || img.shape.size() < 3 || img.shape.back() != 3 ||
        img.numel() != a.H * a.W * 3)
      fail_node(n, "image '" + img.name + "' " + shape_str(img.shape) +
                       " must be one HWC RGB image like '" + img0.name + "' " +
                       shape_str(img0.shape));
  }
  const int64_t T = patch_embed_f32_patches(a);
  if (T <= 0) fail_node(n, "images smaller than one patch");
  expect_shape(n, input_of(n, g, 1, DType::f32, 1, "class embedding"), {a.D}, "class embedding");
  expect_shape(n, input_of(n, g, 2, DType::f32, 2, "position embedding"), {1 + T, a.D},
               "position embedding");
  set_output(g, n, 0, DType::f32,
             {static_cast<int64_t>(n.inputs.size() - 3), 1 + T, a.D});
}

Cost cost_patch_embed(const Node& n, const Graph& g) {
  const PatchEmbedF32Args a = patch_args(n, g);
  const double views = static_cast<double>(n.inputs.size() - 3);
  return {views * 2.0 * static_cast<double>(patch_embed_f32_patches(a) * a.patch * a.patch * 3 * a.D),
          node_bytes(n, g)};
}

uint64_t scratch_patch_embed(const Node& n, const Graph& g, int threads) {
  return patch_embed_f32_scratch_bytes(patch_args(n, g), threads);
}

class PatchEmbedStep : public Step {
 public:
  PatchEmbedStep(PatchEmbedF32Fn fn, std::vector<PatchEmbedF32Args> views)
      : fn_(fn), views_(std::move(views)) {}
  void run(ThreadSlice ts) override {
    for (const PatchEmbedF32Args& a : views_) fn_(a, ts);
  }

 private:
  PatchEmbedF32Fn fn_;
  std::vector<PatchEmbedF32Args> views_;
};

std::unique_ptr<Step> bind_patch_embed(const BindContext& c) {
  const PatchEmbedF32Args base = patch_args(c.node, c.graph);
  const int64_t rows = 1 + patch_embed_f32_patches(base);
  std::vector<PatchEmbedF32Args> views;
  for (size_t i = 3; i < c.in.size(); ++i) {
    PatchEmbedF32Args a = base;
    a.image = static_cast<const float*>(c.in[i]);
    a.W_packed = static_cast<const float*>(c.in[0]);
    a.class_embedding = static_cast<const float*>(c.in[1]);
    a.position_embedding = static_cast<const float*>(c.in[2]);
    a.out = static_cast<float*>(c.out[0]) + static_cast<int64_t>(i - 3) * rows * a.D;
    a.scratch = static_cast<float*>(c.scratch);
    views.push_back(a);
  }
  return std::make_unique<PatchEmbedStep>(c.kernels.patch_embed_f32, std::move(views));
}

// transpose_rows --------------------------------------------------------------------------------

struct RowBlock {
  int64_t begin = 0, rows = 0;
};

RowBlock row_block(const Node& n, const Tensor& x) {
  RowBlock b{n.attr_i("row_begin", 0), 0};
  b.rows = n.attr_i("rows", x.shape[1] - b.begin);
  if (b.begin < 0 || b.rows <= 0 || b.begin + b.rows > x.shape[1])
    fail_node(n, "rows [" + std::to_string(b.begin) + ", " + std::to_string(b.begin + b.rows) +
                     ") are outside the " + std::to_string(x.shape[1]) + " rows of '" + x.name +
                     "'");
  return b;
}

void infer_transpose(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(x)");
  const Tensor& x = input_of(n, g, 0, DType::f32, 3, "x");
  const RowBlock b = row_block(n, x);
  set_output(g, n, 0, DType::f32, {x.shape[0], x.shape[2], b.rows});
}

Cost cost_transpose(const Node& n, const Graph& g) {
  return {0, 2.0 * static_cast<double>(g.tensor(n.outputs[0]).nbytes)};
}

std::unique_ptr<Step> bind_transpose(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  const RowBlock b = row_block(c.node, x);
  TransposeRowsArgs a;
  a.batch = x.shape[0];
  a.rows = b.rows;
  a.cols = x.shape[2];
  a.x = static_cast<const float*>(c.in[0]) + b.begin * x.shape[2];
  a.ldx = x.shape[2];
  a.bsx = x.shape[1] * x.shape[2];
  a.y = static_cast<float*>(c.out[0]);
  return kernel_step(c.kernels.transpose_rows, a);
}

// gather_rows -----------------------------------------------------------------------------------

struct GatherShape {
  int64_t sources = 0, variants = 0, rows = 0, width = 0;  // width: elements of a row
  bool indexed = false;
};

GatherShape gather_shape(const Node& n, const Graph& g) {
  GatherShape s;
  s.sources = positive_attr(n, "sources");
  if (n.inputs.size() != static_cast<size_t>(s.sources) + 1 &&
      n.inputs.size() != static_cast<size_t>(s.sources) + 2)
    fail_node(n, "expects inputs (" + std::to_string(s.sources) + " sources, layout[, index])");
  s.indexed = n.inputs.size() == static_cast<size_t>(s.sources) + 2;
  const Tensor& first = g.tensor(n.inputs[0]);
  if (first.shape.empty()) fail_node(n, "source '" + first.name + "' is a scalar");
  s.width = first.shape.back();
  for (int64_t i = 0; i < s.sources; ++i) {
    const Tensor& t = g.tensor(n.inputs[static_cast<size_t>(i)]);
    if (t.dtype != first.dtype || t.layout != first.layout || t.shape.empty() ||
        t.shape.back() != s.width)
      fail_node(n, "source '" + t.name + "' " + dtype_name(t.dtype) + " " + shape_str(t.shape) +
                       " " + t.layout + " does not match '" + first.name + "' " +
                       dtype_name(first.dtype) + " " + shape_str(first.shape) + " " +
                       first.layout);
  }
  const Tensor& layout = g.tensor(n.inputs[static_cast<size_t>(s.sources)]);
  if (layout.dtype != DType::i32 || layout.shape.size() != 3 || layout.shape[2] != 2 ||
      !layout.data)
    fail_node(n, "layout '" + layout.name +
                     "' must be a compile-time constant i32 [variants, rows, 2], got " +
                     dtype_name(layout.dtype) + " " + shape_str(layout.shape));
  s.variants = layout.shape[0];
  s.rows = layout.shape[1];
  const int32_t* e = static_cast<const int32_t*>(layout.data);
  for (int64_t k = 0; k < s.variants * s.rows; ++k) {
    const int32_t src = e[2 * k], row = e[2 * k + 1];
    if (src == -1) continue;
    if (src < 0 || src >= s.sources ||
        row < 0 || row >= rows_of(g.tensor(n.inputs[static_cast<size_t>(src)])))
      fail_node(n, "layout entry " + std::to_string(k) + " names row " + std::to_string(row) +
                       " of source " + std::to_string(src) + ", which does not exist");
  }
  if (s.indexed) {
    const Tensor& idx = g.tensor(n.inputs.back());
    if (idx.dtype != DType::i32 || idx.numel() != 1)
      fail_node(n, "index '" + idx.name + "' must be one i32");
  } else if (s.variants != 1) {
    fail_node(n, std::to_string(s.variants) + " layout variants need an index input");
  }
  return s;
}

void infer_gather(const Node& n, Graph& g) {
  const GatherShape s = gather_shape(n, g);
  const Tensor& first = g.tensor(n.inputs[0]);
  std::vector<int64_t> shape = {s.rows, s.width};
  if (n.attrs.count("shape")) {
    const std::vector<int64_t>& v = n.attr_ints("shape");
    if (numel_of(v) != s.rows * s.width)
      fail_node(n, "the result " + shape_str(shape) + " cannot be viewed as " + shape_str(v));
    shape = v;
  }
  const DType dtype = first.dtype;
  const std::string layout = first.layout;
  set_output(g, n, 0, dtype, shape);
  g.tensor(n.outputs[0]).layout = layout;
}

Cost cost_gather(const Node& n, const Graph& g) {
  return {0, 2.0 * static_cast<double>(g.tensor(n.outputs[0]).nbytes)};
}

class GatherStep : public Step {
 public:
  GatherStep(GatherRowsFn fn, int64_t rows, int64_t row_bytes,
             std::vector<std::vector<const void*>> tables, const int32_t* index, void* y)
      : fn_(fn), rows_(rows), row_bytes_(row_bytes), tables_(std::move(tables)), index_(index),
        y_(y) {}
  void run(ThreadSlice ts) override {
    size_t v = 0;
    if (index_)
      v = static_cast<size_t>(
          std::clamp<int64_t>(index_[0], 0, static_cast<int64_t>(tables_.size()) - 1));
    GatherRowsArgs a;
    a.rows = rows_;
    a.row_bytes = row_bytes_;
    a.src = tables_[v].data();
    a.y = y_;
    fn_(a, ts);
  }

 private:
  GatherRowsFn fn_;
  int64_t rows_, row_bytes_;
  std::vector<std::vector<const void*>> tables_;
  const int32_t* index_;
  void* y_;
};

std::unique_ptr<Step> bind_gather(const BindContext& c) {
  const GatherShape s = gather_shape(c.node, c.graph);
  const Tensor& first = c.graph.tensor(c.node.inputs[0]);
  const int64_t row_bytes = s.width * static_cast<int64_t>(dtype_size(first.dtype));
  const int32_t* e = static_cast<const int32_t*>(c.graph.tensor(c.node.inputs[static_cast<size_t>(s.sources)]).data);
  std::vector<std::vector<const void*>> tables(static_cast<size_t>(s.variants));
  for (int64_t v = 0; v < s.variants; ++v) {
    for (int64_t r = 0; r < s.rows; ++r) {
      const int32_t* entry = e + 2 * (v * s.rows + r);
      tables[static_cast<size_t>(v)].push_back(
          entry[0] < 0 ? nullptr
                       : static_cast<const char*>(c.in[static_cast<size_t>(entry[0])]) +
                             entry[1] * row_bytes);
    }
  }
  const int32_t* index = s.indexed ? static_cast<const int32_t*>(c.in.back()) : nullptr;
  return std::make_unique<GatherStep>(c.kernels.gather_rows, s.rows, row_bytes, std::move(tables),
                                      index, c.out[0]);
}

// navigation_command ----------------------------------------------------------------------------

void infer_command(const Node& n, Graph& g) {
  expect_inputs(n, 1, 1, "(ego_status)");
  const Tensor& ego = input_of(n, g, 0, DType::f32, -1, "ego_status");
  if (ego.numel() < 4) fail_node(n, "ego_status '" + ego.name + "' has fewer than 4 values");
  set_output(g, n, 0, DType::i32, {1});
}

Cost cost_command(const Node& n, const Graph& g) { return {4, node_bytes(n, g)}; }

std::unique_ptr<Step> bind_command(const BindContext& c) {
  return kernel_step(c.kernels.navigation_command,
                     NavigationCommandArgs{static_cast<const float*>(c.in[0]),
                                           static_cast<int32_t*>(c.out[0])});
}

// bev_sample_points -----------------------------------------------------------------------------

void infer_points(const Node& n, Graph& g) {
  expect_inputs(n, 2, 2, "(bev, points)");
  const Tensor& bev = input_of(n, g, 0, DType::f32, 3, "bev");
  const Tensor& p = input_of(n, g, 1, DType::f32, 2, "points");
  if (p.shape[1] < 2)
    fail_node(n, "points '" + p.name + "' " + shape_str(p.shape) + " need x, y columns");
  if (!(n.attr_f("half_extent_m") > 0)) fail_node(n, "half_extent_m must be positive");
  if (bev.shape[0] >= (1 << 30) || bev.shape[1] >= (1 << 30) || bev.shape[2] >= (1 << 30))
    fail_node(n, "bev '" + bev.name + "' is too large");
  set_output(g, n, 0, DType::f32, {p.shape[0], bev.shape[2]});
}

Cost cost_points(const Node& n, const Graph& g) {
  const Tensor& out = g.tensor(n.outputs[0]);
  return {8.0 * static_cast<double>(out.numel()), 5.0 * static_cast<double>(out.nbytes)};
}

uint64_t scratch_points(const Node& n, const Graph& g, int threads) {
  return static_cast<uint64_t>(g.tensor(n.inputs[1]).shape[0]) * 2 * sizeof(float) *
         static_cast<uint64_t>(threads);
}

// Each thread copies the (x, y) columns into its own share of the scratch and samples its share
// of the points from there.
class PointsStep : public Step {
 public:
  PointsStep(BevSampleFn fn, const BevSampleArgs& a, const float* points, int64_t ld,
             float* scratch)
      : fn_(fn), a_(a), points_(points), ld_(ld), scratch_(scratch) {}
  void run(ThreadSlice ts) override {
    float* xy = scratch_ + ts.ith * 2 * a_.points;
    for (int64_t p = 0; p < a_.points; ++p) {
      xy[2 * p] = points_[p * ld_];
      xy[2 * p + 1] = points_[p * ld_ + 1];
    }
    BevSampleArgs a = a_;
    a.xy = xy;
    fn_(a, ts);
  }

 private:
  BevSampleFn fn_;
  BevSampleArgs a_;
  const float* points_;
  int64_t ld_;
  float* scratch_;
};

std::unique_ptr<Step> bind_points(const BindContext& c) {
  const Tensor& bev = c.graph.tensor(c.node.inputs[0]);
  const Tensor& p = c.graph.tensor(c.node.inputs[1]);
  BevSampleArgs a;
  a.bev = static_cast<const float*>(c.in[0]);
  a.height = static_cast<int32_t>(bev.shape[0]);
  a.width = static_cast<int32_t>(bev.shape[1]);
  a.channels = static_cast<int32_t>(bev.shape[2]);
  a.half_extent_m = static_cast<float>(c.node.attr_f("half_extent_m"));
  a.points = p.shape[0];
  a.out = static_cast<float*>(c.out[0]);
  a.ldo = bev.shape[2];
  return std::make_unique<PointsStep>(c.kernels.bev_sample, a, static_cast<const float*>(c.in[1]),
                                      p.shape[1], static_cast<float*>(c.scratch));
}

// arbiter ---------------------------------------------------------------------------------------

void infer_arbiter(const Node& n, Graph& g) {
  expect_inputs(n, 4, 5, "(e2e_trajectory, e2e_score, vla_trajectory, vla_score[, vla_available])");
  const Tensor& e = input_of(n, g, 0, DType::f32, -1, "e2e_trajectory");
  if (e.numel() % 3 || e.shape.back() != 3)
    fail_node(n, "e2e_trajectory '" + e.name + "' must be [poses, 3], got " + shape_str(e.shape));
  const int64_t poses = e.numel() / 3;
  const Tensor& v = input_of(n, g, 2, DType::f32, -1, "vla_trajectory");
  if (v.numel() != e.numel())
    fail_node(n, "vla_trajectory '" + v.name + "' " + shape_str(v.shape) + " must have the " +
                     std::to_string(poses) + " poses of '" + e.name + "'");
  for (size_t i : {size_t{1}, size_t{3}}) {
    const Tensor& s = input_of(n, g, i, DType::f32, -1, "score");
    if (s.numel() != 1) fail_node(n, "score '" + s.name + "' must be one value");
  }
  if (n.inputs.size() == 5) {
    const Tensor& a = g.tensor(n.inputs[4]);
    if (a.dtype != DType::i32 || a.numel() != 1)
      fail_node(n, "vla_available '" + a.name + "' must be one i32");
  }
  if (n.outputs.size() != 3) fail_node(n, "has 3 outputs (decision, trajectory, score)");
  set_output(g, n, 0, DType::i32, {2});
  set_output(g, n, 1, DType::f32, {poses, 3});
  set_output(g, n, 2, DType::f32, {1});
}

Cost cost_arbiter(const Node& n, const Graph& g) { return {1, node_bytes(n, g)}; }

std::unique_ptr<Step> bind_arbiter(const BindContext& c) {
  ArbiterArgs a;
  a.poses = c.graph.tensor(c.node.inputs[0]).numel() / 3;
  a.e2e_trajectory = static_cast<const float*>(c.in[0]);
  a.e2e_score = static_cast<const float*>(c.in[1]);
  a.vla_trajectory = static_cast<const float*>(c.in[2]);
  a.vla_score = static_cast<const float*>(c.in[3]);
  a.vla_available = c.in.size() == 5 ? static_cast<const int32_t*>(c.in[4]) : nullptr;
  a.decision = static_cast<int32_t*>(c.out[0]);
  a.trajectory = static_cast<float*>(c.out[1]);
  a.score = static_cast<float*>(c.out[2]);
  return kernel_step(c.kernels.arbiter, a);
}

OpDef with_scratch(OpDef d, uint64_t (*scratch)(const Node&, const Graph&, int)) {
  d.scratch_bytes = scratch;
  return d;
}

}  // namespace

void register_llm_ops(std::vector<OpDef>& ops) {
  ops.push_back(
      make_op("quantize_q8", infer_quantize, cost_quantize, {"quantize_q8_rows"}, bind_quantize));
  ops.push_back(
      make_op("qlinear_q8_0", infer_qlinear, cost_qlinear, {"qgemm_q8_0"}, bind_qlinear));
  ops.push_back(
      make_op("qlinear_q4_0", infer_qlinear, cost_qlinear, {"qgemm_q4_0"}, bind_qlinear));
  ops.push_back(make_op("rms_norm", infer_rms_norm, cost_rms_norm, {"rms_norm"}, bind_rms_norm, 0));
  ops.push_back(make_op("rope", infer_rope, cost_rope, {"rope"}, bind_rope, 0));
  ops.push_back(with_scratch(make_op("flash_attention", infer_attention, cost_attention,
                                     {"flash_attention"}, bind_attention),
                             scratch_attention));
  ops.push_back(make_op("swiglu", infer_swiglu, cost_swiglu, {"swiglu"}, bind_swiglu));
  ops.push_back(with_scratch(make_op("patch_embed", infer_patch_embed, cost_patch_embed,
                                     {"patch_embed_f32"}, bind_patch_embed),
                             scratch_patch_embed));
  ops.push_back(make_op("transpose_rows", infer_transpose, cost_transpose, {"transpose_rows"},
                        bind_transpose));
  ops.push_back(make_op("gather_rows", infer_gather, cost_gather, {"gather_rows"}, bind_gather));
  ops.push_back(make_op("navigation_command", infer_command, cost_command,
                        {"navigation_command"}, bind_command));
  ops.push_back(with_scratch(make_op("bev_sample_points", infer_points, cost_points,
                                     {"bev_sample"}, bind_points),
                             scratch_points));
  ops.push_back(make_op("arbiter", infer_arbiter, cost_arbiter, {"arbiter"}, bind_arbiter));
}

}  // namespace dvr
