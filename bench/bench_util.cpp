#include "bench/bench_util.h"

#include <omp.h>
#include <sys/mman.h>

#include <algorithm>
#include <cstdlib>
#include <map>
#include <mutex>
#include <utility>

#include "bench/peak_probes.h"
#include "kernels/core/cpu_features.h"

namespace dvr::bench {

namespace {

using ProbeFn = double (*)(int64_t iters);

ProbeFn compute_probe(Peak p) {
  const CpuFeatures& f = host_cpu_features();
#if defined(__x86_64__)
  const bool avx2 = supports_level(f, Level::avx2);
  const bool avx512 = supports_level(f, Level::avx512);
  switch (p) {
    case Peak::fp32_avx2:
      return avx2 ? probe::fp32_fma_avx2 : nullptr;
    case Peak::int8_avx2_maddubs:
      return avx2 ? probe::int8_maddubs_avx2 : nullptr;
    case Peak::int8_avx_vnni:
      return supports_level(f, Level::avx2_vnni) ? probe::int8_dpbusd_avx_vnni : nullptr;
    case Peak::fp32_avx512:
      return avx512 ? probe::fp32_fma_avx512 : nullptr;
    case Peak::int8_avx512_vnni:
      return avx512 ? probe::int8_dpbusd_avx512 : nullptr;
    default:
      return nullptr;
  }
#else
  switch (p) {
    case Peak::fp32_neon:
      return f.neon ? probe::fp32_fmla_neon : nullptr;
    case Peak::int8_neon_sdot:
      return f.dotprod ? probe::int8_sdot_neon : nullptr;
    default:
      return nullptr;
  }
#endif
}

// Runs the probe on `threads` threads in one parallel region; returns (seconds, total ops). The
// clock starts after a barrier inside the region, so thread start-up and wake-up latency are not
// counted, and stops when the slowest thread is done.
std::pair<double, double> time_probe(ProbeFn fn, int64_t iters, int threads) {
  double ops = 0, seconds = 0;
#pragma omp parallel num_threads(threads) reduction(+ : ops) reduction(max : seconds)
  {
#pragma omp barrier
    const double t0 = omp_get_wtime();
    ops += fn(iters);
    seconds = omp_get_wtime() - t0;
  }
  return {seconds, ops};
}

// Regions of about 2 ms, repeated for about 0.15 s; the best region counts. On a quiet machine
// that is the sustained rate; on a shared one the best region is the one that ran undisturbed.
double probe_compute_rate(ProbeFn fn, int threads) {
  int64_t iters = 256;
  std::pair<double, double> r = time_probe(fn, iters, threads);
  while (r.first < 0.002) {
    iters *= 2;
    r = time_probe(fn, iters, threads);
  }
  double best = r.second / r.first, spent = 0;
  for (int rep = 0; rep < 500 && (rep < 5 || spent < 0.15); ++rep) {
    r = time_probe(fn, iters, threads);
    best = std::max(best, r.second / r.first);
    spent += r.first;
  }
  return best * 1e-9;
}

// STREAM triad a = b + s * c; each thread owns one contiguous chunk and touches it first.
double probe_triad_bandwidth(int threads) {
  constexpr int64_t kElems = int64_t{32} << 20;  // 128 MiB of floats per array
  constexpr size_t kBytes = kElems * sizeof(float);
  // 2 MiB-aligned and backed by huge pages where the kernel allows: first-touching 384 MiB in 4 KiB
  // pages alone would take longer than the measurement.
  constexpr size_t kHuge = size_t{2} << 20;
  float* a = static_cast<float*>(std::aligned_alloc(kHuge, kBytes));
  float* b = static_cast<float*>(std::aligned_alloc(kHuge, kBytes));
  float* c = static_cast<float*>(std::aligned_alloc(kHuge, kBytes));
  if (!a || !b || !c) {
    std::free(a);
    std::free(b);
    std::free(c);
    return 0;
  }
  for (float* p : {a, b, c}) madvise(p, kBytes, MADV_HUGEPAGE);
  run_parallel(threads, [&](ThreadSlice ts) {
    const Range r = split_range(kElems, ts, 16);
    for (int64_t i = r.begin; i < r.end; ++i) {
      a[i] = 0.0f;
      b[i] = 1.0f;
      c[i] = 2.0f;
    }
  });
  const float s = 3.0f;
  double best = 0;
  double total = 0;
  for (int pass = 0; pass < 12 && (pass < 3 || total < 0.15); ++pass) {
    double t = 0;
#pragma omp parallel num_threads(threads) reduction(max : t)
    {
      const Range r = split_range(kElems, {omp_get_thread_num(), omp_get_num_threads()}, 16);
#pragma omp barrier
      const double t0 = omp_get_wtime();
      for (int64_t i = r.begin; i < r.end; ++i) a[i] = b[i] + s * c[i];
      t = omp_get_wtime() - t0;
    }
    total += t;
    if (pass > 0) best = std::max(best, 3.0 * static_cast<double>(kBytes) / t);
  }
  std::free(a);
  std::free(b);
  std::free(c);
  return best * 1e-9;
}

}  // namespace

const char* peak_name(Peak p) {
  switch (p) {
    case Peak::fp32_avx2:
      return "fp32_avx2";
    case Peak::fp32_avx512:
      return "fp32_avx512";
    case Peak::fp32_neon:
      return "fp32_neon";
    case Peak::int8_avx2_maddubs:
      return "int8_avx2_maddubs";
    case Peak::int8_avx_vnni:
      return "int8_avx_vnni";
    case Peak::int8_avx512_vnni:
      return "int8_avx512_vnni";
    case Peak::int8_neon_sdot:
      return "int8_neon_sdot";
    case Peak::mem_bandwidth:
      return "mem_bandwidth";
  }
  return "unknown";
}

const char* peak_unit(Peak p) {
  switch (p) {
    case Peak::fp32_avx2:
    case Peak::fp32_avx512:
    case Peak::fp32_neon:
      return "GFLOP/s";
    case Peak::mem_bandwidth:
      return "GB/s";
    default:
      return "GOP/s";
  }
}

bool peak_available(Peak p) { return p == Peak::mem_bandwidth || compute_probe(p) != nullptr; }

Peak int8_peak_of(Level level) {
  switch (level) {
    case Level::avx2_vnni:
      return Peak::int8_avx_vnni;
    case Level::avx512:
      return Peak::int8_avx512_vnni;
    case Level::neon_dotprod:
    case Level::neon_i8mm:
      return Peak::int8_neon_sdot;
    default:
      return Peak::int8_avx2_maddubs;
  }
}

double measured_probe_rate(double (*probe)(int64_t iters), int threads) {
  return probe_compute_rate(probe, threads);
}

double measured_peak(Peak p, int threads) {
  static std::mutex mu;
  static std::map<std::pair<int, int>, double> cache;
  std::lock_guard<std::mutex> lock(mu);
  const std::pair<int, int> key{static_cast<int>(p), threads};
  auto it = cache.find(key);
  if (it != cache.end()) return it->second;
  double value = 0;
  if (p == Peak::mem_bandwidth) {
    value = probe_triad_bandwidth(threads);
  } else if (ProbeFn fn = compute_probe(p)) {
    value = probe_compute_rate(fn, threads);
  }
  cache[key] = value;
  return value;
}

void run_parallel(int threads, const std::function<void(ThreadSlice)>& fn) {
#pragma omp parallel num_threads(threads)
  fn(ThreadSlice{omp_get_thread_num(), omp_get_num_threads()});
}

void set_rate_counters(benchmark::State& state, double work_per_iter, const char* unit, Peak peak,
                       int threads) {
  state.counters[unit] =
      benchmark::Counter(work_per_iter * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  const double peak_value = measured_peak(peak, threads);
  if (peak_value > 0) {
    state.counters[std::string("pct_") + peak_name(peak)] = benchmark::Counter(
        work_per_iter * 1e-9 * 100.0 / peak_value, benchmark::Counter::kIsIterationInvariantRate);
  }
}

}  // namespace dvr::bench
