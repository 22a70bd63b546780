// diffvla: the command-line tool. Subcommands: inspect, plan, gen, run, cpu.
#include <omp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "graph/json.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "kernels/registry.h"
#include "runtime/build_info.h"
#include "runtime/cli/args.h"
#include "runtime/cli/options.h"
#include "runtime/latency.h"
#include "runtime/model_gen.h"
#include "runtime/planner.h"
#include "runtime/planning_result.h"
#include "runtime/scene.h"
#include "runtime/session.h"
#include "runtime/viz.h"
#include "weights/gguf_layout.h"

namespace dvr {
namespace {

void warn_oversubscription(const SessionOptions& so) {
  const int cores = usable_cores();
  if (so.threads > cores)
    std::fprintf(stderr,
                 "diffvla: warning: --threads %d exceeds the %d cores this process may run on; "
                 "cycles will wait for descheduled threads\n",
                 so.threads, cores);
}

std::string meta_value_str(const MetaValue& v) {
  using K = MetaValue::Kind;
  char buf[64];
  switch (v.kind) {
    case K::string: return "\"" + v.s + "\"";
    case K::f32:
    case K::f64: std::snprintf(buf, sizeof buf, "%.9g", v.f); return buf;
    case K::boolean: return v.i ? "true" : "false";
    case K::array: {
      std::string s = "[";
      size_t n = 0;
      const size_t shown = 8;
      if (v.elem == K::string) {
        n = v.strings.size();
        for (size_t i = 0; i < std::min(n, shown); ++i) s += (i ? ", \"" : "\"") + v.strings[i] + "\"";
      } else if (v.elem == K::f32 || v.elem == K::f64) {
        n = v.floats.size();
        for (size_t i = 0; i < std::min(n, shown); ++i) {
          std::snprintf(buf, sizeof buf, "%s%.6g", i ? ", " : "", v.floats[i]);
          s += buf;
        }
      } else {
        n = v.ints.size();
        for (size_t i = 0; i < std::min(n, shown); ++i) s += (i ? ", " : "") + std::to_string(v.ints[i]);
      }
      if (n > shown) s += ", ... (" + std::to_string(n) + " values)";
      return s + "]";
    }
    case K::u64: return std::to_string(v.u);
    default: return std::to_string(v.i);
  }
}

int cmd_inspect(const std::vector<std::string>& argv) {
  const Args a = parse_command("inspect", argv);
  if (a.positional().size() != 1) throw UsageError{"inspect takes one model file"};
  OpenOptions oo;
  oo.verify_checksums = false;  // checked tensor by tensor below, so every mismatch is listed
  auto m = ModelFile::open(a.positional()[0], oo);
  std::printf("file      %s\nsize      %s (%" PRIu64 " bytes)\nformat    GGUF v%u, model format version %" PRId64
              "\nmetadata  checksum ok (crc32 %08x over the header, every key and the tensor directory)\n",
              m->path().c_str(), format_bytes(m->file_size()).c_str(), m->file_size(), m->gguf_version(),
              m->get_int("dvr.format_version"), m->metadata_crc32());
  std::printf("\nmetadata (%zu keys)\n", m->metadata().size());
  for (const auto& kv : m->metadata()) {
    // The per-tensor directory is shown below, the metadata checksum above.
    if (kv.first.rfind("dvr.tensor.", 0) == 0 || kv.first == "dvr.metadata.crc32") continue;
    std::printf("  %-40s %s\n", kv.first.c_str(), meta_value_str(kv.second).c_str());
  }
  std::printf("\ntensors (%zu, %s)\n", m->tensors().size(), format_bytes(m->tensor_bytes()).c_str());
  std::printf("  %-40s %-5s %-18s %-16s %12s %12s  %s\n", "name", "type", "shape", "layout", "bytes",
              "offset", "crc32");
  std::vector<std::string> problems;
  for (const TensorInfo& t : m->tensors()) {
    std::string status = "-";
    if (!a.has("no-verify")) {
      const std::string problem = m->tensor_problem(t);
      if (!problem.empty()) problems.push_back(problem);
      status = problem.empty() ? "ok" : "BAD";
    }
    std::printf("  %-40s %-5s %-18s %-16s %12" PRIu64 " %12" PRIu64 "  %08x %s\n", t.name.c_str(),
                dtype_name(t.dtype), shape_str(t.shape).c_str(), t.layout.c_str(), t.nbytes, t.offset,
                t.crc32, status.c_str());
  }
  if (a.has("no-verify")) {
    std::printf("\ntensor checksums and values not verified (--no-verify)\n");
    return 0;
  }
  if (!problems.empty()) {
    std::printf("\n%zu of %zu tensors fail verification:\n", problems.size(), m->tensors().size());
    for (const std::string& p : problems) std::printf("  %s\n", p.c_str());
    return 1;
  }
  std::printf("\nall %zu tensor checksums ok, every f32/f16 value finite\n", m->tensors().size());
  return 0;
}

int cmd_plan(const std::vector<std::string>& argv) {
  const Args a = parse_command("plan", argv);
  const SessionOptions so = session_options(a);
  warn_oversubscription(so);
  auto s = Session::load(a.positional()[0], !a.has("no-verify"));
  s->compile(so);
  std::fputs(a.has("json") ? s->plan().json().c_str() : s->plan().table().c_str(), stdout);
  return 0;
}

int cmd_gen(const std::vector<std::string>& argv) {
  const Args a = parse_command("gen", argv);
  if (a.has("list")) {
    for (const GenConfig& c : gen_configs()) std::printf("%-12s %s\n", c.name.c_str(), c.description.c_str());
    return 0;
  }
  if (!a.has("config") || !a.has("out")) throw UsageError{"gen needs --config NAME and --out FILE"};
  const uint64_t seed = static_cast<uint64_t>(a.get_int("seed", 1));
  generate_model(a.get("config"), a.get("out"), seed);
  std::printf("wrote %s (config %s, seed %" PRIu64 ")\n", a.get("out").c_str(), a.get("config").c_str(), seed);
  return 0;
}

// Fills every f32 input with seeded uniform values in [-1, 1).
void fill_sample_inputs(Session& s) {
  SplitMix64 rng(12345);
  for (const std::string& name : s.input_names()) {
    TensorRef r = s.input(name);
    float* p = r.f32();
    for (int64_t i = 0; i < r.numel(); ++i) p[i] = rng.uniform(-1.0f, 1.0f);
  }
}

// Runs `cycle(c)` for c = 0 .. repeat-1, each one run of the session `s`, after one warm-up
// cycle(-1) when `warm_up` (timed as the first cycle after compile); returns every cycle's time and
// its stages' times, and fills each node's median time when `node_median_ms` is given.
LatencySamples timed_runs(const Session& s, int repeat, bool warm_up, const std::function<void(int)>& cycle,
                          std::vector<double>* node_median_ms = nullptr) {
  LatencySamples out;
  if (warm_up) {
    cycle(-1);
    out.first_cycle_ms = s.last_run_ms();
  }
  std::vector<std::vector<double>> per_node(s.plan().nodes().size());
  for (int r = 0; r < repeat; ++r) {
    cycle(r);
    if (r == 0 && !warm_up) out.first_cycle_ms = s.last_run_ms();
    out.add(s.last_run_ms(), stage_times(s, s.node_ms()));
    const Session::DeadlineReport& d = s.last_deadline();
    out.deadline_ms = d.deadline_ms;
    out.deadline_overruns += d.overrun ? 1 : 0;
    out.deadline_stops += d.stopped ? 1 : 0;
    for (size_t i = 0; i < per_node.size(); ++i) per_node[i].push_back(s.node_ms()[i]);
  }
  if (node_median_ms) {
    node_median_ms->clear();
    for (const std::vector<double>& v : per_node) node_median_ms->push_back(distribution(v).median);
  }
  return out;
}

void print_distribution_row(const char* name, const Distribution& d) {
  std::printf("  %-14s %9.3f %9.3f %9.3f %9.3f %9.3f %9.3f\n", name, d.min, d.median, d.p90, d.p99, d.p999, d.max);
}

// The latency table: the cycle and each stage, min / median / p90 / p99 / p99.9 / max (ms).
void print_latency(const LatencySamples& l, const char* what) {
  const Distribution c = l.cycle();
  std::printf("\nlatency over %" PRId64 " %s (ms; nearest-rank percentiles):\n", c.samples, what);
  std::printf("  %-14s %9s %9s %9s %9s %9s %9s\n", "", "min", "median", "p90", "p99", "p99.9", "max");
  print_distribution_row("cycle", c);
  for (size_t k = 0; k < l.stages.size(); ++k) print_distribution_row(l.stages[k].c_str(), l.stage(k));
  if (l.deadline_ms > 0)
    std::printf("  deadline %.3f ms: %" PRId64 " of %" PRId64 " timed cycles passed it (%" PRId64 " stopped)\n",
                l.deadline_ms, l.deadline_overruns, c.samples, l.deadline_stops);
  if (l.first_cycle_ms >= 0)
    std::printf("  first cycle after compile %.3f ms (%.2f x the median)\n", l.first_cycle_ms,
                c.median > 0 ? l.first_cycle_ms / c.median : 0.0);
}

void print_plan_summary(const Session& s, const SessionOptions& so, const std::string& model) {
  const Plan& p = s.plan();
  std::printf("model     %s (%s)\n", model.c_str(), s.model().get_string("diffvla_pp.config").c_str());
  std::printf("plan      %zu nodes, %.3f GFLOP, level %s, profile %s, %d threads\n", p.nodes().size(),
              p.total_flops() / 1e9, level_name(p.options().level), profile_name(p.options().profile),
              s.threads());
  std::printf("memory    arena %s (lower bound %s), constants %s, weights mapped %s%s\n",
              format_bytes(p.arena_bytes()).c_str(), format_bytes(p.arena_lower_bound()).c_str(),
              format_bytes(p.constant_bytes()).c_str(), format_bytes(p.weight_bytes()).c_str(),
              so.budget_bytes ? (", budget " + format_bytes(so.budget_bytes)).c_str() : "");
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
  f.close();
  if (!f) throw Error("cannot write " + path);
}

void print_vla_line(const PlanningResult& r) {
  const VlaOutcome& v = r.vla;
  std::printf("vla       rate %s, command %s", v.rate.c_str(), v.command.empty() ? "-" : v.command.c_str());
  if (v.scored && r.vla_available) {
    std::printf(", score %.6f (E2E %.6f)", v.rank_score, r.e2e_score);
    if (!v.sub_scores.empty()) {
      std::printf(", sub-scores");
      for (size_t m = 0; m < v.sub_scores.size() && m < r.metrics.size(); ++m)
        std::printf(" %s %.4f", r.metrics[m].c_str(), v.sub_scores[m]);
    }
  } else if (v.scored) {
    std::printf(", no trajectory offered%s", v.stale ? " (latest result past the staleness limit)" : "");
  }
  std::printf("\n");
  if (v.rate == "asynchronous" && v.pass >= 0)
    std::printf("          result of pass %" PRId64 " on the inputs of cycle %" PRId64
                ": age %.1f ms, pass %.1f ms, ego motion applied dx %.3f m dy %.3f m dyaw %.4f rad%s\n",
                v.pass, v.input_cycle, v.age_ms, v.pass_ms, v.motion[0], v.motion[1], v.motion[2],
                v.stale ? ", stale" : "");
  if (v.available && !v.trajectory.empty()) {
    std::printf("          VLA trajectory:");
    for (const auto& q : v.trajectory) std::printf(" (%.2f, %.2f)", q[0], q[1]);
    std::printf("\n");
  }
}

int run_scene(const Args& a, SessionOptions so, int repeat) {
  if (!a.has("scene")) throw UsageError{"this model plans from camera images: run needs --scene DIR"};
  const std::string model = a.get("model");
  OpenOptions peek;
  peek.verify_checksums = false;  // the planner's load verifies
  std::vector<std::string> cameras;
  std::string drivable_cam;
  {
    auto m = ModelFile::open(model, peek);
    cameras = model_cameras(*m);
    if (model_has_branch(*m, "e2e")) drivable_cam = m->get_string("diffvla_pp.e2e.drivable.camera");
  }
  const Scene scene = load_scene(a.get("scene"), cameras, a.has("scene-mask"));
  so.calibration = scene.calibration;
  if (a.has("scene-mask")) {
    auto it = scene.drivable_masks.find(drivable_cam);
    if (drivable_cam.empty() || it == scene.drivable_masks.end())
      throw Error("--scene-mask: scene " + scene.dir + " has no drivable/" + drivable_cam + ".png");
    so.drivable_mask_size = std::make_pair(it->second.height, it->second.width);
  }
  so.profiling = true;
  const PlannerOptions po = planner_options(a, so);
  auto planner = Planner::create(model, po, !a.has("no-verify"));
  Session& s = planner->cycle();
  print_plan_summary(s, so, model);
  const bool async = planner->vla_rate() == VlaRate::asynchronous;
  if (async) {
    const Plan& v = planner->vla_plan()->plan();
    std::printf("vla plan  %zu nodes, %.3f GFLOP, %d threads, arena %s, constants %s (asynchronous: every %d "
                "cycles at most, staleness limit %.0f ms; cycle plan on %d threads)\n",
                v.nodes().size(), v.total_flops() / 1e9, planner->vla_plan()->threads(),
                format_bytes(v.arena_bytes()).c_str(), format_bytes(v.constant_bytes()).c_str(), po.vla_every,
                po.staleness_ms, s.threads());
  }
  std::printf("scene     %s (%zu cameras, command %s%s)\n", scene.dir.c_str(), scene.images.size(),
              scene.command.c_str(), a.has("scene-mask") ? ", drivable mask from the scene" : "");

  bind_scene(s, scene);
  // The scene is one frame: the ego pose is the same every cycle.
  CycleInfo info;
  std::function<void(int)> cycle = [&](int) { planner->run_cycle(info); };
  if (async) {
    // Real time: cycles start --cycle-ms apart while the VLA passes run beside them.
    const double cycle_ms = option_ms(a, "cycle-ms", 100);
    std::printf("\n%6s %10s %10s  %-6s %s\n", "cycle", "time ms", "cycle ms", "source", "VLA result used");
    const auto t0 = std::chrono::steady_clock::now();
    cycle = [&, t0, cycle_ms](int c) {
      std::this_thread::sleep_until(t0 + std::chrono::duration<double, std::milli>(c * cycle_ms));
      info.time_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      planner->run_cycle(info);
      const VlaUsage& u = planner->last_vla_usage();
      const PlanningResult cr = planner->read_result();
      char used[160];
      if (u.available)
        std::snprintf(used, sizeof used, "pass %" PRId64 " (inputs of cycle %" PRId64 ", age %.1f ms)", u.pass,
                      u.input_cycle, u.age_ms);
      else
        std::snprintf(used, sizeof used, "%s", u.stale ? "stale: ignored" : "none yet");
      std::printf("%6d %10.1f %10.3f  %-6s %s%s\n", c, info.time_ms, s.last_run_ms(), cr.source.c_str(), used,
                  u.pass_running ? ", a pass is running" : "");
    };
  }
  const LatencySamples latency = timed_runs(s, repeat, /*warm_up=*/!async, cycle);
  const PlanningResult r = planner->read_result();

  if (!r.ok())
    std::printf("\ncycle     FAILED (%s): %s\n", cycle_status_name(r.status), r.status_reason.c_str());
  else if (r.source == "vla")
    std::printf("\nchosen    the VLA trajectory, score %.6f\n", r.chosen_score);
  else
    std::printf("\nchosen    #%d from %s, score %.6f\n", r.chosen_index, r.source.c_str(), r.chosen_score);
  if (r.deadline_overrun)
    std::printf("deadline  passed in stage %s (node %s), %.3f ms over\n", r.overrun_stage.c_str(),
                r.overrun_node.c_str(), r.overrun_ms);
  if (r.status != CycleStatus::invalid_input && r.status != CycleStatus::deadline_exceeded) {
    std::printf("arbiter   %s\n", r.arbiter_reason.c_str());
    print_vla_line(r);
  }
  if (r.ok()) std::printf("trajectory (x m, y m, heading rad) at 0.5 s steps:\n");
  for (size_t p = 0; p < r.trajectory.size(); ++p)
    std::printf("  t=%.1f  %8.3f %8.3f %8.4f\n", 0.5 * static_cast<double>(p + 1), r.trajectory[p][0],
                r.trajectory[p][1], r.trajectory[p][2]);
  if (r.candidates > 0) {
    std::printf("filter    %d kept, %d dropped%s; %d of %d candidates valid, %d judged by the filter\n",
                r.kept, r.dropped, r.all_dropped ? " (every candidate would be dropped: none was)" : "",
                r.valid, r.candidates, r.informative);
  }
  if (!r.topk.empty()) {
    std::printf("\ntop %zu E2E candidates\n  %6s %9s", r.topk.size(), "index", "score");
    for (const std::string& met : r.metrics) std::printf(" %7s", met.c_str());
    std::printf("  kept\n");
    for (const Candidate& c : r.topk) {
      std::printf("  %6d %9.5f", c.index, c.rank_score);
      for (float v : c.sub_scores) std::printf(" %7.4f", v);
      std::printf("  %s\n", c.kept ? "yes" : "no");
    }
  }
  print_latency(latency, async ? "cycles (the VLA pass runs beside them)" : "timed runs after a warm-up");
  if (a.has("json")) {
    write_text(a.get("json"), planning_result_json(s, r, latency));
    std::printf("wrote %s\n", a.get("json").c_str());
  }
  if (a.has("samples")) {
    write_text(a.get("samples"), latency.csv());
    std::printf("wrote %s\n", a.get("samples").c_str());
  }
  if (a.has("viz") && r.ok()) {
    write_visualization(a.get("viz"), s, scene, r);
    std::printf("wrote %s\n", a.get("viz").c_str());
  } else if (a.has("viz")) {
    std::printf("%s not written: the cycle has no plan to show\n", a.get("viz").c_str());
  }
  return r.ok() ? 0 : kFailedCycleExitCode;
}

// Synthetic graphs (diffvla gen configs): seeded inputs, output digests and per-node timings.
int run_synthetic(const Args& a, SessionOptions so, int repeat) {
  auto s = Session::load(a.get("model"), !a.has("no-verify"));
  so.profiling = true;
  s->compile(so);
  const Plan& p = s->plan();
  print_plan_summary(*s, so, a.get("model"));
  fill_sample_inputs(*s);
  std::vector<double> node_ms;
  const LatencySamples latency = timed_runs(*s, repeat, /*warm_up=*/true, [&](int) { s->run(); }, &node_ms);
  const double median = latency.cycle().median;

  JsonWriter j;
  j.begin_object().key("model").value(a.get("model")).key("level").value(level_name(p.options().level));
  j.key("profile").value(profile_name(p.options().profile)).key("threads").value(s->threads());
  j.key("arena_bytes").value(p.arena_bytes()).key("arena_lower_bound_bytes").value(p.arena_lower_bound());
  j.key("outputs").begin_array();
  std::printf("\nresults\n");
  for (const std::string& name : s->output_names()) {
    const TensorRef o = s->output(name);
    const float* v = o.f32();
    double sum = 0;
    for (int64_t i = 0; i < o.numel(); ++i) sum += v[i];
    const uint64_t digest = fnv1a64(o.data, o.nbytes());
    std::printf("  %s %s  mean %.6g  fnv1a64 %016" PRIx64 "\n  first values:", name.c_str(),
                shape_str(o.desc->shape).c_str(), sum / static_cast<double>(o.numel()), digest);
    for (int64_t i = 0; i < std::min<int64_t>(8, o.numel()); ++i) std::printf(" %.6f", v[i]);
    std::printf("\n");
    char hex[17];
    std::snprintf(hex, sizeof hex, "%016" PRIx64, digest);
    j.begin_object().key("name").value(name).key("fnv1a64").value(hex);
    j.key("mean").value(sum / static_cast<double>(o.numel())).end_object();
  }
  j.end_array();
  print_latency(latency, "timed runs after a warm-up");
  std::printf("  %.2f GFLOP/s at the median\n\n", p.total_flops() / (median * 1e6));
  std::printf("  %-28s %-10s %10s %10s  %s\n", "node", "op", "median ms", "GFLOP/s", "kernel");
  write_latency_json(j, latency);
  j.key("nodes").begin_array();
  for (size_t i = 0; i < node_ms.size(); ++i) {
    const Node& n = p.graph().nodes()[i];
    std::printf("  %-28.28s %-10.10s %10.4f %10.2f  %s\n", n.name.c_str(), n.op.c_str(), node_ms[i],
                node_ms[i] > 0 ? p.nodes()[i].cost.flops / (node_ms[i] * 1e6) : 0.0,
                p.nodes()[i].variants.empty() ? "-" : p.nodes()[i].variants[0].c_str());
    j.begin_object().key("name").value(n.name).key("median_ms").value(node_ms[i]).end_object();
  }
  j.end_array();
  write_provenance_json(j, *s);
  j.end_object();
  if (a.has("json")) {
    write_text(a.get("json"), j.str() + "\n");
    std::printf("\nwrote %s\n", a.get("json").c_str());
  }
  if (a.has("samples")) {
    write_text(a.get("samples"), latency.csv());
    std::printf("wrote %s\n", a.get("samples").c_str());
  }
  return 0;
}

// Output files are checked before any work, so a bad path does not cost a whole run.
void check_output_path(const std::string& option, const std::string& path) {
  struct stat st{};
  if (stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode))
    throw Error("--" + option + " " + path + ": is a directory");
  const size_t slash = path.rfind('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  if (stat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
    throw Error("--" + option + " " + path + ": the folder " + dir + " does not exist");
  if (access(dir.c_str(), W_OK) != 0)
    throw Error("--" + option + " " + path + ": the folder " + dir + " is not writable");
}

int cmd_run(const std::vector<std::string>& argv) {
  const Args a = parse_command("run", argv);
  const int repeat = a.get_int("repeat", 5);
  const SessionOptions so = session_options(a);
  if (a.has("viz") && !pictures_available()) throw Error(kNoPicturesMessage);
  for (const char* out : {"json", "viz", "samples"})
    if (a.has(out)) check_output_path(out, a.get(out));
  warn_oversubscription(so);
  // Peek at the graph kind without verifying checksums twice: the session load verifies.
  OpenOptions peek;
  peek.verify_checksums = false;
  const std::string kind = ModelFile::open(a.get("model"), peek)->get_string("diffvla_pp.graph");
  if (kind == "diffvla_pp") return run_scene(a, so, repeat);
  if (a.has("scene") || a.has("viz") || a.has("scene-mask") || a.has("vla"))
    throw UsageError{"--scene, --viz, --scene-mask and --vla need a DiffVLA++ model (this one is '" + kind + "')"};
  return run_synthetic(a, so, repeat);
}

int cmd_cpu() {
  const CpuFeatures& f = host_cpu_features();
  std::printf("%s\nlevels this machine runs:", describe_cpu(f).c_str());
  for (int i = 0; i < kLevelCount; ++i) {
    const Level l = static_cast<Level>(i);
    if (supports_level(f, l)) std::printf(" %s", level_name(l));
  }
  std::printf("\ncores: %d\n", omp_get_num_procs());
  return 0;
}

// The build: version, git revision, compiler, flags, the ISA levels of the kernels compiled in
// (those this machine runs are marked), the model format and whether pictures are drawn.
int print_version() {
  const BuildInfo& b = build_info();
  std::printf("diffvla %s\nrevision  %s\ncompiler  %s\nflags     %s\nlevels   ", b.version, b.revision, b.compiler,
              b.flags);
  const CpuFeatures& f = host_cpu_features();
  for (int i = 0; i < kLevelCount; ++i) {
    const Level l = static_cast<Level>(i);
    bool compiled = false;
    for (const KernelVariant& v : all_kernel_variants()) compiled = compiled || v.level == l;
    if (compiled) std::printf(" %s%s", level_name(l), supports_level(f, l) ? "" : " (not on this CPU)");
  }
  std::printf("\nmodel format version %u\npictures  %s\n", static_cast<unsigned>(gguf::kFormatVersion),
              pictures_available() ? "yes (OpenCV)" : "no (built without OpenCV)");
  return 0;
}

}  // namespace
}  // namespace dvr

int main(int argc, char** argv) {
  using namespace dvr;
  const std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty()) {
    std::fputs(tool_usage().c_str(), stderr);
    return 2;
  }
  const std::string& cmd = args[0];
  if (cmd == "--help" || cmd == "-h") {
    std::fputs(tool_usage().c_str(), stdout);
    return 0;
  }
  if (cmd == "--version") return print_version();
  if (cmd == "help") {
    if (args.size() == 1) {
      std::fputs(tool_usage().c_str(), stdout);
      return 0;
    }
    const CommandSpec* c = args.size() == 2 ? find_command(args[1]) : nullptr;
    if (!c) {
      std::fprintf(stderr, "diffvla: help takes one command name%s\n\n%s",
                   args.size() == 2 ? (" (unknown command '" + args[1] + "')").c_str() : "", tool_usage().c_str());
      return 2;
    }
    std::fputs(command_usage(*c).c_str(), stdout);
    return 0;
  }
  const CommandSpec* spec = find_command(cmd);
  const std::vector<std::string> rest(args.begin() + 1, args.end());
  for (const std::string& arg : rest) {
    if (spec && (arg == "--help" || arg == "-h")) {
      std::fputs(command_usage(*spec).c_str(), stdout);
      return 0;
    }
  }
  try {
    check_command_line(args);
    if (cmd == "inspect") return cmd_inspect(rest);
    if (cmd == "plan") return cmd_plan(rest);
    if (cmd == "gen") return cmd_gen(rest);
    if (cmd == "run") return cmd_run(rest);
    if (cmd == "cpu") return cmd_cpu();
    throw UsageError{"unknown command '" + cmd + "'"};
  } catch (const UsageError& e) {
    const std::string usage = spec ? command_usage(*spec) : tool_usage();
    std::fprintf(stderr, "diffvla: %s\n\n%s", e.message.c_str(), usage.c_str());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "diffvla: error: %s\n", e.what());
    return 1;
  }
}
