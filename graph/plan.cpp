#include "graph/plan.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "graph/json.h"
#include "graph/passes/memory_plan.h"
#include "kernels/core/error.h"
#include "kernels/registry.h"

namespace dvr {

namespace {

bool in_arena(TensorRole r) {
  return r == TensorRole::input || r == TensorRole::activation || r == TensorRole::output;
}

}  // namespace

std::string format_bytes(uint64_t b) {
  char buf[64];
  const double v = static_cast<double>(b);
  if (b >= (1ull << 30))
    std::snprintf(buf, sizeof buf, "%.2f GiB", v / (1ull << 30));
  else if (b >= (1ull << 20))
    std::snprintf(buf, sizeof buf, "%.2f MiB", v / (1ull << 20));
  else if (b >= (1ull << 10))
    std::snprintf(buf, sizeof buf, "%.1f KiB", v / (1ull << 10));
  else
    std::snprintf(buf, sizeof buf, "%llu B", static_cast<unsigned long long>(b));
  return buf;
}

bool parse_bytes(const std::string& text, uint64_t* out) {
  if (text.empty()) return false;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || !(v >= 0) || !std::isfinite(v)) return false;
  std::string suffix(end);
  for (char& c : suffix) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  double mult = 1;
  if (suffix.empty() || suffix == "B") mult = 1;
  else if (suffix == "K" || suffix == "KB" || suffix == "KIB") mult = 1024.0;
  else if (suffix == "M" || suffix == "MB" || suffix == "MIB") mult = 1024.0 * 1024;
  else if (suffix == "G" || suffix == "GB" || suffix == "GIB") mult = 1024.0 * 1024 * 1024;
  else return false;
  const double bytes = v * mult;
  if (bytes > 1.8e19) return false;
  *out = static_cast<uint64_t>(bytes);
  return true;
}

Plan Plan::compile(Graph graph, const PlanOptions& options) {
  if (options.threads < 1) throw Error("plan: thread count must be at least 1");
  Plan p;
  p.options_ = options;
  p.graph_ = std::move(graph);
  Graph& g = p.graph_;
  const int steps = static_cast<int>(g.nodes().size());
  if (steps == 0) throw Error("plan: the graph has no nodes");

  // Shape inference, in execution order.
  for (const Node& n : g.nodes()) op_def(n.op).infer(n, g);

  // Kernel selection and costs.
  p.nodes_.resize(static_cast<size_t>(steps));
  for (int s = 0; s < steps; ++s) {
    const Node& n = g.nodes()[static_cast<size_t>(s)];
    const OpDef& def = op_def(n.op);
    PlannedNode& pn = p.nodes_[static_cast<size_t>(s)];
    pn.cost = def.cost ? def.cost(n, g) : Cost{};
    for (const std::string& k : def.kernels) {
      const KernelVariant* kv = select_variant(k, options.level, options.profile);
      if (!kv) throw Error("plan: no variant of kernel '" + k + "' for level " + level_name(options.level));
      pn.variants.push_back(kv->name);
    }
    if (def.scratch_bytes) pn.scratch_bytes = def.scratch_bytes(n, g, options.threads);
  }

  // Lifetimes.
  const size_t nt = g.tensors().size();
  p.tensors_.assign(nt, PlannedTensor{});
  for (size_t t = 0; t < nt; ++t) {
    const Tensor& tt = g.tensors()[t];
    if (tt.role == TensorRole::input) p.tensors_[t].first_step = p.tensors_[t].last_step = 0;
  }
  for (int s = 0; s < steps; ++s) {
    const Node& n = g.nodes()[static_cast<size_t>(s)];
    for (int in : n.inputs) {
      PlannedTensor& pt = p.tensors_[static_cast<size_t>(in)];
      if (pt.first_step < 0) {
        const Tensor& tt = g.tensor(in);
        if (in_arena(tt.role))
          throw Error("plan: node '" + n.name + "' reads '" + tt.name + "' before it is computed");
        pt.first_step = s;
      }
      pt.last_step = std::max(pt.last_step, s);
    }
    for (int out : n.outputs) {
      p.tensors_[static_cast<size_t>(out)].first_step = s;
      p.tensors_[static_cast<size_t>(out)].last_step = s;
    }
  }
  // Outputs live until the end; so do inputs, so that a run never destroys what the caller bound
  // and running twice on the same inputs gives the same results.
  for (size_t t = 0; t < nt; ++t) {
    const TensorRole r = g.tensors()[t].role;
    if (r == TensorRole::output || r == TensorRole::input) p.tensors_[t].last_step = steps - 1;
  }

  // In-place reuse: an output takes over the buffer of an input that dies at this node.
  std::vector<int> owner(nt);  // tensor whose buffer a tensor uses
  for (size_t t = 0; t < nt; ++t) owner[t] = static_cast<int>(t);
  for (int s = 0; s < steps; ++s) {
    const Node& n = g.nodes()[static_cast<size_t>(s)];
    const int k = op_def(n.op).inplace_input;
    if (k < 0 || static_cast<size_t>(k) >= n.inputs.size()) continue;
    const int in = n.inputs[static_cast<size_t>(k)];
    const int out = n.outputs[0];
    const Tensor& tin = g.tensor(in);
    const int root = owner[static_cast<size_t>(in)];
    if (tin.role != TensorRole::activation || p.tensors_[static_cast<size_t>(in)].last_step != s ||
        tin.nbytes < g.tensor(out).nbytes)
      continue;
    owner[static_cast<size_t>(out)] = root;
    p.tensors_[static_cast<size_t>(out)].shares_with = in;
  }

  // One buffer request per buffer root and one per node scratch.
  std::vector<BufferRequest> req;
  std::vector<int> req_of_tensor(nt, -1);
  for (size_t t = 0; t < nt; ++t) {
    const Tensor& tt = g.tensors()[t];
    if (!in_arena(tt.role)) continue;
    const int root = owner[t];
    const PlannedTensor& pt = p.tensors_[t];
    if (pt.first_step < 0) continue;  // never used
    if (req_of_tensor[static_cast<size_t>(root)] < 0) {
      req_of_tensor[static_cast<size_t>(root)] = static_cast<int>(req.size());
      req.push_back({g.tensor(root).nbytes, pt.first_step, pt.last_step});
    }
    BufferRequest& r = req[static_cast<size_t>(req_of_tensor[static_cast<size_t>(root)])];
    r.first_step = std::min(r.first_step, pt.first_step);
    r.last_step = std::max(r.last_step, pt.last_step);
    r.bytes = std::max(r.bytes, tt.nbytes);
    req_of_tensor[t] = req_of_tensor[static_cast<size_t>(root)];
  }
  std::vector<int> req_of_scratch(static_cast<size_t>(steps), -1);
  for (int s = 0; s < steps; ++s) {
    if (p.nodes_[static_cast<size_t>(s)].scratch_bytes == 0) continue;
    req_of_scratch[static_cast<size_t>(s)] = static_cast<int>(req.size());
    req.push_back({p.nodes_[static_cast<size_t>(s)].scratch_bytes, s, s});
  }

  const MemoryPlan mp = plan_memory(req);
  if (!memory_plan_is_valid(req, mp)) throw Error("plan: internal error: the arena plan overlaps live buffers");
  p.arena_bytes_ = mp.arena_bytes;
  p.lower_bound_ = mp.lower_bound;
  p.strategy_ = mp.strategy;
  for (size_t t = 0; t < nt; ++t) {
    if (req_of_tensor[t] >= 0)
      p.tensors_[t].offset = static_cast<int64_t>(mp.offsets[static_cast<size_t>(req_of_tensor[t])]);
  }
  for (int s = 0; s < steps; ++s) {
    if (req_of_scratch[static_cast<size_t>(s)] >= 0)
      p.nodes_[static_cast<size_t>(s)].scratch_offset =
          static_cast<int64_t>(mp.offsets[static_cast<size_t>(req_of_scratch[static_cast<size_t>(s)])]);
  }

  for (const Tensor& t : g.tensors()) {
    if (t.role == TensorRole::weight) p.weight_bytes_ += t.nbytes;
    if (t.role == TensorRole::constant) p.constant_bytes_ += t.nbytes;
  }

  if (options.budget_bytes > 0 && p.budget_need() > options.budget_bytes) {
    std::string msg = "memory budget " + format_bytes(options.budget_bytes) +
                      " is too small: the plan needs " + format_bytes(p.budget_need()) + " (" +
                      std::to_string(p.budget_need()) + " bytes: arena " +
                      format_bytes(p.arena_bytes_) + ", compile-time constants " +
                      format_bytes(p.constant_bytes_);
    if (options.budget_includes_weights)
      msg += ", mapped weights " + format_bytes(p.weight_bytes_);
    msg += "); the arena's lower bound is " + format_bytes(p.lower_bound_);
    throw Error(msg);
  }
  return p;
}

uint64_t Plan::category_bytes(const std::string& category) const {
  uint64_t b = 0;
  for (const Tensor& t : graph_.tensors()) {
    if (t.category == category) b += t.nbytes;
  }
  return b;
}

uint64_t Plan::category_peak_bytes(const std::string& category) const {
  // Buffers: a tensor and those reusing its buffer in place form one group, which counts for the
  // category when any member is of it, over the members' joint lifetime.
  struct Group {
    uint64_t bytes = 0;
    int first = -1, last = -1;
    bool counts = false;
  };
  std::vector<Group> groups(tensors_.size());
  for (size_t t = 0; t < tensors_.size(); ++t) {
    const PlannedTensor& pt = tensors_[t];
    if (pt.offset < 0 || pt.first_step < 0) continue;
    size_t root = t;
    for (int hops = 0; tensors_[root].shares_with >= 0 && hops < static_cast<int>(tensors_.size());
         ++hops)
      root = static_cast<size_t>(tensors_[root].shares_with);
    Group& gr = groups[root];
    gr.bytes = std::max(gr.bytes, graph_.tensors()[t].nbytes);
    gr.first = gr.first < 0 ? pt.first_step : std::min(gr.first, pt.first_step);
    gr.last = std::max(gr.last, pt.last_step);
    gr.counts = gr.counts || graph_.tensors()[t].category == category;
  }
  // +bytes at the first step, -bytes after the last: the running sum is what is alive.
  std::vector<int64_t> delta(nodes_.size() + 1, 0);
  for (const Group& gr : groups) {
    if (!gr.counts || gr.first < 0) continue;
    delta[static_cast<size_t>(gr.first)] += static_cast<int64_t>(gr.bytes);
    delta[static_cast<size_t>(gr.last) + 1] -= static_cast<int64_t>(gr.bytes);
  }
  int64_t live = 0, peak = 0;
  for (int64_t d : delta) {
    live += d;
    peak = std::max(peak, live);
  }
  return static_cast<uint64_t>(peak);
}

uint64_t Plan::budget_need() const {
  return arena_bytes_ + constant_bytes_ + (options_.budget_includes_weights ? weight_bytes_ : 0);
}

double Plan::total_flops() const {
  double f = 0;
  for (const PlannedNode& n : nodes_) f += n.cost.flops;
  return f;
}

std::string Plan::table() const {
  std::string out;
  char line[512];
  std::snprintf(line, sizeof line, "%-4s %-28s %-10s %-20s %10s %10s %12s  %s\n", "#", "node", "op",
                "output", "MFLOP", "MB moved", "arena off", "kernel");
  out += line;
  for (size_t s = 0; s < nodes_.size(); ++s) {
    const Node& n = graph_.nodes()[s];
    const PlannedNode& pn = nodes_[s];
    const int o = n.outputs.front();
    std::string variants;
    for (const std::string& v : pn.variants) variants += (variants.empty() ? "" : ",") + v;
    if (variants.empty()) variants = "-";
    std::snprintf(line, sizeof line, "%-4zu %-28.28s %-10.10s %-20.20s %10.3f %10.3f %12lld  %s\n", s,
                  n.name.c_str(), n.op.c_str(), shape_str(graph_.tensor(o).shape).c_str(),
                  pn.cost.flops / 1e6, pn.cost.bytes / 1e6,
                  static_cast<long long>(tensors_[static_cast<size_t>(o)].offset), variants.c_str());
    out += line;
  }
  const uint64_t kv_total = category_bytes("kv");
  const std::string kv_line =
      kv_total ? "K/V (in the arena) " + format_bytes(category_peak_bytes("kv")) +
                     " alive at most, " + format_bytes(kv_total) + " over all layers\n"
               : std::string();
  std::snprintf(line, sizeof line,
                "nodes %zu | %.3f GFLOP | level %s | profile %s | threads %d\n"
                "arena %s (%llu B), lower bound %s (%llu B), ratio %.3f, strategy %s\n"
                "weights mapped %s | compile-time constants %s | budget need %s%s\n"
                "%s",
                nodes_.size(), total_flops() / 1e9, level_name(options_.level),
                profile_name(options_.profile), options_.threads, format_bytes(arena_bytes_).c_str(),
                static_cast<unsigned long long>(arena_bytes_), format_bytes(lower_bound_).c_str(),
                static_cast<unsigned long long>(lower_bound_),
                lower_bound_ ? static_cast<double>(arena_bytes_) / static_cast<double>(lower_bound_) : 1.0,
                strategy_.c_str(), format_bytes(weight_bytes_).c_str(),
                format_bytes(constant_bytes_).c_str(), format_bytes(budget_need()).c_str(),
                options_.budget_bytes ? (" of " + format_bytes(options_.budget_bytes)).c_str() : "",
                kv_line.c_str());
  out += line;
  return out;
}

std::string Plan::json() const {
  JsonWriter j;
  j.begin_object();
  j.key("level").value(level_name(options_.level));
  j.key("profile").value(profile_name(options_.profile));
  j.key("threads").value(options_.threads);
  j.key("arena_bytes").value(arena_bytes_);
  j.key("arena_lower_bound_bytes").value(lower_bound_);
  j.key("memory_strategy").value(strategy_);
  j.key("weight_bytes").value(weight_bytes_);
  j.key("constant_bytes").value(constant_bytes_);
  j.key("budget_bytes").value(options_.budget_bytes);
  j.key("budget_includes_weights").value(options_.budget_includes_weights);
  j.key("budget_need_bytes").value(budget_need());
  j.key("kv_bytes").value(category_bytes("kv"));
  j.key("kv_peak_bytes").value(category_peak_bytes("kv"));
  j.key("total_flops").value(total_flops());
  j.key("nodes").begin_array();
  for (size_t s = 0; s < nodes_.size(); ++s) {
    const Node& n = graph_.nodes()[s];
    const PlannedNode& pn = nodes_[s];
    j.begin_object();
    j.key("index").value(static_cast<int64_t>(s));
    j.key("name").value(n.name);
    j.key("op").value(n.op);
    j.key("inputs").begin_array();
    for (int in : n.inputs) {
      const Tensor& t = graph_.tensor(in);
      j.begin_object().key("name").value(t.name).key("role").value(role_name(t.role));
      j.key("shape").begin_array();
      for (int64_t d : t.shape) j.value(d);
      j.end_array().end_object();
    }
    j.end_array();
    j.key("outputs").begin_array();
    for (int o : n.outputs) {
      const Tensor& t = graph_.tensor(o);
      const PlannedTensor& pt = tensors_[static_cast<size_t>(o)];
      j.begin_object().key("name").value(t.name).key("dtype").value(dtype_name(t.dtype));
      j.key("shape").begin_array();
      for (int64_t d : t.shape) j.value(d);
      j.end_array();
      j.key("bytes").value(t.nbytes).key("arena_offset").value(pt.offset);
      if (pt.shares_with >= 0) j.key("in_place_of").value(graph_.tensor(pt.shares_with).name);
      j.end_object();
    }
    j.end_array();
    j.key("flops").value(pn.cost.flops).key("bytes_moved").value(pn.cost.bytes);
    j.key("scratch_bytes").value(pn.scratch_bytes).key("scratch_offset").value(pn.scratch_offset);
    j.key("kernels").begin_array();
    for (const std::string& v : pn.variants) j.value(v);
    j.end_array();
    j.end_object();
  }
  j.end_array();
  j.end_object();
  return j.str() + "\n";
}

}  // namespace dvr
