// Reports every peak this machine can run, at 1 and 2 threads, as measured by bench_util's probes.
// The probe itself is the measurement; each benchmark runs it once and reports the value.
#include <string>

#include "bench/bench_util.h"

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

const bool registered = [] {
  for (Peak p : kAllPeaks) {
    if (!peak_available(p)) continue;
    benchmark::RegisterBenchmark((std::string("BM_Peak/") + peak_name(p)).c_str(), BM_Peak, p)
        ->ArgName("threads")
        ->Arg(1)
        ->Arg(2)
        ->Iterations(1)
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
