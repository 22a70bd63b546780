// Reports every peak this machine can run, at 1 and 2 threads, as measured by bench_util's probes.
// The probe itself is the measurement; each benchmark runs it once and reports the value.
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "bench/peak_probes.h"
#include "kernels/core/cpu_features.h"

namespace dvr::bench {
namespace {

void BM_Peak(benchmark::State& state, Peak p) {
  const int threads = static_cast<int>(state.range(0));
  double value = 0;
  for (auto _ : state) {
    value = measured_peak(p, threads);
    benchmark::DoNotOptimize(value);
  }
  state.counters[peak_unit(p)] = value;
  state.counters["threads"] = threads;
}

// The qgemm tile ceilings: the rate each tile's instruction mix reaches on L1-resident data, as
// a share of the int8 peak of the instructions it uses (bench/peak_probes.h).
struct Ceiling {
  const char* name;
  double (*probe)(int64_t iters);
  Level level;
  Peak peak;
};

void BM_Ceiling(benchmark::State& state, Ceiling c) {
  const int threads = static_cast<int>(state.range(0));
  double value = 0;
  for (auto _ : state) {
    value = measured_probe_rate(c.probe, threads);
    benchmark::DoNotOptimize(value);
  }
  state.counters["GOP/s"] = value;
  state.counters[std::string("pct_") + peak_name(c.peak)] =
      100.0 * value / measured_peak(c.peak, threads);
  state.counters["threads"] = threads;
}

std::vector<Ceiling> ceilings() {
#if defined(__x86_64__)
  return {{"q8_0_tile_avx2_maddubs", probe::q8_0_tile_avx2_maddubs, Level::avx2,
           Peak::int8_avx2_maddubs},
          {"q8_0_tile_avx_vnni", probe::q8_0_tile_avx_vnni, Level::avx2_vnni, Peak::int8_avx_vnni},
          {"q8_0_tile_avx512", probe::q8_0_tile_avx512, Level::avx512, Peak::int8_avx512_vnni},
          {"q4_0_tile_avx512", probe::q4_0_tile_avx512, Level::avx512, Peak::int8_avx512_vnni}};
#else
  return {};
#endif
}

// One measurement per run, at 1 and 2 threads.
void once_at_1_and_2_threads(benchmark::internal::Benchmark* b) {
  b->ArgName("threads")->Arg(1)->Arg(2)->Iterations(1)->UseRealTime()->Unit(
      benchmark::kMillisecond);
}

const bool registered = [] {
  for (Peak p : kAllPeaks) {
    if (!peak_available(p)) continue;
    once_at_1_and_2_threads(
        benchmark::RegisterBenchmark((std::string("BM_Peak/") + peak_name(p)).c_str(), BM_Peak, p));
  }
  for (const Ceiling& c : ceilings()) {
    if (!supports_level(host_cpu_features(), c.level)) continue;
    once_at_1_and_2_threads(
        benchmark::RegisterBenchmark((std::string("BM_Ceiling/") + c.name).c_str(), BM_Ceiling, c));
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
