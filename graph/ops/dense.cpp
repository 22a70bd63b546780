// Dense layers on the fp32 GEMM.
//   linear: y[..., N] = act(x[..., K] · Wᵀ + b), W stored as gemm_f32_nr16 panels of a PyTorch
//   Linear weight of logical shape [N, K]; inputs (x, W[, b]); attribute act = "none" | "relu".
#include <memory>

#include "graph/ops/op_list.h"
#include "kernels/gemm/gemm_f32.h"

namespace dvr {

namespace {

int64_t rows_of(const Tensor& x) {
  int64_t m = 1;
  for (size_t i = 0; i + 1 < x.shape.size(); ++i) m *= x.shape[i];
  return m;
}

GemmAct parse_act(const Node& n) {
  const std::string act = n.attrs.count("act") ? n.attr_s("act") : "none";
  if (act == "none") return GemmAct::none;
  if (act == "relu") return GemmAct::relu;
  fail_node(n, "unknown activation '" + act + "'");
}

void infer_linear(const Node& n, Graph& g) {
  if (n.inputs.size() < 2 || n.inputs.size() > 3) fail_node(n, "expects inputs (x, weight[, bias])");
  const Tensor& x = g.tensor(n.inputs[0]);
  const Tensor& w = g.tensor(n.inputs[1]);
  if (x.dtype != DType::f32 || x.shape.empty()) fail_node(n, "x must be an f32 tensor of rank >= 1");
  if (w.shape.size() != 2 || w.layout != "gemm_f32_nr16" || w.dtype != DType::f32)
    fail_node(n, "weight '" + w.name + "' must be f32 [N, K] in layout gemm_f32_nr16, got " +
                     dtype_name(w.dtype) + " " + shape_str(w.shape) + " " + w.layout);
  const int64_t N = w.shape[0], K = w.shape[1];
  if (x.shape.back() != K)
    fail_node(n, "x " + shape_str(x.shape) + " does not match weight '" + w.name + "' " +
                     shape_str(w.shape) + " (K = " + std::to_string(K) + ")");
  const uint64_t packed = static_cast<uint64_t>(gemm_f32_packed_size(K, N)) * 4;
  if (w.nbytes != packed)
    fail_node(n, "weight '" + w.name + "' holds " + std::to_string(w.nbytes) + " bytes, packed " +
                     shape_str(w.shape) + " needs " + std::to_string(packed));
  if (n.inputs.size() == 3) {
    const Tensor& b = g.tensor(n.inputs[2]);
    if (b.dtype != DType::f32 || b.shape != std::vector<int64_t>{N})
      fail_node(n, "bias '" + b.name + "' must be f32 [" + std::to_string(N) + "], got " +
                       shape_str(b.shape));
  }
  parse_act(n);
  std::vector<int64_t> out = x.shape;
  out.back() = N;
  set_output(g, n, 0, DType::f32, out);
}

Cost cost_linear(const Node& n, const Graph& g) {
  const Tensor& x = g.tensor(n.inputs[0]);
  const Tensor& w = g.tensor(n.inputs[1]);
  const double M = static_cast<double>(rows_of(x));
  const double N = static_cast<double>(w.shape[0]), K = static_cast<double>(w.shape[1]);
  Cost c;
  c.flops = 2.0 * M * N * K;
  c.bytes = static_cast<double>(x.nbytes + w.nbytes + g.tensor(n.outputs[0]).nbytes) +
            (n.inputs.size() == 3 ? N * 4 : 0);
  return c;
}

uint64_t scratch_linear(const Node& n, const Graph& g, int threads) {
  const Tensor& w = g.tensor(n.inputs[1]);
  return gemm_f32_scratch_bytes(rows_of(g.tensor(n.inputs[0])), w.shape[0], w.shape[1], threads);
}

class LinearStep : public Step {
 public:
  LinearStep(GemmF32Fn fn, const GemmF32Args& args) : fn_(fn), args_(args) {}
  void run(ThreadSlice ts) override { fn_(args_, ts); }

 private:
  GemmF32Fn fn_;
  GemmF32Args args_;
};

std::unique_ptr<Step> bind_linear(const BindContext& c) {
  const Tensor& x = c.graph.tensor(c.node.inputs[0]);
  const Tensor& w = c.graph.tensor(c.node.inputs[1]);
  GemmF32Args a;
  a.M = rows_of(x);
  a.N = w.shape[0];
  a.K = w.shape[1];
  a.A = static_cast<const float*>(c.in[0]);
  a.lda = a.K;
  a.W_packed = static_cast<const float*>(c.in[1]);
  a.bias = c.in.size() == 3 ? static_cast<const float*>(c.in[2]) : nullptr;
  a.C = static_cast<float*>(c.out[0]);
  a.ldc = a.N;
  a.act = parse_act(c.node);
  a.scratch = static_cast<float*>(c.scratch);
  return std::make_unique<LinearStep>(c.kernels.gemm_f32, a);
}

}  // namespace

void register_dense_ops(std::vector<OpDef>& ops) {
  OpDef linear;
  linear.name = "linear";
  linear.infer = infer_linear;
  linear.cost = cost_linear;
  linear.kernels = {"gemm_f32"};
  linear.scratch_bytes = scratch_linear;
  linear.bind = bind_linear;
  ops.push_back(linear);
}

}  // namespace dvr
