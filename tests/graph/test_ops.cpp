// Graph ops: shape inference rejects inconsistent inputs with a message naming the node; ops that
// may run in place do (when their input dies) and give the out-of-place result; multi-output and
// reshaping ops bind and run.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "graph/ops.h"
#include "graph/plan.h"
#include "kernels/bev_sample/bev_sample.h"
#include "kernels/conv/conv2d_f32.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "kernels/elementwise/elementwise.h"
#include "kernels/norm/norm.h"
#include "kernels/registry.h"

namespace dvr {
namespace {

std::vector<unsigned char> float_bytes(const std::vector<float>& v) {
  std::vector<unsigned char> b(v.size() * 4);
  std::memcpy(b.data(), v.data(), b.size());
  return b;
}

std::vector<float> random_values(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, 1.0f);
  std::vector<float> v(n);
  for (float& x : v) x = g(rng);
  return v;
}

int constant(Graph& g, const std::string& name, std::vector<int64_t> shape, uint32_t seed,
             const std::string& layout = "row_major", int64_t floats = -1) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  if (floats >= 0) n = floats;
  return g.add_constant(name, DType::f32, std::move(shape),
                        float_bytes(random_values(static_cast<size_t>(n), seed)), layout);
}

// Expects compiling `g` to fail with a message naming node `node` and containing `what`.
void expect_rejected(Graph g, const std::string& node, const std::string& what) {
  PlanOptions o;
  try {
    Plan::compile(std::move(g), o);
    FAIL() << "expected node '" << node << "' to be rejected";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("'" + node + "'"), std::string::npos) << msg;
    EXPECT_NE(msg.find(what), std::string::npos) << msg;
  }
}

TEST(OpShapes, Conv2dWeightMustMatchTheInputChannels) {
  Graph g;
  const int x = g.add_input("x", DType::f32, {1, 8, 8, 4});
  const int w =
      constant(g, "w", {16, 3, 3, 3}, 1, "conv2d_f32", conv2d_f32_packed_size(3, 16, 3, 3, 1));
  g.mark_output(
      g.add_node("conv2d", "stem", {x, w},
                 {{"kernel", attr_int(3)}, {"stride", attr_int(1)}, {"pad", attr_int(1)}}),
      "y");
  expect_rejected(std::move(g), "stem", "weight 'w'");
}

TEST(OpShapes, AddNeedsEqualShapes) {
  Graph g;
  const int a = g.add_input("a", DType::f32, {4, 8});
  const int b = g.add_input("b", DType::f32, {8, 4});
  g.mark_output(g.add_node("add", "residual", {a, b}), "y");
  expect_rejected(std::move(g), "residual", "shapes differ");
}

TEST(OpShapes, LayerNormParametersMatchTheRowWidth) {
  Graph g;
  const int x = g.add_input("x", DType::f32, {4, 8});
  g.mark_output(g.add_node("layer_norm", "norm1",
                           {x, constant(g, "gamma", {7}, 1), constant(g, "beta", {8}, 2)}),
                "y");
  expect_rejected(std::move(g), "norm1", "gamma");
}

TEST(OpShapes, SoftmaxGroupMustDivideTheTensor) {
  Graph g;
  const int x = g.add_input("x", DType::f32, {4, 10});
  g.mark_output(g.add_node("softmax", "weights", {x}, {{"group", attr_int(3)}}), "y");
  expect_rejected(std::move(g), "weights", "does not divide");
}

TEST(OpShapes, MsdaValueMustHoldTheLevelsPixels) {
  Graph g;
  const int v = g.add_input("v", DType::f32, {15, 32});
  const int loc = g.add_input("loc", DType::f32, {6, 2 * 2 * 2});
  const int w = g.add_input("w", DType::f32, {6, 2 * 2});
  g.mark_output(
      g.add_node("msda", "deform", {v, loc, w},
                 {{"heads", attr_int(2)}, {"points", attr_int(2)}, {"levels", attr_ints({4, 4})}}),
      "y");
  expect_rejected(std::move(g), "deform", "pixel rows");
}

TEST(OpShapes, MsdaHeadDimensionMustBeSupported) {
  Graph g;
  const int v = g.add_input("v", DType::f32, {16, 12});
  const int loc = g.add_input("loc", DType::f32, {6, 2 * 2 * 2});
  const int w = g.add_input("w", DType::f32, {6, 2 * 2});
  g.mark_output(
      g.add_node("msda", "deform", {v, loc, w},
                 {{"heads", attr_int(2)}, {"points", attr_int(2)}, {"levels", attr_ints({4, 4})}}),
      "y");
  expect_rejected(std::move(g), "deform", "head dimension");
}

TEST(OpShapes, SamplingLocationsWidthFollowsHeadsLevelsPoints) {
  Graph g;
  const int off = g.add_input("off", DType::f32, {5, 12});
  g.mark_output(
      g.add_node(
          "sampling_locations", "offsets", {off},
          {{"heads", attr_int(2)}, {"points", attr_int(2)}, {"levels", attr_ints({4, 4, 2, 2})}}),
      "y");
  expect_rejected(std::move(g), "offsets", "must have shape [5x16]");
}

TEST(OpShapes, ConcatLeadingDimensionsMustAgree) {
  Graph g;
  const int a = g.add_input("a", DType::f32, {1, 4, 4, 8});
  const int b = g.add_input("b", DType::f32, {1, 4, 5, 8});
  g.mark_output(g.add_node("concat", "cat", {a, b}, {{"outer_dims", attr_int(3)}}), "y");
  expect_rejected(std::move(g), "cat", "leading dimensions");
}

TEST(OpShapes, MhaKeysMustMatchTheQueryWidth) {
  Graph g;
  const int q = g.add_input("q", DType::f32, {6, 32});
  const int k = g.add_input("k", DType::f32, {4, 16});
  g.mark_output(g.add_node("mha", "attend", {q, k, k}, {{"heads", attr_int(2)}}), "y");
  expect_rejected(std::move(g), "attend", "[Lq, d], [Lk, d], [Lk, d]");
}

TEST(OpShapes, BevSampleTableMustStayInsideTheMap) {
  Graph g;
  const int bev = g.add_input("bev", DType::f32, {4, 4, 8});
  BevSampleTableEntry e{{0, 1, 4, 16}, {0.25f, 0.25f, 0.25f, 0.25f}};
  std::vector<unsigned char> bytes(sizeof e);
  std::memcpy(bytes.data(), &e, sizeof e);
  const int table = g.add_constant("taps", DType::u8, {1, static_cast<int64_t>(sizeof e)}, bytes);
  g.mark_output(g.add_node("bev_sample", "sample", {bev, table}), "y");
  expect_rejected(std::move(g), "sample", "outside");
}

TEST(OpShapes, ResizeNormalizeTakesRgbImages) {
  Graph g;
  const int img = g.add_input("image", DType::u8, {10, 20, 4});
  g.mark_output(g.add_node("resize_normalize", "preprocess", {img, constant(g, "ms", {2, 3}, 1)},
                           {{"out_h", attr_int(4)}, {"out_w", attr_int(8)}}),
                "y");
  expect_rejected(std::move(g), "preprocess", "[h, w, 3]");
}

TEST(OpShapes, ChannelGateTakesOneGatePerChannel) {
  Graph g;
  const int x = g.add_input("x", DType::f32, {1, 4, 4, 8});
  const int gate = g.add_input("gate", DType::f32, {1, 1, 1, 4});
  g.mark_output(g.add_node("channel_gate", "ese", {x, gate}), "y");
  expect_rejected(std::move(g), "ese", "gate 'gate'");
}

TEST(OpShapes, ReshapeKeepsTheElementCount) {
  Graph g;
  const int x = g.add_input("x", DType::f32, {4, 6});
  g.mark_output(g.add_node("reshape", "view", {x}, {{"shape", attr_ints({5, 5})}}), "y");
  expect_rejected(std::move(g), "view", "cannot view");
}

TEST(OpShapes, WaypointPoolNeedsOneSampleRowPerWeight) {
  Graph g;
  const int a = g.add_input("a", DType::f32, {4, 8});
  const int s = g.add_input("s", DType::f32, {31, 16});
  g.mark_output(g.add_node("waypoint_pool", "pool", {a, s}), "y");
  expect_rejected(std::move(g), "pool", "32 rows");
}

TEST(OpShapes, ChooseCandidateNeedsOneKeepFlagPerCandidate) {
  Graph g;
  const int rank = g.add_input("rank", DType::f32, {6});
  const int keep = g.add_input("keep", DType::u8, {5});
  const int traj = g.add_input("traj", DType::f32, {6, 8, 3});
  const int scores = g.add_input("scores", DType::f32, {6, 8});
  const int informative = g.add_input("informative", DType::u8, {6});
  g.add_node("choose_candidate", "choice", {rank, keep, traj, scores, informative},
             {{"topk", attr_int(2)}}, 7);
  expect_rejected(std::move(g), "choice", "keep 'keep'");
}

TEST(OpShapes, ProjectionFilterCameraMustBeAConstant) {
  Graph g;
  const int traj = g.add_input("traj", DType::f32, {6, 8, 3});
  const int mask = g.add_input("mask", DType::f32, {4, 8});
  const int cam = g.add_input("camera", DType::f32, {23});
  g.mark_output(
      g.add_node("projection_filter", "filter", {traj, mask, cam}, {{"ground_z", attr_float(0.0)}},
                 2),
      "keep");
  expect_rejected(std::move(g), "filter", "compile-time constant");
}

// Binds a compiled plan to an arena and runs it on `threads` slices, one node after the other.
class PlanRunner {
 public:
  PlanRunner(Plan plan, int threads) : plan_(std::move(plan)), threads_(threads) {
    const uint64_t bytes = (plan_.arena_bytes() + 63) / 64 * 64 + 64;
    arena_.reset(static_cast<char*>(std::aligned_alloc(64, bytes)));
    std::memset(arena_.get(), 0, bytes);
    const KernelTable& kt = kernel_table(plan_.options().level, plan_.options().profile);
    const Graph& g = plan_.graph();
    for (size_t i = 0; i < g.nodes().size(); ++i) {
      const Node& n = g.nodes()[i];
      BindContext c{n, g, kt, {}, {}, nullptr, 0, threads};
      for (int t : n.inputs) c.in.push_back(pointer(t));
      for (int t : n.outputs) c.out.push_back(pointer(t));
      if (plan_.nodes()[i].scratch_offset >= 0) {
        c.scratch = arena_.get() + plan_.nodes()[i].scratch_offset;
        c.scratch_bytes = plan_.nodes()[i].scratch_bytes;
      }
      steps_.push_back(op_def(n.op).bind(c));
    }
  }
  void* pointer(int t) const {
    const PlannedTensor& pt = plan_.tensors()[static_cast<size_t>(t)];
    return pt.offset >= 0 ? arena_.get() + pt.offset
                          : const_cast<void*>(plan_.graph().tensor(t).data);
  }
  float* tensor(const std::string& name) const {
    return static_cast<float*>(pointer(plan_.graph().find_tensor(name)));
  }
  void run() {
    for (auto& s : steps_)
      for (int ith = 0; ith < threads_; ++ith) s->run({ith, threads_});
  }
  const Plan& plan() const { return plan_; }

 private:
  struct Free {
    void operator()(char* p) const { std::free(p); }
  };
  Plan plan_;
  int threads_;
  std::unique_ptr<char, Free> arena_;
  std::vector<std::unique_ptr<Step>> steps_;
};

TEST(OpInPlace, ElementwiseChainReusesOneBufferAndGivesTheOutOfPlaceResult) {
  const int64_t rows = 5, n = 24;
  const std::vector<float> a = random_values(static_cast<size_t>(rows * n), 1);
  const std::vector<float> b = random_values(static_cast<size_t>(rows * n), 2);
  const std::vector<float> gamma = random_values(static_cast<size_t>(n), 3),
                           beta = random_values(static_cast<size_t>(n), 4);
  const std::vector<float> e = random_values(static_cast<size_t>(n), 5);
  Graph g;
  const int ia = g.add_input("a", DType::f32, {rows, n});
  const int ib = g.add_input("b", DType::f32, {rows, n});
  const int sum = g.add_node("add", "sum", {ia, ib});
  const int embedded =
      g.add_node("add_rows", "embed", {sum, g.add_constant("e", DType::f32, {n}, float_bytes(e))},
                 {{"act", attr_str("relu")}});
  const int normed =
      g.add_node("layer_norm", "norm",
                 {embedded, g.add_constant("gamma", DType::f32, {n}, float_bytes(gamma)),
                  g.add_constant("beta", DType::f32, {n}, float_bytes(beta))});
  const int soft = g.add_node("softmax", "softmax", {normed}, {{"group", attr_int(6)}});
  const int act = g.add_node("activation", "tanh", {soft}, {{"act", attr_str("tanh")}});
  g.mark_output(g.add_node("reshape", "view", {act}, {{"shape", attr_ints({rows * n})}}), "y");
  PlanOptions o;
  PlanRunner r(Plan::compile(std::move(g), o), 3);
  // Every node after the first writes into the buffer of its input.
  const Plan& p = r.plan();
  const int64_t off = p.tensors()[static_cast<size_t>(sum)].offset;
  for (const char* t : {"embed", "norm", "softmax", "tanh", "y"})
    EXPECT_EQ(p.tensors()[static_cast<size_t>(p.graph().find_tensor(t))].offset, off) << t;
  std::memcpy(r.tensor("a"), a.data(), a.size() * 4);
  std::memcpy(r.tensor("b"), b.data(), b.size() * 4);
  r.run();
  // The same chain, out of place, on the scalar references.
  std::vector<float> t1(a.size()), t2(a.size()), t3(a.size()), t4(a.size()), t5(a.size());
  for (size_t i = 0; i < a.size(); ++i) t1[i] = a[i] + b[i];
  for (int64_t i = 0; i < rows * n; ++i) {
    const float v = t1[static_cast<size_t>(i)] + e[static_cast<size_t>(i % n)];
    t2[static_cast<size_t>(i)] = v > 0 ? v : 0.0f;
  }
  layer_norm_scalar({rows, n, t2.data(), n, gamma.data(), beta.data(), 1e-5f, t3.data(), n},
                    {0, 1});
  softmax_scalar({rows * 4, 6, t3.data(), 6, 1.0f, t4.data(), 6}, {0, 1});
  activation_scalar({rows * n, t4.data(), t5.data(), Activation::tanh}, {0, 1});
  EXPECT_EQ(std::memcmp(r.tensor("y"), t5.data(), t5.size() * 4), 0);
}

TEST(OpInPlace, AnInputStillNeededLaterIsNotOverwritten) {
  Graph g;
  const int x = g.add_input("x", DType::f32, {4, 8});
  const int y = g.add_node("softmax", "first", {x});
  const int z = g.add_node("add", "twice", {y, y});
  const int w = g.add_node("activation", "act", {y}, {{"act", attr_str("sigmoid")}});
  g.mark_output(g.add_node("add", "sum", {z, w}), "out");
  PlanOptions o;
  PlanRunner r(Plan::compile(std::move(g), o), 2);
  const Plan& p = r.plan();
  // y is read again by "act", so "twice" may not take its buffer; "act" (its last reader) may.
  EXPECT_NE(p.tensors()[static_cast<size_t>(z)].offset, p.tensors()[static_cast<size_t>(y)].offset);
  const std::vector<float> xv = random_values(32, 9);
  std::memcpy(r.tensor("x"), xv.data(), 128);
  r.run();
  std::vector<float> sy(32), sw(32);
  softmax_scalar({4, 8, xv.data(), 8, 1.0f, sy.data(), 8}, {0, 1});
  activation_scalar({32, sy.data(), sw.data(), Activation::sigmoid}, {0, 1});
  for (int i = 0; i < 32; ++i) EXPECT_EQ(r.tensor("out")[i], (sy[i] + sy[i]) + sw[i]) << i;
}

TEST(OpOutputs, FusedBevPoolEqualsSamplingThenPooling) {
  const int64_t R = 6, C = 5, d = 24, V = 7, K = 8;
  std::vector<float> xy = random_values(static_cast<size_t>(V * K * 2), 3);
  for (float& v : xy) v *= 12.0f;
  std::vector<BevSampleTableEntry> table(static_cast<size_t>(V * K));
  bev_sample_table_build(static_cast<int32_t>(R), static_cast<int32_t>(C), 10.0f, V * K, xy.data(),
                         table.data());
  std::vector<unsigned char> bytes(table.size() * sizeof(BevSampleTableEntry));
  std::memcpy(bytes.data(), table.data(), bytes.size());
  Graph g;
  const int bev = g.add_input("bev", DType::f32, {R, C, d});
  const int a = g.add_input("a", DType::f32, {V, K});
  const int taps = g.add_constant(
      "taps", DType::u8, {V * K, static_cast<int64_t>(sizeof(BevSampleTableEntry))}, bytes);
  const int samples = g.add_node("bev_sample", "sample", {bev, taps});
  g.mark_output(g.add_node("waypoint_pool", "pool", {a, samples}), "separate");
  g.mark_output(g.add_node("bev_waypoint_pool", "fused", {a, bev, taps}), "fused");
  PlanOptions o;
  o.level = best_level(host_cpu_features());
  PlanRunner r(Plan::compile(std::move(g), o), 3);
  const std::vector<float> bv = random_values(static_cast<size_t>(R * C * d), 4),
                           av = random_values(static_cast<size_t>(V * K), 5);
  std::memcpy(r.tensor("bev"), bv.data(), bv.size() * 4);
  std::memcpy(r.tensor("a"), av.data(), av.size() * 4);
  r.run();
  EXPECT_EQ(std::memcmp(r.tensor("separate"), r.tensor("fused"), static_cast<size_t>(V * d) * 4),
            0);
}

TEST(OpOutputs, ConcatOfLevelsMatchesTheCameraMajorValueLayout) {
  Graph g;
  const int a0 = g.add_input("a0", DType::f32, {1, 2, 2, 3});  // camera 0, level 0
  const int a1 = g.add_input("a1", DType::f32, {1, 1, 1, 3});  // camera 0, level 1
  const int b0 = g.add_input("b0", DType::f32, {1, 2, 2, 3});
  const int b1 = g.add_input("b1", DType::f32, {1, 1, 1, 3});
  g.mark_output(g.add_node("concat", "values", {a0, a1, b0, b1},
                           {{"outer_dims", attr_int(0)}, {"shape", attr_ints({2, 5, 3})}}),
                "v");
  PlanOptions o;
  PlanRunner r(Plan::compile(std::move(g), o), 3);
  float next = 0;
  for (const char* name : {"a0", "a1", "b0", "b1"}) {
    const Tensor& t = r.plan().graph().tensor(r.plan().graph().find_tensor(name));
    for (int64_t i = 0; i < t.numel(); ++i) r.tensor(name)[i] = next++;
  }
  r.run();
  for (int i = 0; i < 30; ++i) EXPECT_EQ(r.tensor("v")[i], static_cast<float>(i));
  EXPECT_EQ(r.plan().graph().tensor(r.plan().graph().find_tensor("v")).shape,
            (std::vector<int64_t>{2, 5, 3}));
}

}  // namespace
}  // namespace dvr
