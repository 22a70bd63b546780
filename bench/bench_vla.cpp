// The VLA branch (graph/builders/vla.cpp, weights/VLA.md) of an exported DiffVLA++ model on a scene
// folder: one planning cycle per iteration, 1 and 2 threads, per-stage milliseconds from the
// session's per-node timings (runtime/planning_result.h stage_times: vla_vision, vla_adapter,
// vla_llm, vla_waypoint, vla_scoring, arbiter; E2E stages too when the plan holds both branches).
//
// bench/vla_full.sh exports the full-size model (CLIP ViT-L/14-336, adapter + projector,
// Vicuna-7B-shaped LLM with q4_0 or q8_0 weights, waypoint head) and renders its scene. Inputs:
//   DVR_BENCH_VLA_MODEL     the model file (required; without it the benchmark is skipped)
//   DVR_BENCH_VLA_SCENE     a scene folder (docs/SCENE_FORMAT.md); unset: seeded random images,
//                           the rig stored in the file, ego status "straight"
//   DVR_BENCH_VLA_BRANCHES  all (default: VLA + E2E + scoring + arbiter, the every-cycle plan) or
//                           vla (the VLA trajectory alone: no scoring, no arbiter)
//   DVR_BENCH_VLA_THREADS   comma-separated thread counts, default "2,1" (run in that order)
//   DVR_BENCH_VLA_WARMUP    once (default: one untimed cycle before the first benchmark, which
//                           pages the mapped weights in), each, or none
//   DVR_BENCH_VLA_BUDGET    memory budget for the plan ("8G", ...), default none
//   DVR_BENCH_VLA_LEVEL     ISA level (default: the best this CPU supports)
// Each benchmark runs one iteration by default (a full-size cycle takes tens of seconds); pass
// --benchmark_repetitions=N for more.
//
// Counters (all per cycle):
//   cycle_ms                 wall time of the cycle; <stage>_ms per stage (stage_times)
//   vla_preprocess_ms        the VLA views' resize_normalize nodes (part of preprocess_ms)
//   clip_per_view_ms         vla_vision_ms / views (the tower runs batched over the views)
//   pct_fp32_peak_clip       CLIP FLOPs (plan cost) / vla_vision time / measured fp32 peak
//                            (pct_int8_peak_clip, against the int8 peak, when the encoder linears
//                            are 8-bit: export --vision-weights q8_0)
//   seq_len                  LLM prefill tokens L, from the plan (rows of the "vla.sequence" output)
//   llm_layer0_ms            the nodes of vla.llm.layers.0 alone (a full layer at L tokens)
//   llm_layer_mean_ms        mean over the layers 0 .. N-2 (the last layer's q/FFN run on the
//                            action-query rows only)
//   prefill_ms               = vla_llm_ms (sequence gather, the N layers, final norm)
//   prefill_tok/s            seq_len / prefill time; llm_layer0_tok/s likewise for layer 0
//   llm_int8_GOP             int8 ops (2 M N K) of the LLM's quantised linears, from the plan
//   pct_int8_peak_prefill    llm_int8_GOP / prefill time / measured int8 peak
//   pct_int8_peak_layer0     layer 0's int8 ops / layer 0 time / peak
//   pct_int8_peak_qgemm      int8 ops / time in the qlinear nodes alone / peak
//   int8_peak_GOP/s          the measured int8 peak of the level the qgemm kernel runs at (AVX-512
//                            VNNI, AVX-VNNI, AVX2 maddubs or NEON SDOT), same process, same threads
//   arena_B, arena_lower_bound_B, kv_all_layers_B (the K/V tensors of every layer summed; one
//   layer's are live at a time), constants_B, weights_mapped_B (tensors the plan maps),
//   file_B, budget_B (0: none), budget_need_B, peak_rss_B (getrusage ru_maxrss of the process so
//   far), rss_B (resident now, /proc/self/statm)
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "graph/builders/builder.h"
#include "kernels/core/error.h"
#include "kernels/core/level.h"
#include "kernels/registry.h"
#include "runtime/model_gen.h"
#include "runtime/planning_result.h"
#include "runtime/scene.h"
#include "runtime/session.h"

namespace dvr::bench {
namespace {

const char* env(const char* name) {
  const char* v = std::getenv(name);
  return v && *v ? v : nullptr;
}

std::string env_or(const char* name, const std::string& def) {
  const char* v = env(name);
  return v ? std::string(v) : def;
}

// The model file, mapped and verified once per process; every benchmark attaches a session to it.
std::shared_ptr<ModelFile> shared_model() {
  static std::shared_ptr<ModelFile> model = [] {
    std::unique_ptr<Session> s = Session::load(env("DVR_BENCH_VLA_MODEL"));
    return s->shared_model();
  }();
  return model;
}

bool branches_vla_only() { return env_or("DVR_BENCH_VLA_BRANCHES", "all") == "vla"; }

// Seeded inputs when no scene is given: random pixels, ego status with the "straight" command.
void fill_random_inputs(Session& s) {
  SplitMix64 rng(5);
  for (const std::string& name : s.input_names()) {
    TensorRef r = s.input(name);
    if (r.desc->dtype == DType::u8) {
      uint8_t* p = static_cast<uint8_t*>(r.data);
      for (int64_t i = 0; i < r.numel(); ++i) p[i] = static_cast<uint8_t>(rng.next() >> 56);
    } else if (r.desc->dtype == DType::f32) {
      float* p = r.f32();
      for (int64_t i = 0; i < r.numel(); ++i) p[i] = 0.0f;
      if (name == "ego_status" && r.numel() >= 32) {
        for (int f = 0; f < 4; ++f) {
          p[f * 8 + 1] = 1.0f;  // command: straight
          p[f * 8 + 4] = 5.0f;  // vx m/s
        }
      }
    } else {
      std::memset(r.data, 0, r.nbytes());
    }
  }
}

double peak_rss_bytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) * 1024.0;  // Linux: KiB
}

double current_rss_bytes() {
  long pages_total = 0, pages_resident = 0;
  FILE* f = std::fopen("/proc/self/statm", "r");
  if (!f) return 0;
  const int got = std::fscanf(f, "%ld %ld", &pages_total, &pages_resident);
  std::fclose(f);
  return got == 2 ? static_cast<double>(pages_resident) * static_cast<double>(sysconf(_SC_PAGESIZE))
                  : 0.0;
}

Peak fp32_peak_of(Level level) {
  switch (level) {
    case Level::avx512:
      return Peak::fp32_avx512;
    case Level::neon:
    case Level::neon_dotprod:
    case Level::neon_i8mm:
      return Peak::fp32_neon;
    default:
      return Peak::fp32_avx2;
  }
}

// The level of a kernel variant, by its function name as the plan records it.
bool variant_level(const std::string& name, Level* out) {
  for (const KernelVariant& v : all_kernel_variants()) {
    if (name == v.name) {
      *out = v.level;
      return true;
    }
  }
  return false;
}

std::string base_name(const std::string& node) {
  const size_t slash = node.find('/');  // per-camera nodes are "<CAM>/<name>"
  return slash == std::string::npos ? node : node.substr(slash + 1);
}

bool starts_with(const std::string& s, const std::string& p) { return s.rfind(p, 0) == 0; }

bool is_qlinear(const Node& n) { return starts_with(n.op, "qlinear_"); }

// The layer index of an LLM node ("vla.llm.layers.<i>.*"), else -1.
int llm_layer_of(const std::string& name) {
  static const std::string p = "vla.llm.layers.";
  if (!starts_with(name, p)) return -1;
  return std::atoi(name.c_str() + p.size());
}

bool warmup_now() {
  static bool done = false;
  const std::string mode = env_or("DVR_BENCH_VLA_WARMUP", "once");
  if (mode == "none") return false;
  if (mode == "each") return true;
  if (done) return false;
  done = true;
  return true;
}

void BM_vla_model(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  std::unique_ptr<Session> s;
  Scene scene;
  bool have_scene = false;
  const bool vla_only = branches_vla_only();
  try {
    s = Session::attach(shared_model());
    const ModelFile& m = s->model();
    if (!model_has_branch(m, "vla")) {
      state.SkipWithError("the model file holds no VLA branch");
      return;
    }
    const bool with_e2e = !vla_only && model_has_branch(m, "e2e");
    SessionOptions o;
    o.threads = threads;
    o.profiling = true;
    o.branches = vla_only ? Branches::vla : Branches::all;
    if (const char* b = env("DVR_BENCH_VLA_BUDGET")) {
      if (!parse_bytes(b, &o.budget_bytes)) {
        state.SkipWithError("DVR_BENCH_VLA_BUDGET: not a size");
        return;
      }
    }
    if (const char* l = env("DVR_BENCH_VLA_LEVEL")) {
      Level level;
      if (!parse_level(l, &level)) {
        state.SkipWithError("DVR_BENCH_VLA_LEVEL: unknown level");
        return;
      }
      o.level = level;
    }
    if (const char* dir = env("DVR_BENCH_VLA_SCENE")) {
      scene = load_scene(dir, model_cameras(m, with_e2e));
      o.calibration = scene.calibration;
      have_scene = true;
    }
    s->compile(o);
    if (have_scene)
      bind_scene(*s, scene);
    else
      fill_random_inputs(*s);
    if (warmup_now()) s->run();
  } catch (const std::exception& e) {
    state.SkipWithError(e.what());
    return;
  }

  const Plan& p = s->plan();
  const std::vector<Node>& nodes = p.graph().nodes();
  const size_t n_nodes = nodes.size();

  // What the plan holds: sequence length, views, layers, int8 ops, the qgemm kernel's level.
  int64_t seq_len = 0, llm_layers = 0;
  double int8_ops = 0, int8_ops_layer0 = 0, clip_flops = 0;
  bool clip_int8 = false;  // the CLIP encoder linears are 8-bit (export --vision-weights q8_0)
  Level qgemm_level = p.options().level, gemm_level = p.options().level;
  bool qgemm_seen = false, gemm_seen = false;
  std::string qgemm_variant;
  for (size_t i = 0; i < n_nodes; ++i) {
    const Node& n = nodes[i];
    const std::string name = base_name(n.name);
    if (name == "vla.sequence") seq_len = p.graph().tensor(n.outputs[0]).shape[0];
    const int layer = llm_layer_of(name);
    if (layer >= 0) llm_layers = std::max<int64_t>(llm_layers, layer + 1);
    if (is_qlinear(n) && starts_with(name, "vla.llm.")) {
      int8_ops += p.nodes()[i].cost.flops;
      if (layer == 0) int8_ops_layer0 += p.nodes()[i].cost.flops;
      if (!qgemm_seen && !p.nodes()[i].variants.empty()) {
        qgemm_variant = p.nodes()[i].variants[0];
        qgemm_seen = variant_level(qgemm_variant, &qgemm_level);
      }
    }
    if (starts_with(name, "vla.vision.")) {
      clip_flops += p.nodes()[i].cost.flops;
      clip_int8 = clip_int8 || is_qlinear(n);
      if (!gemm_seen && n.op == "linear") {
        for (const std::string& v : p.nodes()[i].variants)
          if (starts_with(v, "gemm_f32") && variant_level(v, &gemm_level)) gemm_seen = true;
      }
    }
  }
  const int64_t views =
      static_cast<int64_t>(s->model().get_string_array("diffvla_pp.vla.cameras").size());
  const Peak int8_peak = int8_peak_of(qgemm_level);
  const Peak fp32_peak = fp32_peak_of(gemm_level);
  // Probed here, in the same process and run as the cycle, on the same thread count.
  const double int8_peak_gops = measured_peak(int8_peak, threads);
  const double fp32_peak_gflops = measured_peak(fp32_peak, threads);

  std::vector<double> node_sum(n_nodes, 0.0);
  double total_ms = 0;
  for (auto _ : state) {
    s->run();
    const std::vector<double>& t = s->node_ms();
    for (size_t i = 0; i < n_nodes && i < t.size(); ++i) node_sum[i] += t[i];
    total_ms += s->last_run_ms();
  }
  const double iters = static_cast<double>(state.iterations());
  std::vector<double> node_mean(n_nodes);
  for (size_t i = 0; i < n_nodes; ++i) node_mean[i] = node_sum[i] / iters;

  // Per stage, as the CLI reports them.
  std::map<std::string, double> stage_ms;
  for (const StageTime& st : stage_times(*s, node_mean)) stage_ms[st.stage] += st.ms;
  // Finer: the VLA views' preprocessing, the LLM layers, the quantised GEMMs.
  double vla_pre_ms = 0, qgemm_ms = 0;
  std::vector<double> layer_ms(static_cast<size_t>(llm_layers), 0.0);
  for (size_t i = 0; i < n_nodes; ++i) {
    const std::string name = base_name(nodes[i].name);
    if (starts_with(name, "vla.preprocess")) vla_pre_ms += node_mean[i];
    const int layer = llm_layer_of(name);
    if (layer >= 0) layer_ms[static_cast<size_t>(layer)] += node_mean[i];
    if (is_qlinear(nodes[i]) && starts_with(name, "vla.llm.")) qgemm_ms += node_mean[i];
  }

  auto& c = state.counters;
  c["cycle_ms"] = total_ms / iters;
  double e2e_ms = 0;
  for (const auto& [stage, ms] : stage_ms) {
    c[stage + "_ms"] = ms;
    if (!starts_with(stage, "vla_") && stage != "arbiter" && stage != "preprocess") e2e_ms += ms;
  }
  if (!vla_only) c["e2e_stages_ms"] = e2e_ms;  // E2E stages other than preprocessing
  c["vla_preprocess_ms"] = vla_pre_ms;
  const double vision_ms = stage_ms["vla_vision"];
  const double prefill_ms = stage_ms["vla_llm"];
  c["views"] = static_cast<double>(views);
  c["clip_per_view_ms"] = views > 0 ? vision_ms / static_cast<double>(views) : 0.0;
  if (vision_ms > 0 && fp32_peak_gflops > 0) {
    // Operations of the tower (its linears int8 or fp32, attention and norms fp32) per second,
    // against the peak of what its linears run on.
    c["clip_GFLOP/s"] = clip_flops / (vision_ms * 1e-3) * 1e-9;
    if (clip_int8) {
      c["pct_int8_peak_clip"] = 100.0 * clip_flops / (vision_ms * 1e-3) * 1e-9 / int8_peak_gops;
    } else {
      c["pct_fp32_peak_clip"] = 100.0 * clip_flops / (vision_ms * 1e-3) * 1e-9 / fp32_peak_gflops;
    }
    c["fp32_peak_GFLOP/s"] = fp32_peak_gflops;
  }
  c["seq_len"] = static_cast<double>(seq_len);
  c["llm_layers"] = static_cast<double>(llm_layers);
  c["prefill_ms"] = prefill_ms;
  if (prefill_ms > 0) c["prefill_tok/s"] = static_cast<double>(seq_len) / (prefill_ms * 1e-3);
  if (llm_layers > 0) {
    const double l0 = layer_ms[0];
    c["llm_layer0_ms"] = l0;
    if (l0 > 0) c["llm_layer0_tok/s"] = static_cast<double>(seq_len) / (l0 * 1e-3);
    if (llm_layers > 1) {
      double sum = 0;
      for (int64_t i = 0; i + 1 < llm_layers; ++i) sum += layer_ms[static_cast<size_t>(i)];
      c["llm_layer_mean_ms"] = sum / static_cast<double>(llm_layers - 1);
      c["llm_layer_last_ms"] = layer_ms.back();
    }
    c["llm_qgemm_ms"] = qgemm_ms;
    c["llm_int8_GOP"] = int8_ops * 1e-9;
    if (int8_peak_gops > 0) {
      c["int8_peak_GOP/s"] = int8_peak_gops;
      auto pct = [&](double ops, double ms) {
        return ms > 0 ? 100.0 * ops / (ms * 1e-3) * 1e-9 / int8_peak_gops : 0.0;
      };
      c["pct_int8_peak_prefill"] = pct(int8_ops, prefill_ms);
      c["pct_int8_peak_layer0"] = pct(int8_ops_layer0, l0);
      c["pct_int8_peak_qgemm"] = pct(int8_ops, qgemm_ms);
    }
    if (prefill_ms > 0) c["prefill_int8_GOP/s"] = int8_ops / (prefill_ms * 1e-3) * 1e-9;
  }
  // Memory, in bytes (binary prefixes in the table; exact in the JSON).
  auto bytes = [&](const char* name, double v) {
    c[name] = benchmark::Counter(v, benchmark::Counter::kDefaults, benchmark::Counter::kIs1024);
  };
  bytes("arena_B", static_cast<double>(p.arena_bytes()));
  bytes("arena_lower_bound_B", static_cast<double>(p.arena_lower_bound()));
  // K/V tensors of every layer summed (only one layer's are live at a time; the arena reuses them).
  bytes("kv_all_layers_B", static_cast<double>(p.category_bytes("kv")));
  bytes("kv_peak_live_B", static_cast<double>(p.category_peak_bytes("kv")));
  bytes("constants_B", static_cast<double>(p.constant_bytes()));
  bytes("weights_mapped_B", static_cast<double>(p.weight_bytes()));
  bytes("file_B", static_cast<double>(s->model().file_size()));
  bytes("budget_B", static_cast<double>(p.options().budget_bytes));
  bytes("budget_need_B", static_cast<double>(p.budget_need()));
  bytes("peak_rss_B", peak_rss_bytes());
  bytes("rss_B", current_rss_bytes());

  const ModelFile& m = s->model();
  std::ostringstream label;
  label << level_name(p.options().level) << " " << profile_name(p.options().profile) << " "
        << (vla_only ? "vla" : "all") << " attn=" << m.get_string("diffvla_pp.vla.llm.attn_weights")
        << " ffn=" << m.get_string("diffvla_pp.vla.llm.ffn_weights") << " qgemm=" << qgemm_variant
        << " int8_peak=" << peak_name(int8_peak) << " scene=" << (have_scene ? "yes" : "random")
        << " budget=" << (p.options().budget_bytes ? format_bytes(p.options().budget_bytes) : "none")
        << " memory=" << p.memory_strategy();
  state.SetLabel(label.str());
}

void BM_vla_model_unset(benchmark::State& state) {
  for (auto _ : state) {
  }
  state.SkipWithError(
      "DVR_BENCH_VLA_MODEL is not set: run bench/vla_full.sh (full size), or export a model, e.g. "
      "PYTHONPATH=weights/python python3 -m dvr_model export --config tiny --branches e2e,vla "
      "--seed 1 --llm-weights q4_0 --out /tmp/vla_tiny.dvr, and set DVR_BENCH_VLA_MODEL (and "
      "optionally DVR_BENCH_VLA_SCENE, e.g. tests/golden/e2e_tiny/scene)");
}

std::vector<int> thread_counts() {
  std::vector<int> out;
  std::stringstream ss(env_or("DVR_BENCH_VLA_THREADS", "2,1"));
  std::string item;
  while (std::getline(ss, item, ','))
    if (std::atoi(item.c_str()) > 0) out.push_back(std::atoi(item.c_str()));
  if (out.empty()) out = {2, 1};
  return out;
}

const bool registered = [] {
  if (!env("DVR_BENCH_VLA_MODEL")) {
    benchmark::RegisterBenchmark("BM_vla_model/unset", BM_vla_model_unset)->Iterations(1);
    return true;
  }
  std::string weights = "model";
  try {
    const ModelFile& m = *shared_model();
    if (m.find_meta("diffvla_pp.vla.llm.ffn_weights")) {
      const std::string a = m.get_string("diffvla_pp.vla.llm.attn_weights");
      const std::string f = m.get_string("diffvla_pp.vla.llm.ffn_weights");
      weights = a == f ? a : a + "+" + f;
    }
    weights = m.get_string("diffvla_pp.config") + "/" + weights;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_vla: %s: %s\n", env("DVR_BENCH_VLA_MODEL"), e.what());
  }
  const std::string name = "BM_vla_model/" + weights + "/" + (branches_vla_only() ? "vla" : "all");
  auto* b = benchmark::RegisterBenchmark(name.c_str(), BM_vla_model);
  for (int t : thread_counts()) b->Arg(t);
  b->ArgName("threads")->Iterations(1)->Unit(benchmark::kMillisecond)->UseRealTime();
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
