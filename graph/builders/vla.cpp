// DiffVLA++ files with a VLA branch (weights/VLA.md): the CLIP tower per view, the driving vision
// adapter, the projector, the sequence, the LLaMA prefill, the waypoint head, the scoring of the
// VLA trajectory through the E2E planning head and the arbiter, composed with the E2E branch
// (builders/e2e.cpp) into one static graph as BuildOptions::branches asks.
//
// Choices written down here:
// - Views are batched: the CLIP blocks run on [V * (1 + T), d] rows, attention per view.
// - The adapter's token-axis Linears run on transposed features: transpose_rows turns [V, 1 + T, d]
//   into [V, d, T] (dropping the class token in the same copy), the Linears then act on rows as
//   everywhere else, and a second transpose turns [V, d, t] back into [V, t, d]. The copies move
//   2 V T d floats, nothing next to the adapter's and projector's GEMMs.
// - The sequence is assembled by one gather from three sources (the mapped token embeddings, the
//   projector's rows, the learned action queries), with a row table per navigation command made
//   here from the stored prompt ids. The plan is static: it holds L = the longest command's
//   sequence; a shorter command leaves zero rows after its action queries, which no real element
//   attends to (they come later in the causal order) and whose positions do not shift anyone's.
//   The command is picked at run time from ego_status (navigation_command), and with it the table,
//   the rows of the action queries and the key length of the last layer's attention.
// - The last layer computes queries, the attention output, the FFN and the final norm only at the
//   8 action-query rows (keys and values of every element): only those rows are read.
// - q and k/v come from two GEMMs over column ranges of the fused attn_qkv weight, so the keys and
//   values are a tensor of their own, reported under the budget category "kv".
// - The VLA trajectory is scored as a vocabulary entry is (E2E.md planning head steps 1-4, the
//   scorer): the trajectory MLP and the trajectory half of fuse.fc1 at run time on its 24 values,
//   the ego half (already computed for the vocabulary) added, the BEV sampled directly at its
//   waypoints (bev_sample_points: the same bits as the table form), the agents' keys and values of
//   the E2E cross-attention reused. A vocabulary entry put through this path gets the E2E
//   branch's features and scores for it bit for bit.
// - In one graph the VLA branch comes first, the E2E branch second, the scoring and the arbiter
//   last, so the VLA's large activations are dead when the E2E branch runs and the arena holds
//   about the larger of the two.
#include <algorithm>
#include <cstring>
#include <map>

#include "graph/builders/builder.h"
#include "graph/ops.h"
#include "kernels/arbiter/arbiter.h"
#include "kernels/core/error.h"
#include "kernels/elementwise/rope.h"
#include "kernels/gemm/gemm_f32.h"
#include "kernels/qgemm/qgemm.h"

namespace dvr {

namespace {

constexpr int64_t kPoses = 8;
constexpr int64_t kCommands = kNavigationCommands;
constexpr int64_t kMaxDim = int64_t{1} << 20;

struct VlaHyper {
  std::string path;
  std::vector<std::string> cameras;
  int64_t S = 0;  // square input size
  float mean[3] = {}, stddev[3] = {};
  int64_t patch = 0, d = 0, vision_heads = 0, mlp = 0, vision_layers = 0;
  float vision_eps = 1e-5f;
  int64_t adapter_hidden = 0, tokens = 0, projector_hidden = 0;
  int64_t layers = 0, D = 0, heads = 0, kv_heads = 0, ffn = 0, vocab = 0, max_positions = 0;
  float rms_eps = 1e-5f, rope_theta = 10000.0f;
  std::string attn_layout, ffn_layout;
  int64_t queries = 0, waypoint_hidden = 0;
  int64_t bos = 0;
  std::vector<int64_t> prefix;
  std::map<std::string, std::vector<int64_t>> view_tags;
  std::vector<int64_t> commands[kCommands];

  int64_t T() const { return (S / patch) * (S / patch); }
  int64_t dh() const { return D / heads; }
};

[[noreturn]] void bad(const std::string& path, const std::string& what) {
  throw Error(path + ": " + what);
}

VlaHyper read_vla_hyper(const ModelFile& m) {
  VlaHyper h;
  h.path = m.path();
  const std::string k = "diffvla_pp.vla.";
  auto range = [&](const std::string& key, int64_t v, int64_t lo, int64_t hi) {
    if (v < lo || v > hi)
      bad(h.path, k + key + " = " + std::to_string(v) + " is out of range [" + std::to_string(lo) +
                      ", " + std::to_string(hi) + "]");
    return v;
  };
  auto geti = [&](const std::string& key, int64_t lo, int64_t hi) {
    return range(key, m.get_int(k + key), lo, hi);
  };
  h.cameras = m.get_string_array(k + "cameras");
  if (h.cameras.empty() || h.cameras.size() > 64) bad(h.path, k + "cameras must name 1 to 64 views");
  const std::vector<int64_t> in = m.get_int_array(k + "input_size");
  if (in.size() != 2 || in[0] != in[1])
    bad(h.path, k + "input_size must be a square (S, S)");
  h.S = range("input_size[0]", in[0], 1, 1 << 14);
  const std::vector<float> mean = hyper_floats(m, k + "image_mean", 0, 255);
  const std::vector<float> stddev = hyper_floats(m, k + "image_std", 1e-3, 255);
  if (mean.size() != 3 || stddev.size() != 3) bad(h.path, k + "image_mean and image_std hold 3 values");
  for (int c = 0; c < 3; ++c) {
    h.mean[c] = mean[static_cast<size_t>(c)];
    h.stddev[c] = stddev[static_cast<size_t>(c)];
  }
  h.patch = geti("vision.patch_size", 1, 1024);
  if (h.S < h.patch) bad(h.path, "the input is smaller than one patch");
  h.d = geti("vision.dim", 1, kMaxDim);
  h.vision_heads = geti("vision.heads", 1, 1024);
  if (h.d % h.vision_heads) bad(h.path, k + "vision.heads does not divide vision.dim");
  h.mlp = geti("vision.mlp_dim", 1, kMaxDim);
  h.vision_layers = geti("vision.layers", 1, 1024);
  const int64_t tower = m.get_int(k + "vision.tower_layers", h.vision_layers + 1);
  if (tower != h.vision_layers + 1)
    bad(h.path, k + "vision.tower_layers must be vision.layers + 1 (the features are the "
                    "second-to-last block's output)");
  h.vision_eps = hyper_float(m, k + "vision.norm_eps", 1e-12, 0.1, 1e-5);
  h.adapter_hidden = geti("adapter.hidden", 1, kMaxDim);
  h.tokens = geti("adapter.tokens", 1, kMaxDim);
  h.projector_hidden = geti("projector.hidden", 1, kMaxDim);
  h.layers = geti("llm.layers", 1, 1024);
  h.D = geti("llm.dim", kQBlock, kMaxDim);
  h.heads = geti("llm.heads", 1, 1024);
  h.kv_heads = geti("llm.kv_heads", 1, h.heads);
  if (h.D % h.heads || h.heads % h.kv_heads || h.dh() % 2)
    bad(h.path, "llm.heads must divide llm.dim into an even head dimension and llm.kv_heads "
                "divide llm.heads");
  if (h.D % kQBlock || (h.heads * h.dh()) % kQPanelCols)
    bad(h.path, "llm.dim must be a multiple of " + std::to_string(kQBlock) +
                    " and of the weight panels (" + std::to_string(kQPanelCols) + ")");
  h.ffn = geti("llm.ffn_dim", kQBlock, kMaxDim);
  if (h.ffn % kQBlock) bad(h.path, k + "llm.ffn_dim must be a multiple of 32");
  h.vocab = geti("llm.vocab_size", 1, 1 << 24);
  h.max_positions = geti("llm.max_positions", 1, 1 << 20);
  h.rms_eps = hyper_float(m, k + "llm.rms_norm_eps", 1e-12, 0.1, 1e-5);
  h.rope_theta = hyper_float(m, k + "llm.rope_theta", 2, 1e8, 10000.0);
  h.attn_layout = m.get_string(k + "llm.attn_weights");
  h.ffn_layout = m.get_string(k + "llm.ffn_weights");
  for (const std::string* l : {&h.attn_layout, &h.ffn_layout})
    if (*l != qweight_layout_name(QWeightType::q8_0) && *l != qweight_layout_name(QWeightType::q4_0))
      bad(h.path, "LLM weight layout '" + *l + "' is neither q8_0_x16 nor q4_0_x16");
  h.queries = geti("action_queries", 1, 4096);
  if (h.queries != kPoses)
    bad(h.path, k + "action_queries must be " + std::to_string(kPoses) +
                    " (one per pose of the trajectory)");
  h.waypoint_hidden = geti("waypoint.hidden", 1, kMaxDim);
  auto ids = [&](const std::string& key) {
    std::vector<int64_t> v = m.get_int_array(k + key);
    for (int64_t id : v) range(key + "[]", id, 0, h.vocab - 1);
    return v;
  };
  h.bos = geti("prompt.bos_id", 0, h.vocab - 1);
  h.prefix = ids("prompt.prefix_ids");
  for (const std::string& cam : h.cameras) h.view_tags[cam] = ids("prompt.view_tag_ids." + cam);
  for (int64_t c = 0; c < kCommands; ++c)
    h.commands[c] = ids(std::string("prompt.command_ids.") + kNavigationCommandNames[c]);
  return h;
}

// Appends every tensor and node of `src` to `dst` (inputs and weights of the same name are shared,
// constants move over) and returns, for every tensor of `src`, its id in `dst`.
std::vector<int> append_graph(Graph& dst, Graph&& src) {
  std::map<const void*, size_t> constant_of;
  for (size_t i = 0; i < src.constant_bytes().size(); ++i)
    constant_of[src.constant_bytes()[i].data()] = i;
  std::vector<int> id(src.tensors().size(), -1);
  for (size_t t = 0; t < src.tensors().size(); ++t) {
    const Tensor& s = src.tensors()[t];
    const int existing = dst.find_tensor(s.name);
    if (s.role == TensorRole::input || s.role == TensorRole::weight) {
      if (existing >= 0) {
        const Tensor& e = dst.tensor(existing);
        if (e.role != s.role || e.dtype != s.dtype || e.shape != s.shape || e.data != s.data)
          throw Error("graph: the branches disagree on " + std::string(role_name(s.role)) + " '" +
                      s.name + "' (" + shape_str(e.shape) + " and " + shape_str(s.shape) + ")");
        id[t] = existing;
      } else if (s.role == TensorRole::input) {
        id[t] = dst.add_input(s.name, s.dtype, s.shape);
      } else {
        TensorInfo info;
        info.name = s.name;
        info.dtype = s.dtype;
        info.shape = s.shape;
        info.layout = s.layout;
        info.nbytes = s.nbytes;
        info.data = s.data;
        id[t] = dst.add_weight(info);
      }
    } else if (s.role == TensorRole::constant) {
      auto it = constant_of.find(s.data);
      std::vector<unsigned char> bytes =
          it != constant_of.end()
              ? std::move(src.constant_bytes()[it->second])
              : std::vector<unsigned char>(static_cast<const unsigned char*>(s.data),
                                           static_cast<const unsigned char*>(s.data) + s.nbytes);
      id[t] = dst.add_constant(s.name, s.dtype, s.shape, std::move(bytes), s.layout);
      dst.tensor(id[t]).category = s.category;
    }
  }
  for (const Node& n : src.nodes()) {
    std::vector<int> inputs;
    for (int in : n.inputs) {
      if (id[static_cast<size_t>(in)] < 0)
        throw Error("graph: node '" + n.name + "' reads '" + src.tensor(in).name +
                    "' before it is computed");
      inputs.push_back(id[static_cast<size_t>(in)]);
    }
    dst.add_node(n.op, n.name, inputs, n.attrs, static_cast<int>(n.outputs.size()));
    const std::vector<int> outs = dst.nodes().back().outputs;
    for (size_t o = 0; o < outs.size(); ++o) {
      const Tensor& s = src.tensor(n.outputs[o]);
      Tensor& d = dst.tensor(outs[o]);
      d.dtype = s.dtype;
      d.shape = s.shape;
      d.nbytes = s.nbytes;
      d.layout = s.layout;
      d.category = s.category;
      if (s.role == TensorRole::output) dst.mark_output(outs[o], s.name);
      id[static_cast<size_t>(n.outputs[o])] = outs[o];
    }
  }
  return id;
}

class VlaBuilder {
 public:
  VlaBuilder(Graph& g, const ModelFile& m, const BuildOptions& options, const Calibration& cal)
      : g_(g), m_(m), options_(options), cal_(cal) {}

  // The VLA trajectory [8, 3] ("vla.trajectory") from the camera images and ego_status.
  int trajectory();
  // Scores `traj` [8, 3] through the E2E planning head already in the graph and adds the arbiter
  // (with `available`, an i32 [1] input, when >= 0).
  void score_and_arbitrate(int traj, int available);

 private:
  int weight(const std::string& name, const std::vector<int64_t>& shape,
             const std::string& layout = "row_major", DType dtype = DType::f32) {
    const int existing = g_.find_tensor(name);
    if (existing >= 0) {
      const Tensor& t = g_.tensor(existing);
      if (t.role != TensorRole::weight || t.shape != shape || t.layout != layout || t.dtype != dtype)
        throw Error(m_.path() + ": tensor '" + name + "' is used as " + dtype_name(dtype) + " " +
                    shape_str(shape) + " " + layout + " and as " + dtype_name(t.dtype) + " " +
                    shape_str(t.shape) + " " + t.layout);
      return existing;
    }
    return add_checked_weight(g_, m_, name, dtype, shape, layout);
  }
  int node(const std::string& op, const std::string& name, std::vector<int> inputs,
           std::map<std::string, Attr> attrs = {}, int outputs = 1) {
    const int out = g_.add_node(op, name, std::move(inputs), std::move(attrs), outputs);
    op_def(op).infer(g_.nodes().back(), g_);
    return out;
  }
  int linear(int x, const std::string& p, int64_t in, int64_t out, bool relu = false) {
    const int w = weight(p + ".weight", {out, in}, "gemm_f32_nr16");
    const int b = weight(p + ".bias", {out});
    return node("linear", p, {x, w, b}, {{"act", attr_str(relu ? "relu" : "none")}});
  }
  // A CLIP encoder linear: float32 (gemm_f32_nr16) or, when the exporter stored it in 8-bit
  // blocks (--vision-weights q8_0), on 8-bit activation rows with its float32 bias.
  int vision_linear(int x, const std::string& p, int64_t in, int64_t out) {
    const TensorInfo* w = m_.find_tensor(p + ".weight");
    const std::string q8 = qweight_layout_name(QWeightType::q8_0);
    if (!w || w->layout != q8) return linear(x, p, in, out);
    const int wq = weight(p + ".weight", {out, in}, q8, DType::u8);
    const int b = weight(p + ".bias", {out});
    return node("qlinear_q8_0", p, {quantize(x, p + ".q8"), wq, b},
                {{"col_begin", attr_int(0)}, {"col_end", attr_int(out)}});
  }
  int layer_norm(int x, const std::string& p, int64_t n, double eps) {
    return node("layer_norm", p, {x, weight(p + ".weight", {n}), weight(p + ".bias", {n})},
                {{"eps", attr_float(eps)}});
  }
  int activation(int x, const std::string& name, const char* act) {
    return node("activation", name, {x}, {{"act", attr_str(act)}});
  }
  int reshape(int x, const std::string& name, std::vector<int64_t> shape) {
    return node("reshape", name, {x}, {{"shape", attr_ints(std::move(shape))}});
  }
  // A quantised Linear without bias on q8 rows `xq` (columns [c0, c1) of its outputs).
  int qlinear(int xq, int w, const std::string& layout, const std::string& name, int64_t c0,
              int64_t c1) {
    const std::string op =
        layout == qweight_layout_name(QWeightType::q8_0) ? "qlinear_q8_0" : "qlinear_q4_0";
    return node(op, name, {xq, w}, {{"col_begin", attr_int(c0)}, {"col_end", attr_int(c1)}});
  }
  int quantize(int x, const std::string& name) { return node("quantize_q8", name, {x}); }
  // Layout table of a gather taking, for every command, rows `rows[c]` of source `source`.
  int row_table(const std::string& name, int32_t source, const std::vector<std::vector<int32_t>>& rows) {
    std::vector<int32_t> e;
    for (const std::vector<int32_t>& v : rows)
      for (int32_t r : v) {
        e.push_back(r < 0 ? -1 : source);
        e.push_back(r < 0 ? 0 : r);
      }
    return g_.add_constant(name, DType::i32,
                           {static_cast<int64_t>(rows.size()), static_cast<int64_t>(rows[0].size()), 2},
                           as_bytes(e));
  }
  void expose(int t, const std::string& name) {
    if (options_.expose_intermediates) g_.mark_output(t, name);
  }

  int vision(const VlaHyper& h);
  int llm(const VlaHyper& h, int visual, int command);

  Graph& g_;
  const ModelFile& m_;
  const BuildOptions& options_;
  const Calibration& cal_;
};

// CLIP tower (batched over the views), adapter and projector: the visual tokens [V, t, D].
int VlaBuilder::vision(const VlaHyper& h) {
  const int64_t V = static_cast<int64_t>(h.cameras.size()), T = h.T(), d = h.d;
  const std::vector<float> mean_std = {h.mean[0],   h.mean[1],   h.mean[2],
                                       h.stddev[0], h.stddev[1], h.stddev[2]};
  const int ms = g_.add_constant("vla.image_mean_std", DType::f32, {2, 3}, as_bytes(mean_std));
  const std::string v = "vla.vision.";
  std::vector<int> embed_inputs = {weight(v + "patch_embed.weight", {d, 3, h.patch, h.patch},
                                          "conv2d_f32"),
                                   weight(v + "class_embedding", {d}),
                                   weight(v + "position_embedding", {1 + T, d})};
  for (const std::string& cam : h.cameras) {
    const CameraCalibration* c = cal_.find(cam);
    if (!c) bad(h.path, "the calibration has no camera '" + cam + "', a view of the VLA branch");
    if (c->width <= 0 || c->height <= 0 || c->width > (1 << 15) || c->height > (1 << 15))
      bad(h.path, "camera '" + cam + "' has image size " + std::to_string(c->width) + " x " +
                      std::to_string(c->height));
    int image = g_.find_tensor("image." + cam);
    if (image < 0) image = g_.add_input("image." + cam, DType::u8, {c->height, c->width, 3});
    const int x = node("resize_normalize", cam + "/vla.preprocess", {image, ms},
                       {{"out_h", attr_int(h.S)}, {"out_w", attr_int(h.S)}});
    expose(x, "vla.input." + cam);
    embed_inputs.push_back(x);
  }
  int x = node("patch_embed", v + "embed", embed_inputs);
  x = reshape(x, v + "tokens", {V * (1 + T), d});
  x = layer_norm(x, v + "pre_norm", d, h.vision_eps);
  for (int64_t i = 0; i < h.vision_layers; ++i) {
    const std::string p = v + "layers." + std::to_string(i);
    const int hn = layer_norm(x, p + ".norm1", d, h.vision_eps);
    const int qkv = vision_linear(hn, p + ".attn_qkv", d, 3 * d);
    const int o = node("flash_attention", p + ".attention", {qkv, qkv},
                       {{"heads", attr_int(h.vision_heads)},
                        {"head_dim", attr_int(d / h.vision_heads)},
                        {"causal", attr_int(0)},
                        {"batch", attr_int(V)},
                        {"q_col", attr_int(0)},
                        {"k_col", attr_int(d)},
                        {"v_col", attr_int(2 * d)}});
    x = node("add", p + ".attn_residual", {x, vision_linear(o, p + ".attn_out", d, d)});
    const int h2 = layer_norm(x, p + ".norm2", d, h.vision_eps);
    const int f =
        activation(vision_linear(h2, p + ".mlp_fc1", d, h.mlp), p + ".quick_gelu", "quick_gelu");
    x = node("add", p + ".mlp_residual", {x, vision_linear(f, p + ".mlp_fc2", h.mlp, d)});
  }
  x = reshape(x, "vla.vision.features", {V, 1 + T, d});
  expose(x, "vla.clip_output");

  // Adapter over the token axis (class token dropped by the first transpose).
  const std::string a = "vla.adapter.";
  int y = node("transpose_rows", a + "tokens_last", {x},
               {{"row_begin", attr_int(1)}, {"rows", attr_int(T)}});
  y = activation(linear(y, a + "fc1", T, h.adapter_hidden), a + "gelu1", "gelu");
  y = activation(linear(y, a + "fc2", h.adapter_hidden, h.adapter_hidden), a + "gelu2", "gelu");
  y = linear(y, a + "fc3", h.adapter_hidden, h.tokens);
  y = node("transpose_rows", a + "tokens_first", {y});
  expose(y, "vla.adapter_out");

  const std::string pj = "vla.projector.";
  y = activation(linear(y, pj + "linear_1", d, h.projector_hidden), pj + "gelu", "gelu");
  y = linear(y, pj + "linear_2", h.projector_hidden, h.D);
  expose(y, "vla.visual_tokens");
  return y;
}

// The sequence and the LLaMA prefill: the final-norm output at the action queries [8, D].
int VlaBuilder::llm(const VlaHyper& h, int visual, int command) {
  const int64_t V = static_cast<int64_t>(h.cameras.size()), t = h.tokens, D = h.D;
  const int64_t H = h.heads, Hkv = h.kv_heads, dh = h.dh();
  // Row sources per command: 0 = token embeddings, 1 = visual tokens, 2 = action queries.
  std::vector<std::vector<int32_t>> src(kCommands), row(kCommands);
  std::vector<int64_t> length(kCommands);
  for (int64_t c = 0; c < kCommands; ++c) {
    auto text = [&](const std::vector<int64_t>& ids) {
      for (int64_t id : ids) {
        src[c].push_back(0);
        row[c].push_back(static_cast<int32_t>(id));
      }
    };
    text({h.bos});
    text(h.prefix);
    for (int64_t vw = 0; vw < V; ++vw) {
      text(h.view_tags.at(h.cameras[static_cast<size_t>(vw)]));
      for (int64_t j = 0; j < t; ++j) {
        src[c].push_back(1);
        row[c].push_back(static_cast<int32_t>(vw * t + j));
      }
    }
    text(h.commands[c]);
    for (int64_t q = 0; q < kPoses; ++q) {
      src[c].push_back(2);
      row[c].push_back(static_cast<int32_t>(q));
    }
    length[c] = static_cast<int64_t>(src[c].size());
  }
  const int64_t L = *std::max_element(length.begin(), length.end());
  if (L > h.max_positions)
    bad(h.path, "the sequence has " + std::to_string(L) + " elements, more than the " +
                    std::to_string(h.max_positions) + " positions of diffvla_pp.vla.llm.max_positions");
  std::vector<int32_t> layout;
  for (int64_t c = 0; c < kCommands; ++c)
    for (int64_t r = 0; r < L; ++r) {
      const bool real = r < length[c];
      layout.push_back(real ? src[c][static_cast<size_t>(r)] : -1);
      layout.push_back(real ? row[c][static_cast<size_t>(r)] : 0);
    }
  const int table = g_.add_constant("vla.sequence.layout", DType::i32, {kCommands, L, 2},
                                    as_bytes(layout));
  const int embed = weight("vla.llm.embed_tokens.weight", {h.vocab, D});
  const int queries = weight("vla.action_queries", {kPoses, D});
  int x = node("gather_rows", "vla.sequence", {embed, visual, queries, table, command},
               {{"sources", attr_int(3)}});
  expose(x, "vla.llm_input");

  // Positions 0 .. L - 1 and the RoPE tables (compile-time constants).
  std::vector<int32_t> positions(static_cast<size_t>(L));
  for (int64_t r = 0; r < L; ++r) positions[static_cast<size_t>(r)] = static_cast<int32_t>(r);
  const int pos = g_.add_constant("vla.llm.positions", DType::i32, {L, 1}, as_bytes(positions));
  std::vector<float> cos(static_cast<size_t>(h.max_positions * dh / 2)), sin(cos.size());
  rope_build_tables(h.max_positions, dh, h.rope_theta, cos.data(), sin.data());
  const int cos_t = g_.add_constant("vla.llm.rope_cos", DType::f32, {h.max_positions, dh / 2},
                                    as_bytes(cos));
  const int sin_t = g_.add_constant("vla.llm.rope_sin", DType::f32, {h.max_positions, dh / 2},
                                    as_bytes(sin));
  // The action-query rows of every command, for the last layer.
  std::vector<std::vector<int32_t>> query_rows(kCommands);
  for (int64_t c = 0; c < kCommands; ++c)
    for (int64_t q = 0; q < kPoses; ++q)
      query_rows[static_cast<size_t>(c)].push_back(static_cast<int32_t>(length[c] - kPoses + q));
  const int query_table = row_table("vla.sequence.query_rows", 0, query_rows);
  const int query_pos = node("gather_rows", "vla.llm.query_positions", {pos, query_table, command},
                             {{"sources", attr_int(1)}});

  const std::map<std::string, Attr> heads = {
      {"heads", attr_int(H)}, {"kv_heads", attr_int(Hkv)}, {"head_dim", attr_int(dh)}};
  for (int64_t i = 0; i < h.layers; ++i) {
    const std::string p = "vla.llm.layers." + std::to_string(i);
    const bool last = i + 1 == h.layers;
    const int w_qkv =
        weight(p + ".attn_qkv.weight", {(H + 2 * Hkv) * dh, D}, h.attn_layout, DType::u8);
    const int w_out = weight(p + ".attn_out.weight", {D, H * dh}, h.attn_layout, DType::u8);
    const int w_gu = weight(p + ".ffn_gate_up.weight", {2 * h.ffn, D}, h.ffn_layout, DType::u8);
    const int w_down = weight(p + ".ffn_down.weight", {D, h.ffn}, h.ffn_layout, DType::u8);

    const int hn = node("rms_norm", p + ".attn_norm", {x, weight(p + ".attn_norm.weight", {D})},
                        {{"eps", attr_float(h.rms_eps)}});
    const int hq = quantize(hn, p + ".attn_norm.q8");
    int kv = qlinear(hq, w_qkv, h.attn_layout, p + ".attn_kv", H * dh, (H + 2 * Hkv) * dh);
    kv = node("rope", p + ".k_rope", {kv, pos, cos_t, sin_t},
              {{"heads", attr_int(Hkv)}, {"head_dim", attr_int(dh)}});
    g_.tensor(kv).category = "kv";
    const int q_rows = last ? node("gather_rows", p + ".attn_norm.q8.queries",
                                   {hq, query_table, command}, {{"sources", attr_int(1)}})
                            : hq;
    int q = qlinear(q_rows, w_qkv, h.attn_layout, p + ".attn_q", 0, H * dh);
    q = node("rope", p + ".q_rope", {q, last ? query_pos : pos, cos_t, sin_t},
             {{"heads", attr_int(H)}, {"head_dim", attr_int(dh)}});
    std::map<std::string, Attr> at = heads;
    at["causal"] = attr_int(1);
    int o;
    if (last) {
      at["kv_lengths"] = attr_ints(length);
      o = node("flash_attention", p + ".attention", {q, kv, command}, at);
      x = node("gather_rows", p + ".residual.queries", {x, query_table, command},
               {{"sources", attr_int(1)}});
    } else {
      o = node("flash_attention", p + ".attention", {q, kv}, at);
    }
    const int a = qlinear(quantize(o, p + ".attention.q8"), w_out, h.attn_layout, p + ".attn_out",
                          0, D);
    x = node("add", p + ".attn_residual", {x, a});
    const int fn = node("rms_norm", p + ".ffn_norm", {x, weight(p + ".ffn_norm.weight", {D})},
                        {{"eps", attr_float(h.rms_eps)}});
    const int gu = qlinear(quantize(fn, p + ".ffn_norm.q8"), w_gu, h.ffn_layout, p + ".ffn_gate_up",
                           0, 2 * h.ffn);
    const int sw = node("swiglu", p + ".swiglu", {gu});
    const int down = qlinear(quantize(sw, p + ".swiglu.q8"), w_down, h.ffn_layout,
                             p + ".ffn_down", 0, D);
    x = node("add", p + ".ffn_residual", {x, down});
  }
  return node("rms_norm", "vla.llm.norm", {x, weight("vla.llm.norm.weight", {D})},
              {{"eps", attr_float(h.rms_eps)}});
}

int VlaBuilder::trajectory() {
  const VlaHyper h = read_vla_hyper(m_);
  int ego = g_.find_tensor("ego_status");
  if (ego < 0) ego = g_.add_input("ego_status", DType::f32, {32});
  const int command = node("navigation_command", "vla.command", {ego});
  g_.mark_output(command, "vla.command");
  const int visual = vision(h);
  const int action = llm(h, visual, command);
  g_.mark_output(action, "vla.action_hidden");
  // Waypoint head: (x, y, tanh(o_h) pi), absolute; traj_offset over a zero "vocabulary" applies
  // exactly that.
  int o = linear(action, "vla.waypoint.fc1", h.D, h.waypoint_hidden);
  o = activation(o, "vla.waypoint.gelu", "gelu");
  o = linear(o, "vla.waypoint.fc2", h.waypoint_hidden, 3);
  expose(o, "vla.waypoint_raw");
  const int zero = g_.add_constant("vla.waypoint.origin", DType::f32, {1, kPoses, 3},
                                   std::vector<unsigned char>(kPoses * 3 * sizeof(float), 0));
  const int flat = reshape(o, "vla.waypoint.flat", {1, kPoses * 3});
  const int poses = node("traj_offset", "vla.waypoint.poses", {zero, flat});
  const int traj = reshape(poses, "vla.waypoint.trajectory", {kPoses, 3});
  g_.mark_output(traj, "vla.trajectory");
  return traj;
}

void VlaBuilder::score_and_arbitrate(int traj, int available) {
  const std::string k = "diffvla_pp.e2e.";
  const int64_t d = m_.get_int(k + "dim");
  const double extent = hyper_float(m_, k + "bev.extent_m", 1, 1000);
  const int64_t plan_heads = m_.get_int(k + "plan.heads");
  const int64_t plan_ffn = m_.get_int(k + "plan.ffn_dim");
  const std::vector<std::string>& metrics = m_.get_string_array(k + "scorer.metrics");
  const std::vector<float> metric_weights = hyper_floats(m_, k + "scorer.weights", -1000, 1000);
  if (metrics.empty() || metrics.size() != metric_weights.size())
    bad(m_.path(), "diffvla_pp.e2e.scorer.metrics and scorer.weights differ in length");
  auto e2e_tensor = [&](const std::string& name) {
    const int t = g_.find_tensor(name);
    if (t < 0)
      throw Error("graph: the E2E branch has no tensor '" + name +
                  "', which the scoring of the VLA trajectory reads");
    return t;
  };
  const int bev_value = e2e_tensor("e2e.plan.bev_value");
  const int agent_k = e2e_tensor("e2e.plan.cross_attn.k_proj");
  const int agent_v = e2e_tensor("e2e.plan.cross_attn.v_proj");
  const int ego_term = e2e_tensor("e2e.plan.fuse.fc1.ego");

  auto lin = [&](int x, const std::string& p, int64_t in, int64_t out, bool relu) {
    return node("linear", "vla.plan." + p.substr(std::string("e2e.plan.").size()),
                {x, weight(p + ".weight", {out, in}, "gemm_f32_nr16"), weight(p + ".bias", {out})},
                {{"act", attr_str(relu ? "relu" : "none")}});
  };
  auto norm = [&](int x, int y, const std::string& p) {
    const std::string name = "vla.plan." + p.substr(std::string("e2e.plan.").size());
    const int r = node("add", name + ".residual", {x, y});
    return node("layer_norm", name, {r, weight(p + ".weight", {d}), weight(p + ".bias", {d})},
                {{"eps", attr_float(1e-5)}});
  };

  // Step 1: q = fuse(traj MLP(flatten traj), ego MLP(ego_status)), the ego half taken from E2E.
  const int flat = reshape(traj, "vla.plan.traj_flat", {1, kPoses * 3});
  const int t = lin(lin(flat, "e2e.plan.traj.fc1", kPoses * 3, d, true), "e2e.plan.traj.fc2", d,
                    d, false);
  const int fuse1 = weight("e2e.plan.fuse.fc1.weight", {d, 2 * d}, "gemm_f32_nr16");
  const int w_t = g_.add_constant(
      "vla.plan.fuse.fc1.traj_weight", DType::f32, {d, d},
      as_bytes(packed_rows(static_cast<const float*>(g_.tensor(fuse1).data), 2 * d, d, 0, d)),
      "gemm_f32_nr16");
  const int T = node("linear", "vla.plan.fuse.fc1.traj", {t, w_t, weight("e2e.plan.fuse.fc1.bias", {d})});
  const int fused = node("add_rows", "vla.plan.fuse.fc1", {T, ego_term}, {{"act", attr_str("relu")}});
  int q = lin(fused, "e2e.plan.fuse.fc2", d, d, false);
  // Steps 2-3: BEV features at the waypoints, pooled with query-conditioned weights.
  const int samples = node("bev_sample_points", "vla.plan.bev_sample", {bev_value, traj},
                           {{"half_extent_m", attr_float(extent)}});
  const int a = node("softmax", "vla.plan.pool_softmax",
                     {lin(q, "e2e.plan.pool_logits", d, kPoses, false)},
                     {{"group", attr_int(kPoses)}});
  const int pooled = node("waypoint_pool", "vla.plan.pool", {a, samples});
  q = norm(q, lin(pooled, "e2e.plan.pool_out", d, d, false), "e2e.plan.pool_norm");
  // Step 4: cross-attention to the agents (their keys and values from E2E), FFN.
  const int qq = lin(q, "e2e.plan.cross_attn.q_proj", d, d, false);
  const int o = node("mha", "vla.plan.cross_attn.attention", {qq, agent_k, agent_v},
                     {{"heads", attr_int(plan_heads)}});
  q = norm(q, lin(o, "e2e.plan.cross_attn.out_proj", d, d, false), "e2e.plan.norm1");
  const int ffn = lin(lin(q, "e2e.plan.ffn.fc1", d, plan_ffn, true), "e2e.plan.ffn.fc2", plan_ffn, d,
                      false);
  const int f = norm(q, ffn, "e2e.plan.norm2");
  g_.mark_output(f, "vla.plan_features");

  // Scorer.
  std::vector<int> inputs = {g_.add_constant("vla.scorer.weights", DType::f32,
                                             {static_cast<int64_t>(metric_weights.size())},
                                             as_bytes(metric_weights))};
  std::vector<int64_t> kinds;
  for (const std::string& metric : metrics) {
    std::string name = metric;
    for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    const std::string p = "e2e.scorer." + name;
    const bool ternary = name == "nc" || name == "ddc";
    const bool sigmoid =
        name == "dac" || name == "tlc" || name == "ttc" || name == "lk" || name == "hc";
    if (!ternary && !sigmoid && name != "ep") bad(m_.path(), "unknown scorer metric '" + metric + "'");
    const std::string v = "vla.scorer." + name;
    int s = node("linear", v + ".fc1",
                 {f, weight(p + ".fc1.weight", {d, d}, "gemm_f32_nr16"), weight(p + ".fc1.bias", {d})},
                 {{"act", attr_str("relu")}});
    const int64_t out = ternary ? 3 : 1;
    s = node("linear", v + ".fc2",
             {s, weight(p + ".fc2.weight", {out, d}, "gemm_f32_nr16"), weight(p + ".fc2.bias", {out})});
    if (ternary) s = node("softmax", v + ".softmax", {s}, {{"group", attr_int(3)}});
    if (sigmoid) s = node("activation", v + ".sigmoid", {s}, {{"act", attr_str("sigmoid")}});
    inputs.push_back(s);
    kinds.push_back(ternary ? 0 : 1);
  }
  const int scores = node("scorer_combine", "vla.scorer", inputs, {{"kinds", attr_ints(kinds)}}, 2);
  const int rank = g_.nodes().back().outputs[1];
  g_.mark_output(scores, "vla.scores");
  g_.mark_output(rank, "vla.rank_score");

  std::vector<int> arb = {e2e_tensor("choice.trajectory"), e2e_tensor("choice.score"), traj, rank};
  if (available >= 0) arb.push_back(available);
  node("arbiter", "vla.arbiter", arb, {}, 3);
  const std::vector<int> outs = g_.nodes().back().outputs;
  g_.mark_output(outs[0], "arbiter.decision");
  g_.mark_output(outs[1], "arbiter.trajectory");
  g_.mark_output(outs[2], "arbiter.score");
}

}  // namespace

bool model_has_branch(const ModelFile& model, const std::string& branch) {
  const MetaValue* v = model.find_meta("diffvla_pp.branches");
  if (!v) return branch == "e2e";
  const std::vector<std::string>& b = model.get_string_array("diffvla_pp.branches");
  return std::find(b.begin(), b.end(), branch) != b.end();
}

Graph build_diffvla_pp(const ModelFile& model, const BuildOptions& options) {
  const bool has_e2e = model_has_branch(model, "e2e"), has_vla = model_has_branch(model, "vla");
  if (!has_e2e && !has_vla) bad(model.path(), "diffvla_pp.branches names neither e2e nor vla");
  const Branches want = options.branches;
  if ((want == Branches::e2e || want == Branches::e2e_scoring) && !has_e2e)
    bad(model.path(), "the file holds no E2E branch");
  if ((want == Branches::vla || want == Branches::e2e_scoring) && !has_vla)
    bad(model.path(), "the file holds no VLA branch");
  if (want == Branches::e2e || (want == Branches::all && !has_vla)) return build_e2e(model, options);
  const Calibration cal =
      options.calibration ? *options.calibration : calibration_from_model(model);
  Graph g;
  if (want == Branches::vla || (want == Branches::all && !has_e2e)) {
    VlaBuilder(g, model, options, cal).trajectory();
    return g;
  }
  if (want == Branches::e2e_scoring) {
    g = build_e2e(model, options);
    const int traj = g.add_input("vla.trajectory", DType::f32, {kPoses, 3});
    const int available = g.add_input("vla.available", DType::i32, {1});
    VlaBuilder(g, model, options, cal).score_and_arbitrate(traj, available);
    return g;
  }
  VlaBuilder vla(g, model, options, cal);
  const int traj = vla.trajectory();
  append_graph(g, build_e2e(model, options));
  vla.score_and_arbitrate(traj, -1);
  return g;
}

}  // namespace dvr
