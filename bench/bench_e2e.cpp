// The E2E branch end to end (graph/builders/e2e.cpp) on synthetic models (runtime/model_gen.cpp):
// one planning cycle per iteration at the host's best level, 1 and 2 threads. Counters: GFLOP/s of
// the plan's arithmetic and the share of the cycle each stage takes (from the session's per-node
// timings). Kernels the branch adds, alone: the VoVNet eSE gate and average pool (preprocessing is
// bench_image's).
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "kernels/broadcast/broadcast.h"
#include "kernels/pool/pool.h"
#include "kernels/registry.h"
#include "runtime/model_gen.h"
#include "runtime/planning_result.h"
#include "runtime/scene.h"
#include "runtime/session.h"

namespace dvr::bench {
namespace {

// Synthetic model files, written on first use and removed when the process ends.
class ModelFiles {
 public:
  ~ModelFiles() {
    for (const auto& entry : paths_) std::remove(entry.second.c_str());
  }
  const std::string& path(const std::string& config) {
    auto it = paths_.find(config);
    if (it == paths_.end()) {
      const std::string p = "/tmp/bench_" + config + "_" + std::to_string(::getpid()) + ".dvr";
      generate_model(config, p, 3);
      it = paths_.emplace(config, p).first;
    }
    return it->second;
  }

 private:
  std::map<std::string, std::string> paths_;
};

const std::string& model_path(const std::string& config) {
  static ModelFiles files;
  return files.path(config);
}

void fill_inputs(Session& s) {
  SplitMix64 rng(5);
  for (const std::string& name : s.input_names()) {
    TensorRef r = s.input(name);
    if (r.desc->dtype == DType::u8) {
      uint8_t* p = static_cast<uint8_t*>(r.data);
      for (int64_t i = 0; i < r.numel(); ++i) p[i] = static_cast<uint8_t>(rng.next() >> 56);
    } else {
      for (int64_t i = 0; i < r.numel(); ++i) r.f32()[i] = rng.uniform(-1.0f, 1.0f);
    }
  }
}

// One cycle per benchmark iteration; adds each runtime stage's milliseconds (the names diffvla run
// reports) to stage_ms and returns the cycles' total.
double timed_cycles(benchmark::State& state, Session& s, std::map<std::string, double>* stage_ms) {
  double total_ms = 0;
  for (auto _ : state) {
    s.run();
    for (const StageTime& st : stage_times(s, s.node_ms())) (*stage_ms)[st.stage] += st.ms;
    total_ms += s.last_run_ms();
  }
  return total_ms;
}

void BM_e2e_cycle(benchmark::State& state, const std::string& config) {
  const int threads = static_cast<int>(state.range(0));
  auto s = Session::load(model_path(config));
  SessionOptions o;
  o.threads = threads;
  o.profiling = true;
  s->compile(o);
  fill_inputs(*s);
  s->run();
  std::map<std::string, double> stage_ms;
  const double total_ms = timed_cycles(state, *s, &stage_ms);
  const double flops = s->plan().total_flops();
  state.counters["GFLOP/s"] = benchmark::Counter(
      flops * static_cast<double>(state.iterations()) * 1e-9, benchmark::Counter::kIsRate);
  state.counters["GFLOP"] = flops * 1e-9;
  state.counters["arena_MiB"] = static_cast<double>(s->plan().arena_bytes()) / (1 << 20);
  for (const auto& [stage, ms] : stage_ms) state.counters["pct_" + stage] = 100.0 * ms / total_ms;
  state.SetLabel(std::string(level_name(s->plan().options().level)));
}

// An exported model on a scene folder (bench/e2e_full.sh exports the full-size model and renders
// its sample scene): one cycle per iteration, per-stage milliseconds, the arena against its lower
// bound. Registered when DVR_BENCH_E2E_MODEL and DVR_BENCH_E2E_SCENE are set.
void BM_e2e_model(benchmark::State& state, Profile profile) {
  const int threads = static_cast<int>(state.range(0));
  const std::string model = std::getenv("DVR_BENCH_E2E_MODEL");
  auto s = Session::load(model);
  const Scene scene = load_scene(std::getenv("DVR_BENCH_E2E_SCENE"), model_cameras(s->model()));
  SessionOptions o;
  o.threads = threads;
  o.profile = profile;
  o.profiling = true;
  o.calibration = scene.calibration;
  s->compile(o);
  bind_scene(*s, scene);
  s->run();
  std::map<std::string, double> stage_ms;
  const double total_ms = timed_cycles(state, *s, &stage_ms);
  const double n = static_cast<double>(state.iterations());
  const Plan& p = s->plan();
  state.counters["GFLOP/s"] =
      benchmark::Counter(p.total_flops() * n * 1e-9, benchmark::Counter::kIsRate);
  state.counters["cycle_ms"] = total_ms / n;
  for (const auto& [stage, ms] : stage_ms) state.counters[stage + "_ms"] = ms / n;
  state.counters["arena_MiB"] = static_cast<double>(p.arena_bytes()) / (1 << 20);
  state.counters["lower_bound_MiB"] = static_cast<double>(p.arena_lower_bound()) / (1 << 20);
  state.counters["weights_MiB"] = static_cast<double>(p.weight_bytes()) / (1 << 20);
  state.SetLabel(std::string(level_name(p.options().level)) + " " + profile_name(profile));
}

// The eSE pieces of a VoVNet block at full-size shapes (stage 1: 64 x 176 x 256, stage 4:
// 16 x 44 x 1024): GB/s of the bytes each kernel must move and % of the measured bandwidth.
struct MapShape {
  int64_t H, W, C;
};

void BM_global_avg_pool(benchmark::State& state, const KernelVariant* v, MapShape m) {
  const int threads = static_cast<int>(state.range(0));
  std::vector<float> x(static_cast<size_t>(m.H * m.W * m.C), 0.5f), y(static_cast<size_t>(m.C));
  const GlobalAvgPoolArgs a{1, m.H * m.W, m.C, x.data(), y.data()};
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { v->as<GlobalAvgPoolFn>()(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, static_cast<double>(x.size() * 4), "GB/s", Peak::mem_bandwidth, threads);
}

void BM_channel_gate(benchmark::State& state, const KernelVariant* v, MapShape m) {
  const int threads = static_cast<int>(state.range(0));
  std::vector<float> x(static_cast<size_t>(m.H * m.W * m.C), 0.5f), r(x.size(), 0.25f);
  std::vector<float> g(static_cast<size_t>(m.C), 1.0f), y(x.size());
  const ChannelGateArgs a{1, m.H * m.W, m.C, x.data(), g.data(), r.data(), y.data()};
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { v->as<ChannelGateFn>()(a, ts); });
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, static_cast<double>(x.size() * 12), "GB/s", Peak::mem_bandwidth,
                    threads);
}

const bool registered = [] {
  for (const char* config : {"e2e-tiny-synthetic", "e2e-medium-synthetic"})
    benchmark::RegisterBenchmark((std::string("BM_e2e_cycle/") + config).c_str(), BM_e2e_cycle,
                                 std::string(config))
        ->Arg(1)
        ->Arg(2)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  if (std::getenv("DVR_BENCH_E2E_MODEL") && std::getenv("DVR_BENCH_E2E_SCENE")) {
    for (Profile profile : {Profile::exact, Profile::fast})
      benchmark::RegisterBenchmark((std::string("BM_e2e_model/") + profile_name(profile)).c_str(),
                                   BM_e2e_model, profile)
          ->Arg(1)
          ->Arg(2)
          ->Unit(benchmark::kMillisecond)
          ->UseRealTime()
          ->MinTime(2.0);
  }
  static const std::vector<KernelVariant> pools = host_exact_variants("global_avg_pool");
  static const std::vector<KernelVariant> gates = host_exact_variants("channel_gate");
  for (const MapShape m : {MapShape{64, 176, 256}, MapShape{16, 44, 1024}}) {
    const std::string shape =
        std::to_string(m.H) + "x" + std::to_string(m.W) + "x" + std::to_string(m.C);
    for (const KernelVariant& v : pools)
      benchmark::RegisterBenchmark(("BM_global_avg_pool/" + shape + "/" + v.name).c_str(),
                                   BM_global_avg_pool, &v, m)
          ->Arg(1)
          ->Arg(2)
          ->UseRealTime();
    for (const KernelVariant& v : gates)
      benchmark::RegisterBenchmark(("BM_channel_gate/" + shape + "/" + v.name).c_str(),
                                   BM_channel_gate, &v, m)
          ->Arg(1)
          ->Arg(2)
          ->UseRealTime();
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
