#pragma once
// Register-resident throughput loops behind the measured peaks (bench_util.cpp). Each probe runs
// `iters` iterations on the calling thread and returns the operations it performed (an FMA is two
// FLOPs; an 8-bit multiply-add is two ops). Every probe keeps many independent accumulators so that
// instruction throughput, not latency, bounds it, and folds its accumulators into a sink so the
// loop cannot be removed. Each file is compiled with its own ISA flags; call a probe only when
// host_cpu_features() says the CPU has that ISA.
#include <cstdint>

namespace dvr::bench::probe {

#if defined(__x86_64__)
double fp32_fma_avx2(int64_t iters);         // 256-bit vfmadd
double int8_maddubs_avx2(int64_t iters);     // vpmaddubsw + vpmaddwd + vpaddd
double int8_dpbusd_avx_vnni(int64_t iters);  // 256-bit VEX vpdpbusd
double fp32_fma_avx512(int64_t iters);       // 512-bit vfmadd
double int8_dpbusd_avx512(int64_t iters);    // 512-bit EVEX vpdpbusd
#elif defined(__aarch64__)
double fp32_fmla_neon(int64_t iters);  // 128-bit FMLA
double int8_sdot_neon(int64_t iters);  // 128-bit SDOT
#endif

}  // namespace dvr::bench::probe
