#pragma once
// Shared benchmark support: measured machine peaks (probed once per process, in the same run as the
// kernels they normalise), counters as fractions of those peaks, and a parallel-region runner.
//
// Peaks are measured in-process: each compute probe runs a register-resident loop of independent
// accumulators (bench/peak_probes.h) on `threads` OpenMP threads, in regions of about 2 ms repeated
// for about 0.15 s, and reports the best region (timed from a barrier inside the region to the
// slowest thread's end). The bandwidth probe runs a STREAM triad a = b + s * c over three 128 MiB
// arrays (384 MiB), counting 12 bytes per element (two reads, one write; the write-allocate read is
// not counted, as in STREAM), best of several passes. Benchmarks that use these counters run their
// kernels in OpenMP regions and should register with ->UseRealTime().
#include <benchmark/benchmark.h>

#include <cstddef>
#include <cstdlib>
#include <functional>
#include <new>
#include <vector>

#include "kernels/core/level.h"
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

constexpr Peak kAllPeaks[] = {Peak::fp32_avx2,         Peak::fp32_avx512,   Peak::fp32_neon,
                              Peak::int8_avx2_maddubs, Peak::int8_avx_vnni, Peak::int8_avx512_vnni,
                              Peak::int8_neon_sdot,    Peak::mem_bandwidth};

const char* peak_name(Peak p);
// "GFLOP/s", "GOP/s" or "GB/s".
const char* peak_unit(Peak p);
// True when this machine can run the probe.
bool peak_available(Peak p);
// Measured peak for `threads` threads; probed on first use and cached for the process. 0 when the
// probe is not available here.
double measured_peak(Peak p, int threads);
// The int8 dot-product peak of the instructions a quantised kernel of `level` uses.
Peak int8_peak_of(dvr::Level level);

// Rate of a probe loop of bench/peak_probes.h on `threads` threads, in 1e9 of the units it counts
// per second, measured as the compute peaks are (best ~2 ms region over ~0.15 s); not cached.
double measured_probe_rate(double (*probe)(int64_t iters), int threads);

// Runs fn(ThreadSlice) on `threads` OpenMP threads (one parallel region).
void run_parallel(int threads, const std::function<void(dvr::ThreadSlice)>& fn);

// Sets rate counters for `work_per_iter` units (FLOPs, ops or bytes) per iteration: a rate counter
// named `unit` (e.g. "GFLOP/s", in units of 1e9 per second) and "pct_<peak>" = rate / measured peak
// * 100 (omitted when the peak is not available here).
void set_rate_counters(benchmark::State& state, double work_per_iter, const char* unit, Peak peak,
                       int threads);

// Allocator of 64-byte aligned storage: benchmark inputs laid out like the tensors of the runtime's
// arena (64-byte aligned, runtime/session.cpp), so that a row that starts a cache line in the model
// starts one in the benchmark too (std::vector's heap blocks are only 16-byte aligned).
template <class T>
struct Align64 {
  using value_type = T;
  Align64() = default;
  template <class U>
  Align64(const Align64<U>&) {}
  T* allocate(std::size_t n) {
    const std::size_t bytes = (n * sizeof(T) + 63) / 64 * 64;
    void* p = std::aligned_alloc(64, bytes ? bytes : 64);
    if (!p) throw std::bad_alloc();
    return static_cast<T*>(p);
  }
  void deallocate(T* p, std::size_t) { std::free(p); }
  template <class U>
  bool operator==(const Align64<U>&) const {
    return true;
  }
  template <class U>
  bool operator!=(const Align64<U>&) const {
    return false;
  }
};
template <class T>
using AlignedVector = std::vector<T, Align64<T>>;

}  // namespace dvr::bench
