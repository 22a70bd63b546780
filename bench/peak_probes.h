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

// Ceilings of the quantised GEMM register tiles (kernels/qgemm, 3 rows x 64 columns on AVX-512,
// 3 rows x 16 columns on AVX2): each iteration is one 32-k block of the tile, with the tile's own
// instructions on L1-resident buffers (weight-vector loads, activation broadcasts, the integer
// dot products, the weight-scale conversion and the canonical per-block update cvt, mul, fma).
// The integer part is written in assembly so that nothing is hoisted out of the loop; the update
// is the kernel's intrinsics. They return the dot-product ops only, so rate / int8 peak is the
// share of the peak the tile's instruction mix allows.
double q8_0_tile_avx2_maddubs(int64_t iters);  // sign, maddubs, madd, add per 32 products
double q8_0_tile_avx_vnni(int64_t iters);      // code flip (xor) and 256-bit vpdpbusd
double q8_0_tile_avx512(int64_t iters);        // code flip (xor) and 512-bit vpdpbusd
double q4_0_tile_avx512(int64_t iters);        // nibble unpack (and, shift) and 512-bit vpdpbusd
#elif defined(__aarch64__)
double fp32_fmla_neon(int64_t iters);  // 128-bit FMLA
double int8_sdot_neon(int64_t iters);  // 128-bit SDOT
#endif

}  // namespace dvr::bench::probe
