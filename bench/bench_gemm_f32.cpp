// fp32 GEMM, ours (every exact SIMD variant this machine runs) beside oneDNN's matmul on the shapes
// of the model's dense layers: K x N weights at M rows. GFLOP/s and % of the measured FMA peak of
// the ISA each uses; GB/s of weights at M = 1, where the weights' bandwidth bounds the rate.
//
// oneDNN reads DNNL_MAX_CPU_ISA at its first use: compare gemm_f32_avx2 with oneDNN from a run with
// DNNL_MAX_CPU_ISA=AVX2 and gemm_f32_avx512 with oneDNN from an unrestricted run. oneDNN's weights
// are reordered into its preferred layout (format_tag::any) outside the timed loop, as ours are
// packed at export time.
#include <omp.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "bench/bench_onednn.h"
#include "bench/bench_util.h"
#include "kernels/core/cpu_features.h"
#include "kernels/core/level.h"
#include "kernels/gemm/gemm_f32.h"
#include "kernels/registry.h"

namespace dvr::bench {
namespace {

struct GemmShape {
  int64_t M, K, N;
};

// The operands of one shape; kept while consecutive benchmarks use the same shape.
struct GemmData {
  GemmShape s{};
  std::vector<float> A, W, Wp, bias, C;
};

void fill(std::vector<float>& v, uint32_t seed) {
  uint32_t x = seed * 2654435761u + 1;
  for (float& f : v) {
    x = x * 1664525u + 1013904223u;
    f = static_cast<float>(static_cast<int32_t>(x >> 8) - (1 << 23)) * (1.0f / (1 << 23));
  }
}

GemmData& data_for(const GemmShape& s) {
  static std::unique_ptr<GemmData> d;
  if (!d || d->s.M != s.M || d->s.K != s.K || d->s.N != s.N) {
    d.reset();
    d = std::make_unique<GemmData>();
    d->s = s;
    d->A.resize(s.M * s.K);
    d->W.resize(s.K * s.N);
    d->bias.resize(s.N);
    d->C.resize(s.M * s.N);
    fill(d->A, 1);
    fill(d->W, 2);
    fill(d->bias, 3);
    d->Wp.resize(gemm_f32_packed_size(s.K, s.N));
    gemm_f32_pack(d->W.data(), s.N, s.K, s.N, d->Wp.data());
  }
  return *d;
}

void set_gemm_counters(benchmark::State& state, const GemmShape& s, Peak peak, int threads) {
  set_rate_counters(state, 2.0 * s.M * s.K * s.N, "GFLOP/s", peak, threads);
  if (s.M == 1) set_rate_counters(state, 4.0 * s.K * s.N, "GB/s", Peak::mem_bandwidth, threads);
}

void BM_gemm_f32(benchmark::State& state, const KernelVariant* kv, GemmShape s, int threads) {
  GemmData& d = data_for(s);
  const Peak peak = kv->level == Level::avx512 ? Peak::fp32_avx512 : Peak::fp32_avx2;
  measured_peak(peak, threads);
  std::vector<float> scratch(gemm_f32_scratch_bytes(s.M, s.N, s.K, threads) / sizeof(float));
  GemmF32Args a;
  a.M = s.M;
  a.N = s.N;
  a.K = s.K;
  a.A = d.A.data();
  a.lda = s.K;
  a.W_packed = d.Wp.data();
  a.bias = d.bias.data();
  a.C = d.C.data();
  a.ldc = s.N;
  a.scratch = scratch.data();
  const GemmF32Fn fn = kv->as<GemmF32Fn>();
  for (auto _ : state) {
    run_parallel(threads, [&](ThreadSlice ts) { fn(a, ts); });
    benchmark::ClobberMemory();
  }
  set_gemm_counters(state, s, peak, threads);
}

#if defined(DVR_WITH_ONEDNN)
void BM_onednn_matmul(benchmark::State& state, GemmShape s, int threads) {
  using dnnl::memory;
  using dt = memory::data_type;
  using tag = memory::format_tag;
  GemmData& d = data_for(s);
  measured_peak(onednn_fp32_peak(), threads);
  omp_set_num_threads(threads);  // oneDNN sizes its work split at primitive creation
  dnnl::engine& eng = onednn_engine();
  dnnl::stream& strm = onednn_stream();
  const memory::desc a_md({s.M, s.K}, dt::f32, tag::ab);
  const memory::desc w_any({s.K, s.N}, dt::f32, tag::any);
  const memory::desc b_md({1, s.N}, dt::f32, tag::ab);
  const memory::desc c_md({s.M, s.N}, dt::f32, tag::ab);
  const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(a_md, w_any, b_md, c_md), eng);
  memory w_user({{s.K, s.N}, dt::f32, tag::ab}, eng, d.W.data());
  memory w_mem(pd.weights_desc(), eng);
  dnnl::reorder(w_user, w_mem).execute(strm, w_user, w_mem);
  memory a_mem(a_md, eng, d.A.data()), b_mem(b_md, eng, d.bias.data()),
      c_mem(c_md, eng, d.C.data());
  const dnnl::matmul prim(pd);
  strm.wait();
  for (auto _ : state) {
    prim.execute(strm, {{DNNL_ARG_SRC, a_mem},
                        {DNNL_ARG_WEIGHTS, w_mem},
                        {DNNL_ARG_BIAS, b_mem},
                        {DNNL_ARG_DST, c_mem}});
    strm.wait();
  }
  set_gemm_counters(state, s, onednn_fp32_peak(), threads);
  state.SetLabel(onednn_label());
}
#endif

const bool registered = [] {
  const std::vector<GemmShape> shapes = {{1, 4096, 4096},   {128, 4096, 4096},  {1100, 4096, 4096},
                                         {1, 4096, 11008},  {128, 4096, 11008}, {1100, 4096, 11008},
                                         {1, 11008, 4096},  {128, 11008, 4096}, {1100, 11008, 4096},
                                         {577, 1024, 4096}, {16384, 256, 256}};
  for (const GemmShape& s : shapes) {
    for (int threads : {1, 2}) {
      const std::string suffix = "/M:" + std::to_string(s.M) + "/K:" + std::to_string(s.K) +
                                 "/N:" + std::to_string(s.N) +
                                 "/threads:" + std::to_string(threads);
      for (const KernelVariant& kv : all_kernel_variants()) {
        if (std::string(kv.op) != "gemm_f32" || level_is_scalar(kv.level) ||
            kv.profile != Profile::exact || !supports_level(host_cpu_features(), kv.level)) {
          continue;
        }
        benchmark::RegisterBenchmark((std::string("BM_") + kv.name + suffix).c_str(), BM_gemm_f32,
                                     &kv, s, threads)
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
      }
#if defined(DVR_WITH_ONEDNN)
      benchmark::RegisterBenchmark(("BM_onednn_matmul" + suffix).c_str(), BM_onednn_matmul, s,
                                   threads)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
#endif
    }
  }
  return true;
}();

}  // namespace
}  // namespace dvr::bench

BENCHMARK_MAIN();
