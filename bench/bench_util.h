#pragma once
// Shared benchmark support: measured machine peaks (probed once per process, in the same run as the
// kernels they normalise), counters as fractions of those peaks, and a parallel-region runner.
#include <benchmark/benchmark.h>

#include <functional>

#include "kernels/core/slice.h"

namespace dvr::bench {

enum class Peak {
  fp32_avx2,          // GFLOP/s, 256-bit FMA
  fp32_avx512,        // GFLOP/s, 512-bit FMA
  fp32_neon,          // GFLOP/s, 128-bit FMLA
  int8_avx2_maddubs,  // GOP/s (1 multiply-add = 2 ops), vpmaddubsw + vpmaddwd
  int8_avx_vnni,      // GOP/s, 256-bit vpdpbusd
  int8_avx512_vnni,   // GOP/s, 512-bit vpdpbusd
  int8_neon_sdot,     // GOP/s, SDOT
  mem_bandwidth,      // GB/s, STREAM-style triad over buffers much larger than the caches
};

const char* peak_name(Peak p);
// True when this machine can run the probe.
bool peak_available(Peak p);
// Measured peak for `threads` threads; probed on first use and cached for the process.
double measured_peak(Peak p, int threads);

// Runs fn(ThreadSlice) on `threads` OpenMP threads (one parallel region).
void run_parallel(int threads, const std::function<void(dvr::ThreadSlice)>& fn);

// Sets rate counters for `work_per_iter` units (FLOPs, ops or bytes) per iteration: a rate counter
// named `unit` (e.g. "GFLOP/s") and "pct_<peak>" = rate / measured peak * 100.
void set_rate_counters(benchmark::State& state, double work_per_iter, const char* unit, Peak peak,
                       int threads);

}  // namespace dvr::bench
