// Quantised GEMM, ours (every exact SIMD variant this machine runs, q8_0 and q4_0 weights) beside
// oneDNN's u8 x s8 int8 matmul, on the LLM's linear layers (K x N = 4096 x 4096, 4096 x 11008,
// 11008 x 4096) at M = 1, 128 and 1100 tokens. GOP/s (2 M N K) and % of the measured int8 dot
// peak of the instruction set each variant uses; at M = 1 also GB/s of packed weight bytes
// streamed (from memory: the weights rotate through copies larger than the caches) and % of the
// measured memory bandwidth. The activation quantiser (its own graph node) is timed separately.
//
// oneDNN computes a plain int8 GEMM with one output scale (no per-block scales), f32 output; its
// weights are reordered into its preferred layout outside the timed loop, as ours are packed at
// export time. It reads DNNL_MAX_CPU_ISA at first use: compare the avx2 variants with a run under
// DNNL_MAX_CPU_ISA=AVX2 (or AVX2_VNNI), avx512 with an unrestricted run.
//
// One-thread cases are timed in CPU time, two-thread cases in real time. On a loaded machine the
// measured peaks (real time) come out low and the pct_ counters high; BM_block_mix_avx512/
// dpbusd_only (CPU time) is then the in-run vpdpbusd reference for the one-thread cases.
#include <omp.h>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "bench/bench_onednn.h"
#include "bench/bench_util.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/level.h"
#include "kernels/qgemm/qgemm.h"
#include "kernels/registry.h"

namespace dvr::bench {
namespace {

struct Shape {
  int64_t M, K, N;
};

void fill(std::vector<float>& v, uint32_t seed, float scale) {
  uint32_t x = seed * 2654435761u + 1;
  for (float& f : v) {
    x = x * 1664525u + 1013904223u;
    f = scale * static_cast<float>(static_cast<int32_t>(x >> 8) - (1 << 23)) * (1.0f / (1 << 23));
  }
}

// At M = 1 the weights rotate through copies totalling at least this much, so every iteration
// streams them from memory as a forward pass over 32 layers does, not from the last-level cache.
constexpr double kStreamBytes = 256.0 * (1 << 20);

int stream_copies(const Shape& s, double weight_bytes) {
  return s.M == 1 ? static_cast<int>(kStreamBytes / weight_bytes) + 1 : 1;
}

// Operands of one shape; kept while consecutive benchmarks use the same shape and weight type.
struct Data {
  Shape s{};
  QWeightType t = QWeightType::q8_0;
  std::vector<float> x, w, bias, y;
  AlignedVector<uint8_t> xq;               // zero-filled, 64-byte aligned (bench_util.h)
  std::vector<AlignedVector<uint8_t>> wp;  // stream_copies() identical copies of the packed weights
};

Data& data_for(const Shape& s, QWeightType t) {
  static std::unique_ptr<Data> d;
  if (!d || d->s.M != s.M || d->s.K != s.K || d->s.N != s.N || d->t != t) {
    d.reset();
    d = std::make_unique<Data>();
    d->s = s;
    d->t = t;
    d->x.resize(static_cast<size_t>(s.M * s.K));
    d->w.resize(static_cast<size_t>(s.N * s.K));
    d->bias.resize(static_cast<size_t>(s.N));
    d->y.resize(static_cast<size_t>(s.M * s.N));
    fill(d->x, 1, 1.0f);
    fill(d->w, 2, 0.02f);
    fill(d->bias, 3, 0.1f);
    d->xq.resize(static_cast<size_t>(quantize_q8_rows_bytes(s.M, s.K)));
    quantize_q8_rows_scalar({s.M, s.K, d->x.data(), s.K, d->xq.data()}, {0, 1});
    const int64_t bytes = qgemm_packed_bytes(t, s.N, s.K);
    d->wp.emplace_back(static_cast<size_t>(bytes));
    if (t == QWeightType::q8_0)
      qgemm_pack_q8_0(d->w.data(), s.N, s.K, d->wp[0].data());
    else
      qgemm_pack_q4_0(d->w.data(), s.N, s.K, d->wp[0].data());
    const int copies = stream_copies(s, static_cast<double>(bytes));
    d->wp.reserve(static_cast<size_t>(copies));
    for (int c = 1; c < copies; ++c) d->wp.push_back(d->wp[0]);
  }
  return *d;
}

void set_qgemm_counters(benchmark::State& state, const Shape& s, double weight_bytes, Peak peak,
                        int threads) {
  set_rate_counters(state, 2.0 * s.M * s.K * s.N, "GOP/s", peak, threads);
  if (s.M == 1) set_rate_counters(state, weight_bytes, "GB/s", Peak::mem_bandwidth, threads);
}

void BM_qgemm(benchmark::State& state, const KernelVariant* kv, QWeightType t, Shape s,
              int threads) {
  Data& d = data_for(s, t);
  const Peak peak = int8_peak_of(kv->level);
  measured_peak(peak, threads);
  if (s.M == 1) measured_peak(Peak::mem_bandwidth, threads);
  QGemmArgs a;
  a.M = s.M;
  a.N = s.N;
  a.K = s.K;
  a.x = d.xq.data();
  a.bias = d.bias.data();
  a.y = d.y.data();
  a.ldy = s.N;
  const QGemmFn fn = kv->as<QGemmFn>();
  size_t copy = 0;
  for (auto _ : state) {
    a.w = d.wp[copy].data();
    copy = copy + 1 < d.wp.size() ? copy + 1 : 0;
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_qgemm_counters(state, s, static_cast<double>(qgemm_packed_bytes(t, s.N, s.K)), peak, threads);
}

void BM_quantize_q8_rows(benchmark::State& state, const KernelVariant* kv, Shape s, int threads) {
  Data& d = data_for(s, QWeightType::q8_0);
  measured_peak(Peak::mem_bandwidth, threads);
  const QuantizeQ8RowsArgs a{s.M, s.K, d.x.data(), s.K, d.xq.data()};
  const QuantizeQ8RowsFn fn = kv->as<QuantizeQ8RowsFn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  const double bytes = 4.0 * s.M * s.K + static_cast<double>(quantize_q8_rows_bytes(s.M, s.K));
  set_rate_counters(state, bytes, "GB/s", Peak::mem_bandwidth, threads);
}

#if defined(__x86_64__)
// GCC 12 reports the self-initialised _mm512_undefined_ps() inside its own conversion intrinsics.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
// The instruction mix of one block of the AVX-512 3 x 64 tile without its memory traffic: 12
// accumulators each taking 8 vpdpbusd, then (with the float part) the canonical update per
// accumulator, cvtdq2ps + mulps + fmadd. The rate with and without the float part, both as % of
// the vpdpbusd peak, is what the per-block float work costs the issue ports.
__attribute__((target("avx512f,avx512bw,avx512vnni"))) double block_mix_avx512(int64_t iters,
                                                                               bool float_part) {
  constexpr int kAcc = 12;
  const __m512i u = _mm512_set1_epi8(3), s = _mm512_set1_epi8(-2);
  const __m512 dx = _mm512_set1_ps(0.5f), dw = _mm512_set1_ps(0.25f);
  __m512i isum[kAcc];
  __m512 acc[kAcc];
  for (int j = 0; j < kAcc; ++j) {
    isum[j] = _mm512_set1_epi32(j);
    acc[j] = _mm512_setzero_ps();
  }
  for (int64_t i = 0; i < iters; ++i) {
    for (int g = 0; g < 8; ++g)
      for (int j = 0; j < kAcc; ++j) isum[j] = _mm512_dpbusd_epi32(isum[j], u, s);
    if (float_part) {
      for (int j = 0; j < kAcc; ++j)
        acc[j] = _mm512_fmadd_ps(_mm512_cvtepi32_ps(isum[j]), _mm512_mul_ps(dx, dw), acc[j]);
    }
  }
  __m512 sum = _mm512_setzero_ps();
  for (int j = 0; j < kAcc; ++j)
    sum = _mm512_add_ps(sum, _mm512_add_ps(acc[j], _mm512_cvtepi32_ps(isum[j])));
  benchmark::DoNotOptimize(sum);
  return static_cast<double>(iters) * kAcc * 8 * 64 * 2;
}

void BM_block_mix_avx512(benchmark::State& state, bool float_part) {
  measured_peak(Peak::int8_avx512_vnni, 1);
  const int64_t iters = 1 << 16;
  double ops = 0;
  for (auto _ : state) ops = block_mix_avx512(iters, float_part);
  set_rate_counters(state, ops, "GOP/s", Peak::int8_avx512_vnni, 1);
}
#pragma GCC diagnostic pop
#endif

#if defined(DVR_WITH_ONEDNN)
Peak onednn_int8_peak() {
  switch (dnnl::get_effective_cpu_isa()) {
    case dnnl::cpu_isa::avx512_core_vnni:
    case dnnl::cpu_isa::avx512_core_bf16:
    case dnnl::cpu_isa::avx512_core_amx:
    case dnnl::cpu_isa::all:
      return Peak::int8_avx512_vnni;
    case dnnl::cpu_isa::avx2_vnni:
      return Peak::int8_avx_vnni;
    default:
      return Peak::int8_avx2_maddubs;
  }
}

void BM_onednn_matmul_u8s8(benchmark::State& state, Shape s, int threads) {
  using dnnl::memory;
  using dt = memory::data_type;
  using tag = memory::format_tag;
  measured_peak(onednn_int8_peak(), threads);
  omp_set_num_threads(threads);  // oneDNN sizes its work split at primitive creation
  dnnl::engine& eng = onednn_engine();
  dnnl::stream& strm = onednn_stream();
  std::vector<uint8_t> src(static_cast<size_t>(s.M * s.K));
  std::vector<int8_t> wei(static_cast<size_t>(s.K * s.N));
  std::vector<float> bias(static_cast<size_t>(s.N)), dst(static_cast<size_t>(s.M * s.N));
  uint32_t r = 12345;
  for (uint8_t& v : src) v = static_cast<uint8_t>((r = r * 1664525u + 1013904223u) >> 24);
  for (int8_t& v : wei)
    v = static_cast<int8_t>(static_cast<int>((r = r * 1664525u + 1013904223u) >> 25) - 64);
  fill(bias, 4, 0.1f);
  const memory::desc src_md({s.M, s.K}, dt::u8, tag::ab);
  const memory::desc w_any({s.K, s.N}, dt::s8, tag::any);
  const memory::desc b_md({1, s.N}, dt::f32, tag::ab);
  const memory::desc dst_md({s.M, s.N}, dt::f32, tag::ab);
  dnnl::primitive_attr attr;
  attr.set_output_scales(0, {1.0f / 4096});
  const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(src_md, w_any, b_md, dst_md), attr, eng);
  memory w_user({{s.K, s.N}, dt::s8, tag::ab}, eng, wei.data());
  std::vector<memory> w_mem;
  for (int c = 0; c < stream_copies(s, static_cast<double>(s.K * s.N)); ++c) {
    w_mem.emplace_back(pd.weights_desc(), eng);
    dnnl::reorder(w_user, w_mem.back()).execute(strm, w_user, w_mem.back());
  }
  memory src_mem(src_md, eng, src.data()), b_mem(b_md, eng, bias.data()),
      dst_mem(dst_md, eng, dst.data());
  const dnnl::matmul prim(pd);
  strm.wait();
  size_t copy = 0;
  for (auto _ : state) {
    const memory& w = w_mem[copy];
    copy = copy + 1 < w_mem.size() ? copy + 1 : 0;
    prim.execute(strm, {{DNNL_ARG_SRC, src_mem},
                        {DNNL_ARG_WEIGHTS, w},
                        {DNNL_ARG_BIAS, b_mem},
                        {DNNL_ARG_DST, dst_mem}});
    strm.wait();
  }
  set_qgemm_counters(state, s, static_cast<double>(s.K * s.N), onednn_int8_peak(), threads);
  state.SetLabel(std::string("onednn_") + (onednn_int8_peak() == Peak::int8_avx512_vnni
                                               ? "avx512_vnni"
                                           : onednn_int8_peak() == Peak::int8_avx_vnni ? "avx2_vnni"
                                                                                       : "avx2"));
}
#endif

bool runnable_simd(const KernelVariant& kv, const char* op) {
  return std::string(kv.op) == op && !level_is_scalar(kv.level) && kv.profile == Profile::exact &&
         supports_level(host_cpu_features(), kv.level);
}

// One thread: CPU time, so other processes on a shared machine do not dilute the rate (the work
// runs on the calling thread). Two threads: real time.
benchmark::internal::Benchmark* timed(benchmark::internal::Benchmark* b, int threads) {
  if (threads > 1) b->UseRealTime();
  return b->Unit(benchmark::kMillisecond);
}

const bool registered = [] {
  const int64_t kShapes[][2] = {{4096, 4096}, {4096, 11008}, {11008, 4096}};  // K x N
  for (const auto& kn : kShapes) {
    for (int64_t M : {1, 128, 1100}) {
      const Shape s{M, kn[0], kn[1]};
      for (int threads : {1, 2}) {
        const std::string suffix = "/M:" + std::to_string(M) + "/K:" + std::to_string(s.K) +
                                   "/N:" + std::to_string(s.N) +
                                   "/threads:" + std::to_string(threads);
        for (QWeightType t : {QWeightType::q8_0, QWeightType::q4_0}) {
          const char* op = t == QWeightType::q8_0 ? "qgemm_q8_0" : "qgemm_q4_0";
          for (const KernelVariant& kv : all_kernel_variants()) {
            if (!runnable_simd(kv, op)) continue;
            timed(benchmark::RegisterBenchmark((std::string("BM_") + kv.name + suffix).c_str(),
                                               BM_qgemm, &kv, t, s, threads),
                  threads);
          }
        }
#if defined(DVR_WITH_ONEDNN)
        timed(benchmark::RegisterBenchmark(("BM_onednn_matmul_u8s8" + suffix).c_str(),
                                           BM_onednn_matmul_u8s8, s, threads),
              threads);
#endif
      }
    }
  }
#if defined(__x86_64__)
  if (supports_level(host_cpu_features(), Level::avx512)) {
    timed(
        benchmark::RegisterBenchmark("BM_block_mix_avx512/dpbusd_only", BM_block_mix_avx512, false),
        1);
    timed(benchmark::RegisterBenchmark("BM_block_mix_avx512/dpbusd_and_float", BM_block_mix_avx512,
                                       true),
          1);
  }
#endif
  for (const int64_t K : {4096, 11008}) {
    for (int threads : {1, 2}) {
      const Shape s{1100, K, 16};
      for (const KernelVariant& kv : all_kernel_variants()) {
        if (!runnable_simd(kv, "quantize_q8_rows")) continue;
        timed(benchmark::RegisterBenchmark(
                  (std::string("BM_") + kv.name + "/M:1100/K:" + std::to_string(K) +
                   "/threads:" + std::to_string(threads))
                      .c_str(),
                  BM_quantize_q8_rows, &kv, s, threads),
              threads);
      }
    }
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
